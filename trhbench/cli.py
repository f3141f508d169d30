"""The `bench` command line: one subcommand per module in trhbench/commands."""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from trhbench import commands


def _command_names() -> list[str]:
    """Every module in trhbench/commands is a subcommand: adding one needs no other edit."""
    return sorted(m.name for m in pkgutil.iter_modules(commands.__path__))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="bench", description="Soft-finger simulator benchmark.")
    sub = parser.add_subparsers(dest="command", required=True)
    modules = {}
    for name in _command_names():
        module = importlib.import_module(f"trhbench.commands.{name}")
        if not hasattr(module, "add_parser"):  # a shared helper module (commands/common.py), not a command
            continue
        module.add_parser(sub)
        modules[name.rstrip("_")] = module  # import_.py is `bench import` (a Python keyword)
    args = parser.parse_args(argv)
    try:
        return modules[args.command].main(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
