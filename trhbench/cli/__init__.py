"""The `bench` command line: one subcommand per module of this package (trhbench/cli/)."""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import signal
import sys
import threading

from trhbench.run import execution


def _command_names() -> list[str]:
    """Every module in trhbench/cli/ is a subcommand: adding one needs no other edit."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))  # not __main__


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="bench", description="Soft-finger simulator benchmark.")
    sub = parser.add_subparsers(dest="command", required=True)
    modules = {}
    for name in _command_names():
        module = importlib.import_module(f"trhbench.cli.{name}")
        if not hasattr(module, "add_parser"):  # a shared helper module (cli/common.py), not a command
            continue
        module.add_parser(sub)
        modules[name.rstrip("_")] = module  # import_.py is `bench import` (a Python keyword)
    args = parser.parse_args(argv)
    previous = _terminate_as_interrupt()
    try:
        return modules[args.command].main(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None and signal.getsignal(signal.SIGTERM) is _interrupt:  # not if a run left it ignored
            signal.signal(signal.SIGTERM, previous)
        execution.release_run_dir()  # the run directories this command owned are free for the next one


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _terminate_as_interrupt():
    """SIGTERM (`kill`, batch schedulers) ends any command the way Ctrl-C does: its cleanup runs and
    it exits 130. Returns the handler it replaced (None off the main thread, where none can be set)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _interrupt)

