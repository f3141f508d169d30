"""Cross-engine calibration table: every backend fitted to the dynamic reference of
`underwater_release` with E and C_D free; how far each lands from the true (the scenario's) values.

    python benchmarks/calibration_table.py [--budget S] [--backend NAME ...]

Writes results/calibration.md and results/calibration.json. A backend whose fit would take longer
than --budget (from one timed simulation) is re-timed with its quick settings, then skipped with
the measured estimate; each row says which settings it used.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from trhbench import spec
from trhbench.backends import registry  # noqa: E402
from trhbench.run import results  # noqa: E402
from trhbench.studies import calibrate as cal  # noqa: E402

SCENARIO = "underwater_release"
PARAMS = {"finger.youngs_modulus": (1e6, 1e7), "environment.drag_coefficient": (0.1, 10.0)}  # E TPU range x2 each way; C_D 0.1-10
# Simulations a 2-parameter fit takes: 12-13 measured on mujoco_chain and pymunk (4 iterations of 3).
EXPECTED_SIMULATIONS = 13
CACHE = ROOT / "runs" / "calibration_table"
COMMAND = "python benchmarks/calibration_table.py"


ISOLATE_ABOVE_S = 5.0  # slower simulations run in worker processes: the ~1 s process start is then minor


def problem(backend: str, target: cal.Target, quick: bool, workers: int = 1) -> cal.Problem:
    data, source = cal.load_raw(SCENARIO)
    params = [cal.parse_parameter(n, lo, hi, data, source) for n, (lo, hi) in PARAMS.items()]
    name = f"{backend}{'-quick' if quick else ''}.json"
    return cal.Problem(data, source, backend, params, target, quick=quick, cache_path=CACHE / name, workers=workers)


def time_one(backend: str, target: cal.Target, quick: bool) -> float:
    """Seconds of one simulation at the start values, in a worker process (an engine that cannot be
    built twice in one process still gets its row); kept in the cache, so the fit re-uses it."""
    p = problem(backend, target, quick, workers=2)
    return float(cal.Evaluator(p).series([cal.initial_values(p)])[0]["wall_s"])


def row(backend: str, target: cal.Target, budget_s: float) -> dict:
    """One backend's fit, or why it was not fitted."""
    missing = registry.missing(backend)
    if missing:
        return {"backend": backend, "status": "skipped", "why": f"not installed: {', '.join(missing)}"}
    for quick in (False, True):
        try:
            one = time_one(backend, target, quick)
        except cal.CalibrationError as exc:
            status = "unsupported" if ": unsupported: " in str(exc) else "failed"
            return {"backend": backend, "status": status, "why": str(exc).split(": ", 2)[-1][:200]}
        if one * EXPECTED_SIMULATIONS <= budget_s:
            try:
                return fitted(backend, target, quick, one)
            except cal.CalibrationError as exc:
                return {"backend": backend, "status": "failed", "why": str(exc)[:200]}
    return {"backend": backend, "status": "skipped", "why": f"one quick simulation took {one:.0f} s: a fit of "
            f"~{EXPECTED_SIMULATIONS} would take ~{one * EXPECTED_SIMULATIONS / 60:.0f} min (budget {budget_s:g} s)"}


def fitted(backend: str, target: cal.Target, quick: bool, one_s: float) -> dict:
    print(f"{backend}: fitting ({'quick' if quick else 'default'} settings, {one_s:.1f} s a simulation)", file=sys.stderr)
    p = problem(backend, target, quick, workers=2 if one_s > ISOLATE_ABOVE_S else 1)
    result = cal.calibrate(p, progress=lambda line: print(f"  {backend}: {line}", file=sys.stderr))
    truth = cal.initial_values(problem(backend, target, quick))
    rows = [{**r, "true": float(t), "error_pct": 100 * (r["value"] - t) / t} for r, t in zip(result.parameters, truth)]
    return {"backend": backend, "status": "fitted", "quick": quick, "parameters": rows,
            "residual_rms_deg": result.residual_rms["tip_angle_deg"], "simulations": result.simulations,
            "wall_s": result.wall_s + one_s, "correlations": result.correlations, "message": result.message}


def markdown(rows: list[dict], target: cal.Target, ref_error: float | None) -> str:
    out = ["# Cross-engine calibration: E and C_D fitted to the dynamic reference of underwater_release", "",
           f"Regenerate: `{COMMAND}` (each fit alone: `bench calibrate {SCENARIO} --backend NAME "
           + " ".join(f"--param {n}={lo:g}:{hi:g}" for n, (lo, hi) in PARAMS.items()) + "`).", "",
           f"Target: {target.label}, {target.t_s.size} samples over {target.t_s[-1]:g} s"
           + (f" (its own error estimate {ref_error:.3g} deg)" if ref_error is not None else "")
           + ". True values: the scenario's, E = 3 MPa, C_D = 1.2. Fits start at the true values, so the "
             "distance they move is each engine's model error expressed in parameters. Intervals: 95 %, "
             "from the Jacobian (J^T J covariance scaled by the residual variance) — they measure how well "
             "the target pins a parameter for that engine, not the engine's error.", "",
           "| backend | settings | E [MPa] (95 % CI) | E vs true | C_D (95 % CI) | C_D vs true | residual RMS [deg] | simulations | wall [s] |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(_line(r))
    out += ["", "Not identifiable: a parameter whose 95 % interval spans more than a factor 10 either way, or "
            "whose Jacobian column is zero (the engine's answer does not depend on it)."]
    return "\n".join(out) + "\n"


def _line(r: dict) -> str:
    if r["status"] != "fitted":
        return f"| {r['backend']} | {r['status']}: {r['why']} | | | | | | | |"
    cells = []
    for p, scale in zip(r["parameters"], (1e-6, 1.0)):
        ci = "unbounded" if p["ci_low"] is None else f"{p['ci_low'] * scale:.4g}–{p['ci_high'] * scale:.4g}"
        flag = "" if p["identifiable"] else " **not identifiable**"
        cells += [f"{p['value'] * scale:.4g} ({ci}){flag}", f"{p['error_pct']:+.1f} %"]
    return (f"| {r['backend']} | {'quick' if r['quick'] else 'default'} | " + " | ".join(cells)
            + f" | {r['residual_rms_deg']:.3g} | {r['simulations']} | {r['wall_s']:.0f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=120.0, help="seconds a backend's fit may take (estimated)")
    ap.add_argument("--backend", action="append", help="backends (default: all registered)")
    args = ap.parse_args(argv)
    scenario = spec.load(SCENARIO)
    target = cal.target_from_reference(scenario)
    from trhbench.run.runner import reference_for

    ref_error = reference_for(scenario)["dynamic"].get("error_deg")
    rows = [row(b, target, args.budget) for b in (args.backend or list(registry.BUILTIN))]
    doc = {"scenario": scenario.id, "spec_hash": scenario.spec_hash, "target": target.label, "command": COMMAND,
           "parameters": {n: list(b) for n, b in PARAMS.items()}, "budget_s": args.budget, "rows": rows,
           "manifest": results.manifest(["python", "benchmarks/calibration_table.py", *(argv or sys.argv[1:])])}
    results.atomic_write(ROOT / "results" / "calibration.json", results.dumps(doc, indent=1))
    results.atomic_write(ROOT / "results" / "calibration.md", markdown(rows, target, ref_error))
    print((ROOT / "results" / "calibration.md").read_text(encoding="utf-8"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
