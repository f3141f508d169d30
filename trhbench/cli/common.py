"""Command-line pieces shared by `bench run` and `bench sweep`: options, overrides, the run directory."""
from __future__ import annotations

import argparse
import importlib.util
import math
import os
import sys
import tomllib
from pathlib import Path

from trhbench.backends import registry
from trhbench.run import execution

DEFAULT_TIMEOUT_S = 600.0


class UsageError(ValueError):
    """Bad command-line input (exit status 2)."""


def add_execution_options(p, default_workers: int | None) -> None:
    """--workers, --scheduler, --resume and --force, shared by `bench run` and `bench sweep`."""
    shown = "every core" if default_workers is None else default_workers
    p.add_argument("--workers", type=int, default=default_workers,
                   help=f"cases at once on this machine (default {shown}; 1 keeps timings clean: with more, each "
                        "case's wall time and RTF include the others' contention, and the report says so)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="send the cases to a Dask distributed scheduler, e.g. tcp://10.0.0.1:8786 (--workers is then ignored)")
    p.add_argument("--resume", metavar="DIR", help="skip the cases already finished in DIR and run the rest into DIR "
                   "(finished records of other cases stay in DIR's results.json)")
    p.add_argument("--force", action="store_true",
                   help="replace the run in --out DIR (its results, report and plots are removed first)")
    p.add_argument("--memory-limit", type=memory_size, default=None, metavar="SIZE",
                   help="address space each case's process may take, e.g. 4GB or 512MiB (default 80%% of this "
                        "machine's memory over --workers, at least 2 GiB); a case past it is a failed row")
    add_batch_option(p)


def add_batch_option(p) -> None:
    """--batch N (cases of one backend per worker process), shared by `bench run` and `bench sweep`."""
    p.add_argument("--batch", type=batch_size, default=None, metavar="N",
                   help="cases of one backend per process (default: up to 50 for backends that declare "
                        "batch_safe, such as MuJoCo; 1 for the others); --batch 1: every case in its own process")


def batch_size(text: str) -> int:
    """--batch N: a whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number of cases >= 1")
    return value


SIZE_UNITS = {"B": 1, "KB": 10**3, "MB": 10**6, "GB": 10**9, "TB": 10**12,
              "KIB": 2**10, "MIB": 2**20, "GIB": 2**30, "TIB": 2**40}
MEMORY_RANGE = (64 * 2**20, 2**50)  # (bytes) below 64 MiB no interpreter starts; 1 PiB is no limit at all


def memory_size(text: str) -> int:
    """--memory-limit SIZE: a number and a unit (B, KB, MB, GB, TB, KiB, MiB, GiB, TiB) to bytes."""
    import re

    match = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?)\s*([A-Za-z]+)\s*", text)
    unit = match and SIZE_UNITS.get(match.group(2).upper())
    value = int(float(match.group(1)) * unit) if unit else None
    if value is None or not MEMORY_RANGE[0] <= value <= MEMORY_RANGE[1]:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a size with a unit between 64MiB and 1PiB, "
                                         "e.g. 4GB or 512MiB")
    return value


def parse_overrides(items: list[str]) -> dict:
    """`BACKEND.KEY=VALUE` strings (VALUE in TOML syntax) to {backend: {key: value}}."""
    out: dict = {}
    for item in items:
        name, key, value = split_assignment(item, "--set")
        out.setdefault(name, {})[key] = parse_value(value, f"--set {name}.{key}")
    return out


def split_assignment(item: str, option: str) -> tuple[str, str, str]:
    """`BACKEND.KEY=VALUE` to its three parts, checking the backend name."""
    head, sep, value = item.partition("=")
    name, dot, key = head.partition(".")
    if not sep or not dot or name not in registry.BACKENDS:
        raise UsageError(f"{option} {item!r}: expected BACKEND.KEY=VALUE with BACKEND one of {', '.join(registry.BACKENDS)}")
    return name, key, value


def parse_value(value: str, option: str = "value"):
    """A TOML value, or the text itself (a bare word or quantity string, e.g. 2 ms)."""
    try:
        return tomllib.loads(f"v = {value}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        return value.strip()
    except ValueError as exc:  # an integer of more than 4300 digits
        raise UsageError(f"{option}: {exc}") from None


MAX_TIMEOUT_S = 1e6  # (seconds, 11.6 days) past this the clocks that enforce a timeout overflow (1e300 did)


def check_timeout(value, where: str = "--timeout") -> float:
    """A per-case timeout [s]: > 0 and at most MAX_TIMEOUT_S (None: the default)."""
    if value is None:
        return DEFAULT_TIMEOUT_S
    if (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0
            or value > MAX_TIMEOUT_S):
        raise UsageError(f"{where} {value!r}: expected a number of seconds > 0 and <= {MAX_TIMEOUT_S:g}")
    return float(value)


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity, else the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def check_execution(args) -> None:
    """--workers and --scheduler checked before any work (--workers defaults from --quick)."""
    if args.workers is None:  # the main command uses the machine; clean timings are asked for with --workers 1
        args.workers = usable_cores()
    if args.workers < 1:
        raise UsageError(f"--workers {args.workers}: expected at least 1")
    from trhbench.run import runner

    runner.set_memory_limit(getattr(args, "memory_limit", None) or runner.default_memory_limit(args.workers))
    if args.scheduler and importlib.util.find_spec("distributed") is None:
        raise UsageError("--scheduler needs dask distributed: pip install 'trhbench[sweep]'")


def run_dir_of(args, default: str = "runs/latest") -> Path:
    """The run directory, ready for the run: --resume DIR (which --out may only repeat), else --out.

    A new run refuses a directory holding a previous run unless --force; the command's default
    directory is scratch (it always holds the latest run) and is replaced.
    """
    check_execution(args)
    if args.resume:
        return _resume_dir(args)
    out = Path(args.out or default)
    execution.lock_run_dir(out)  # before any check: a second writer must not pass them while this one starts
    scratch = out.resolve() == Path(default).resolve()
    if scratch and execution.previous_run_files(out) and not args.force:
        print(f"replacing the previous run in {out} (the default directory; --out DIR keeps runs apart)",
              file=sys.stderr)
    return execution.claim_run_dir(out, force=args.force or scratch)


def _resume_dir(args) -> Path:
    """--resume DIR checked: a readable run directory that can be written."""
    run_dir = Path(args.resume)
    if args.out and Path(args.out).resolve() != run_dir.resolve():
        raise UsageError(f"--resume {args.resume} writes into that directory; drop --out {args.out}")
    if getattr(args, "force", False):
        raise UsageError("--resume keeps the finished cases; --force replaces them: give one of them")
    if not run_dir.is_dir():
        raise UsageError(f"--resume {args.resume}: no such run directory")
    execution.lock_run_dir(run_dir, "--resume")
    execution.previous_records(run_dir)  # an unreadable results.json is a usage error, before any work
    execution.check_writable(run_dir, "--resume")
    execution.remove_stale_temporaries(run_dir)
    return run_dir


def command_line() -> list[str] | None:
    """The command as typed, for the manifest."""
    return ["bench", *sys.argv[1:]] if sys.argv else None


def execute_cases(args, cases, run_dir: Path, scenarios):
    """`execution.execute` with the command's --workers, --scheduler, --resume and --batch: (records,
    complete), or None after a failed write (a full disk), whose message, with how to finish the
    run, is printed."""
    try:
        return execution.execute(cases, run_dir, scenarios, workers=args.workers, scheduler=args.scheduler,
                                 resume=bool(args.resume), command=command_line(), batch=args.batch)
    except execution.RunWriteError as exc:
        print(str(exc), file=sys.stderr)
        return None
