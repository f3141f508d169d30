"""`bench calibrate SCENARIO --backend B --param NAME=LO:HI ... --target T`: fit scenario parameters
of one backend to a target curve; writes calibration.json, fit.png and the evaluations cache."""
from __future__ import annotations

import sys
from pathlib import Path

from trhbench import spec
from trhbench.backends import registry
from trhbench.cli.common import UsageError, check_timeout, command_line, parse_overrides, parse_value
from trhbench.run import results
from trhbench.run import execution
from trhbench.spec import units
from trhbench.studies import calibrate

EVALUATIONS = "evaluations.json"  # every simulated parameter vector, so that --resume re-runs none
FIT_FILES = ("calibration.json", EVALUATIONS, "fit.png")  # what a fit leaves in its directory
DEFAULT_OUT = "runs/calibrate"  # scratch, as runs/latest is for `bench run`: replaced each fit


def add_parser(sub) -> None:
    p = sub.add_parser("calibrate", help="fit scenario parameters of a backend to a target curve (least squares)")
    p.add_argument("scenario", metavar="NAME|FILE")
    p.add_argument("--backend", required=True, metavar="NAME")
    p.add_argument("--param", action="append", default=[], required=True, metavar="SECTION.KEY=LO:HI",
                   help="a fitted parameter and its bounds (SI or quantity strings), e.g. "
                        "finger.youngs_modulus=1e6:1e7 or \"environment.drag_coefficient=0.1:10\" (repeat)")
    p.add_argument("--target", default="reference", metavar="reference|FILE.csv|DIR",
                   help="the dynamic reference (default), a CSV as `bench import` reads it, or a run directory")
    p.add_argument("--target-backend", metavar="NAME", help="the record to fit in a run directory with several")
    p.add_argument("--force-channel", dest="use_force", action="store_true",
                   help="fit the contact force [N] too (each channel weighted by its target spread)")
    p.add_argument("--set", action="append", default=[], metavar="BACKEND.KEY=VALUE", help="a fixed engine setting")
    p.add_argument("--quick", action="store_true", help="the backend's quick settings")
    p.add_argument("--max-evals", type=int, default=40, metavar="N", help="residual evaluations at most (default 40)")
    p.add_argument("--workers", type=int, default=1,
                   help="simulations at once in isolated processes (default 1: in this process, fastest for cheap engines)")
    p.add_argument("--timeout", type=float, default=None, metavar="S", help="per-simulation timeout with --workers > 1")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                   help="output directory (default runs/calibrate, replaced each fit; another DIR holding a fit needs --force)")
    p.add_argument("--resume", metavar="DIR", help="continue a fit in DIR, re-using its simulations")
    p.add_argument("--force", action="store_true", help="replace an earlier fit in --out DIR")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def parse_param(item: str, data: dict, source: str) -> calibrate.Parameter:
    """`SECTION.KEY=LO:HI` (each bound a number or a quantity string) to a checked Parameter."""
    name, sep, span = item.partition("=")
    lo, colon, hi = span.partition(":")
    section, _, key = name.partition(".")
    field = spec.SECTIONS.get(section, {}).get(key) if section in calibrate.FITTABLE_SECTIONS else None
    if not sep or not colon or field is None:
        raise UsageError(f"--param {item!r}: expected SECTION.KEY=LO:HI with SECTION.KEY a number of "
                         f"[{'] or ['.join(calibrate.FITTABLE_SECTIONS)}]")
    try:
        bounds = [units.to_si(parse_value(b), field.dim) for b in (lo, hi)]
    except (units.UnitError, AttributeError) as exc:
        raise UsageError(f"--param {item!r}: {exc}") from None
    return calibrate.parse_parameter(name, *bounds, data, source)


def problem_from(args) -> calibrate.Problem:
    """The calibration problem of the command line (UsageError / CalibrationError on bad input)."""
    if args.backend not in registry.BACKENDS:
        raise UsageError(f"--backend {args.backend}: expected one of {', '.join(registry.BACKENDS)}")
    if args.max_evals < 1 or args.workers < 1:
        raise UsageError("--max-evals and --workers: expected at least 1")
    data, source = calibrate.load_raw(args.scenario)
    params = [parse_param(item, data, source) for item in args.param]
    if len({p.name for p in params}) != len(params):
        raise UsageError("--param: each parameter once")
    out = Path(args.resume or args.out)
    if args.resume and not (out / EVALUATIONS).exists():
        raise UsageError(f"--resume {out}: no {EVALUATIONS} there")
    claim(out, args)
    return calibrate.Problem(
        data, source, args.backend, params, calibrate.load_target(args.target, source, args.target_backend),
        settings=parse_overrides(args.set).get(args.backend, {}), quick=args.quick, use_force=args.use_force,
        workers=args.workers, timeout_s=check_timeout(args.timeout), max_evals=args.max_evals,
        cache_path=out / EVALUATIONS)


def claim(out: Path, args) -> None:
    """Own the fit directory (locked); a new fit refuses one that holds an earlier fit unless --force
    (or it is the default scratch directory), and then removes that fit's evaluations."""
    if args.resume and args.force:
        raise UsageError("--resume keeps the earlier fit's simulations; --force replaces them: give one of them")
    execution.lock_run_dir(out, "--resume" if args.resume else "--out")
    if args.resume:
        return
    found = [name for name in FIT_FILES if (out / name).exists()]
    scratch = out.resolve() == Path(DEFAULT_OUT).resolve()
    if found and not (args.force or scratch):
        raise UsageError(f"--out {out}: holds an earlier fit ({', '.join(found)}); use --resume {out} to continue it, "
                         "--force to replace it, or another directory")
    if (out / EVALUATIONS).exists():
        (out / EVALUATIONS).unlink()  # a new fit: the old one's simulations are of another problem


def main(args) -> int:
    try:
        problem = problem_from(args)
        out = problem.cache_path.parent
        progress = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
        result = calibrate.calibrate(problem, progress)
    except (UsageError, calibrate.CalibrationError, spec.SpecError, ValueError, OSError) as exc:
        print(str(exc).splitlines()[0] if str(exc) else type(exc).__name__, file=sys.stderr)
        return 2
    doc = {**result.to_dict(), "command": command_line()}
    results.atomic_write(out / "calibration.json", results.dumps(doc, indent=1))
    png = calibrate.plot_fit(result, out / "fit.png")
    print("\n".join(calibrate.summary_lines(result)))
    print(f"wrote {out / 'calibration.json'} and {png}", file=sys.stderr)
    return 0
