"""Runs one scenario x backend case in its own process: `python -m trhbench.worker CASE.json OUT.json`.

Writes the case's `Trace` (raw observations and timings, no metrics) to OUT.json; the parent turns
it into a record. A crash, hang or NaN in the engine can only take this process down.

A batch (`{"batch": [case, ...]}` in CASE.json, OUT a folder) runs its cases one after another in
this process and writes each trace to OUT/<k>.json the moment it finishes, so a crash in case k
loses none of the cases before it.
"""
from __future__ import annotations

import json
import os
import sys
import traceback

from trhbench import spec
from trhbench.backends import registry
from trhbench.backends.base import Unsupported
from trhbench.simulate import Session, output_times


def _version(name: str) -> str | None:
    try:
        return registry.load_class(name).version()
    except Exception:  # an engine that cannot even report its version still gets its row
        return None


def run(case: dict) -> dict:
    """One case through `simulate`: the trace as a dict with a status and message."""
    scenario = spec.load(case["scenario"])
    name = case["backend"]
    out = {"status": "ok", "message": "", "notes": [], "frames": [], "settings": {}}
    session = None
    try:
        session = Session(scenario, name, case.get("settings", {}), quick=case.get("quick", False))
        session.build()
        for t in output_times(scenario):
            session.step_to(float(t))
    except Unsupported as exc:
        out.update(status="unsupported", message=str(exc))
    except Exception as exc:  # every engine error becomes a failed row, never a lost run
        where = traceback.extract_tb(exc.__traceback__)[-1]
        out.update(status="failed", message=f"{type(exc).__name__}: {exc} (at {where.filename}:{where.lineno})")
    finally:
        if session is not None:
            out.update(session.close().to_dict(), status=out["status"], message=out["message"])
    if out.get("backend_version") is None:
        out["backend_version"] = _version(name)
    return out


def reference_job(job: dict) -> dict:
    """One part ("static" or "dynamic") of a scenario's references, with a status."""
    from trhbench import reference

    try:
        scenario = spec.load(job["scenario"])
        return {"status": "ok", "reference": getattr(reference, job["reference"])(scenario)}
    except Exception as exc:  # overflow-sized inputs and the like: a problem on the scenario, not a crash
        return {"status": "failed", "message": f"{type(exc).__name__}: {exc}"}


def dispatch(job: dict) -> dict:
    """A reference job or a case."""
    return reference_job(job) if "reference" in job else run(job)


def run_batch(cases: list[dict], out_dir: str) -> None:
    """Each case through `run`, in order, its trace written to out_dir/<k>.json as it finishes."""
    for k, case in enumerate(cases):
        write_json(os.path.join(out_dir, f"{k}.json"), run(case))


def write_json(path: str, result: dict) -> None:
    """The result at path, whole or not at all (the parent polls for it while the worker runs)."""
    text = json.dumps(result)  # one C-encoder call: 2-3x faster than json.dump for many frames
    with open(path + ".part", "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(path + ".part", path)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    with open(argv[0], encoding="utf-8") as fh:
        case = json.load(fh)
    if "batch" in case:
        run_batch(case["batch"], argv[1])
        return 0
    write_json(argv[1], dispatch(case))
    return 0


if __name__ == "__main__":
    sys.exit(main())
