"""`bench validate`: every backend on seeded families of scenarios (trhbench.studies.families), with each
backend's error distribution per family against its declared claim (trhbench.studies.validation).

The drawn scenarios are written to DIR/scenarios/ (each a scenario file to rerun alone), the cases
run like `bench run`'s (isolated, journaled, `--resume`, the local pool or Dask) into
DIR/results.json, and the tables go to DIR/validation.md with strip plots in DIR/plots/.
`--publish` copies them to results/validation.md and results/plots/.
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

from trhbench import spec
from trhbench.backends import registry
from trhbench.run import results
from trhbench.studies import families, validation
from trhbench.cli.common import (UsageError, add_execution_options, check_timeout, command_line,
                                      execute_cases, run_dir_of)
from trhbench.run.execution import INTERRUPTED, unique_cases
from trhbench.run.runner import Case
from trhbench.run import simulate

DEFAULT_SEED, DEFAULT_N = 1, 20


def add_parser(sub) -> None:
    p = sub.add_parser("validate", help="every backend on seeded families of scenarios, error distributions per family")
    p.add_argument("--family", action="append", default=[], metavar="NAME",
                   help=f"a family (default: all of {', '.join(families.FAMILIES)})")
    p.add_argument("--backend", action="append", default=[], metavar="NAME", help="a backend (default: all)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"the generator's seed (default {DEFAULT_SEED})")
    p.add_argument("--n", type=int, default=DEFAULT_N, help=f"cases per family (default {DEFAULT_N})")
    p.add_argument("--out", default=None, metavar="DIR", help="run directory (default runs/validate)")
    p.add_argument("--timeout", type=float, default=None, metavar="S", help="per-case timeout [s] (default 600)")
    p.add_argument("--publish", nargs="?", const="results", metavar="OUT",
                   help="also copy the tables and plots into OUT (default results/)")
    p.add_argument("--quick", action="store_true", help="coarse engine settings (a smoke pass; not for publishing)")
    add_execution_options(p, default_workers=None)


def plan(args, run_dir: Path) -> tuple[list[spec.Scenario], list[Case]]:
    """The drawn scenarios (written to run_dir/scenarios) and their cases; a backend's
    `validation_subset` keeps its first cases of each family."""
    names = list(dict.fromkeys(args.family)) or list(families.FAMILIES)
    unknown = [f for f in names if f not in families.FAMILIES]
    if unknown:
        raise UsageError(f"--family {', '.join(unknown)}: expected one of {', '.join(families.FAMILIES)}")
    backends = list(dict.fromkeys(args.backend)) or list(registry.BACKENDS)
    bad = [b for b in backends if b not in registry.BACKENDS]
    if bad:
        raise UsageError(f"unknown backend {', '.join(bad)}; expected one of {', '.join(registry.BACKENDS)}")
    if args.n < 1:
        raise UsageError(f"--n {args.n}: expected at least 1 case per family")
    timeout = check_timeout(args.timeout)
    scenarios, cases = [], []
    for fam in names:
        paths = validation.write_scenarios(fam, args.seed, args.n, run_dir / "scenarios")
        drawn = [simulate.load(p) for p in paths]
        scenarios += drawn
        for b in backends:
            keep = _subset(b)
            cases += [Case(str(p), b, {}, args.quick, timeout) for p in paths[:keep]]
    return scenarios, unique_cases(cases)


def _subset(backend: str) -> int | None:
    try:
        return registry.load_class(backend).validation_subset
    except Exception:  # not importable: its cases run and say `skipped`
        return None


def main(args) -> int:
    try:
        run_dir = run_dir_of(args, default="runs/validate")
        scenarios, cases = plan(args, run_dir)
    except (spec.SpecError, UsageError, ValueError, OSError) as exc:  # OSError: an unreadable file of DIR
        print(str(exc), file=sys.stderr)
        return 2
    print(f"validate: {len(scenarios)} scenarios, {len(cases)} cases (seed {args.seed})", file=sys.stderr)
    outcome = execute_cases(args, cases, run_dir, scenarios)
    if outcome is None:
        return 1
    records, complete = outcome
    if not complete:
        print(f"wrote {len(records)} of {len(cases)} cases; finish with --resume {run_dir}", file=sys.stderr)
        return INTERRUPTED
    doc = results.read(run_dir / "results.json")
    every = latest_records(doc)
    path = write_tables(every, run_dir, args)
    print(path.read_text(encoding="utf-8"))
    if args.publish:
        publish(run_dir, Path(args.publish))
    return 0


def latest_records(doc: dict) -> list[dict]:
    """One record per scenario-backend pair: this invocation's, else the first of the earlier ones
    (other_records keeps the last invocation's records before older ones), so that a backend rerun at
    new settings replaces its earlier rows instead of adding to them."""
    out, seen = [], set()
    for r in list(doc["records"]) + list(doc.get("other_records") or []):
        if (r["scenario"], r["backend"]) not in seen:
            seen.add((r["scenario"], r["backend"]))
            out.append(r)
    return out


def write_tables(records: list[dict], run_dir: Path, args) -> Path:
    """run_dir/validation.md (and .json) with a strip plot per family in run_dir/plots."""
    summary = validation.summarise(records)
    validation.values_by_case(records, summary)
    plots = {}
    for fam in summary:
        validation.plot(summary, fam, run_dir / "plots" / f"validation_{fam}.png")
        plots[fam] = f"plots/validation_{fam}.png"
    command = " ".join(command_line() or ["bench", "validate"])
    text = validation.markdown(summary, command=command, seed=args.seed, n=args.n, plots=plots)
    results.atomic_write(run_dir / "validation.md", text)
    return run_dir / "validation.md"


def publish(run_dir: Path, target: Path) -> None:
    """Copy validation.md and its plots into target (results/: the published tables)."""
    (target / "plots").mkdir(parents=True, exist_ok=True)
    shutil.copyfile(run_dir / "validation.md", target / "validation.md")
    for png in sorted((run_dir / "plots").glob("validation_*.png")):
        shutil.copyfile(png, target / "plots" / png.name)
    print(f"published {target / 'validation.md'}", file=sys.stderr)
