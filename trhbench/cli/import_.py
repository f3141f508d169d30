"""`bench import FILE --tool T --scenario NAME --into DIR`: results computed elsewhere join a run."""
from __future__ import annotations

import math
import sys
from pathlib import Path

from trhbench import metrics, spec
from trhbench.run import results
from trhbench.physics.actuation import Actuation
from trhbench.run.execution import check_writable, lock_run_dir, references_for
from trhbench.run import simulate


def add_parser(sub) -> None:
    p = sub.add_parser("import", help="add external results (a documented CSV) to a run directory")
    p.add_argument("file", metavar="FILE", help="CSV as in docs/external-results.md")
    p.add_argument("--tool", required=True, choices=("abaqus", "sofa", "solidworks", "other"))
    p.add_argument("--scenario", required=True, metavar="NAME|FILE")
    p.add_argument("--into", required=True, metavar="DIR", help="run directory (created if missing)")


def score(record: dict, scenario: spec.Scenario, ref: dict) -> None:
    """Metrics of an imported record against the reference `ref`, when its last row is at the scenario's final load."""
    from trhbench.reference import Reference

    series = record["series"]
    final_p = Actuation(scenario).supply_pressure(scenario.simulation.duration)
    last_p = series["pressure_pa"][-1]
    if abs(last_p - final_p) > 0.01 * max(abs(final_p), 1.0):
        record["notes"].append(f"not scored: the last row is at {last_p:g} Pa, the scenario ends at {final_p:g} Pa")
        return
    timing = {"wall_s": None, "setup_s": None, "sim_time_s": scenario.simulation.duration, "steps": None}
    record["metrics"] = metrics.compute(scenario, _frames(record), timing, Reference(ref))


def _frames(record: dict) -> list[dict]:
    """The imported rows as the runner's frames: tip angle and force per row, the centreline on the last."""
    series, shape = record["series"], record.get("shape") or {}
    frames = [{"t_s": t, "tip_angle_rad": math.radians(a), "x_m": [], "z_m": [],
               "contact_force_n": None if f is None else [f, 0.0, 0.0]}
              for t, a, f in zip(series["t_s"], series["tip_angle_deg"], series["contact_force_n"])]
    frames[-1].update(x_m=shape.get("x_m", []), z_m=shape.get("z_m", []))
    return frames


def main(args) -> int:
    from trhbench.outputs import importer

    try:
        scenario = simulate.load(spec.resolve(args.scenario))
        records = importer.import_results(args.file, args.tool, args.scenario, args.into)
        run_dir = Path(args.into)
        lock_run_dir(run_dir, "--into")  # before reading results.json: a run may be writing it
        doc = _run_doc(run_dir)
    except (spec.SpecError, importer.CsvFormatError, OSError, ValueError) as exc:
        print(_one_line(exc), file=sys.stderr)
        return 2
    key = results.reference_key(scenario.id, scenario.spec_hash)
    if key not in doc["references"]:
        doc["references"].update(references_for([scenario]))
    for record in records:
        score(record, scenario, doc["references"][key])
    same = (records[0]["backend"], scenario.id, scenario.spec_hash)
    doc["records"] = [r for r in doc["records"] if (r["backend"], r["scenario"], r.get("spec_hash")) != same] + records
    doc["manifest"].setdefault("imports", []).append(
        {"file": str(args.file), "tool": args.tool, "scenario": scenario.id, "sha256": records[0]["settings"]["sha256"]})
    results.atomic_write(run_dir / "results.json", results.dumps(doc, indent=1))
    results.atomic_write(run_dir / "results.csv", results.to_csv(doc["records"]))
    print(f"added {len(records)} record(s) from {args.file} to {run_dir / 'results.json'}", file=sys.stderr)
    return 0


def _one_line(exc: Exception) -> str:
    """An error as one line: an OSError as 'FILE: reason' (no errno tuple)."""
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    return str(exc)


def _run_doc(run_dir: Path) -> dict:
    """The run's results document, a new empty one if DIR has none (ValueError if DIR is unusable)."""
    if run_dir.exists() and not run_dir.is_dir():
        raise ValueError(f"--into {run_dir}: exists and is not a directory")
    if not (run_dir / "results.json").exists():
        check_writable(run_dir, "--into")
        results.write(run_dir, [], {}, command=["bench", *sys.argv[1:]])
    return results.read(run_dir)
