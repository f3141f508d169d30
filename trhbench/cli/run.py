"""`bench run`: scenarios x backends, each case isolated, into DIR/results.json.

The engine (journal, resume, atomic writes, signals) is trhbench/run/execution.py; this module
parses the arguments and prints. A run refuses a DIR that holds a previous run unless `--force`;
`--resume DIR` runs only what is missing and keeps every finished record.
"""
from __future__ import annotations

import sys

from trhbench import spec
from trhbench.backends import registry
from trhbench.run import results
from trhbench.cli.common import (UsageError, add_execution_options, check_timeout, execute_cases,
                                      parse_overrides, run_dir_of)
from trhbench.run.execution import INTERRUPTED, unique_cases
from trhbench.run.runner import Case
from trhbench.run import simulate


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run scenarios on backends (default: everything)")
    p.add_argument("--all", action="store_true", help="every shipped scenario on every backend (the default)")
    p.add_argument("--scenario", action="append", default=[], metavar="NAME|FILE")
    p.add_argument("--backend", action="append", default=[], metavar="NAME")
    p.add_argument("--set", action="append", default=[], metavar="BACKEND.KEY=VALUE",
                   help="override an engine setting, e.g. mujoco_rod.n_elements=20")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="run directory (default runs/latest, replaced each run; another DIR holding a run needs --force)")
    p.add_argument("--quick", action="store_true", help="coarse engine settings (a few seconds a case)")
    p.add_argument("--timeout", type=float, default=None, metavar="S", help="per-case timeout [s] (default 600)")
    p.add_argument("--strict", action="store_true", help="exit 1 if any case failed or timed out")
    add_execution_options(p, default_workers=None)
    p.add_argument("--sweep", metavar="FILE", help="run the settings grid of a sweep TOML file (see docs/sweeps.md)")


def select(args) -> tuple[list[spec.Scenario], list[str]]:
    """Validated scenarios and backend names from the arguments (each named once)."""
    paths = list(dict.fromkeys(args.scenario)) or [str(p) for p in spec.shipped()]
    scenarios = [simulate.load(p) for p in paths]
    backends = list(dict.fromkeys(args.backend)) or list(registry.BACKENDS)
    unknown = [b for b in backends if b not in registry.BACKENDS]
    if unknown:
        raise UsageError(f"unknown backend {', '.join(unknown)}; expected one of {', '.join(registry.BACKENDS)}")
    return scenarios, backends


def check_overrides(overrides: dict) -> None:
    """--set values checked against each backend's settings before any case runs."""
    from trhbench.spec.fields import Problems

    problems = Problems("--set")
    for name, settings in overrides.items():
        registry.check_settings(name, settings, problems)
    if problems.lines:
        raise UsageError("\n".join(problems.lines))


def plan(args) -> tuple[list[spec.Scenario], list[Case]]:
    """The validated scenarios and the cases (repeats dropped) of the arguments."""
    scenarios, backends = select(args)
    overrides = parse_overrides(args.set)
    check_overrides(overrides)
    timeout = check_timeout(args.timeout)
    cases = [Case(s.source, b, overrides.get(b, {}), args.quick, timeout) for s in scenarios for b in backends]
    return scenarios, unique_cases(cases)


def main(args) -> int:
    if args.sweep:
        from trhbench.cli import sweep

        return sweep.main(args)
    try:
        scenarios, cases = plan(args)
        run_dir = run_dir_of(args)
    except (spec.SpecError, UsageError, ValueError, OSError) as exc:  # OSError: an unreadable file of DIR
        print(str(exc), file=sys.stderr)
        return 2
    outcome = execute_cases(args, cases, run_dir, scenarios)
    if outcome is None:
        return 1
    records, complete = outcome
    path = run_dir / "results.json"
    if not complete:
        print(f"wrote {len(records)} of {len(cases)} cases to {path}; finish with --resume {run_dir}", file=sys.stderr)
        return INTERRUPTED
    from trhbench.outputs.report import markdown

    print(markdown(results.read(path)))
    print(f"\nwrote {path} and {path.with_suffix('.csv')}", file=sys.stderr)
    bad = [r for r in records if r["status"] in ("failed", "timeout")]
    return 1 if args.strict and bad else 0
