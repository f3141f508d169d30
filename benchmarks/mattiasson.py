"""Every backend against Mattiasson's (1981) tip-loaded cantilever, P L^2 / EI = 1 ... 10: the
measured block of results/mattiasson.md.

The default finger (no actuator, gravity off, damping ratio 1) under a dead tip force along -z,
ramped over three first-mode periods and held for four; each engine at its defaults, its final
frame against the closed form (`trhbench.reference.closed_forms.tip_loaded_cantilever`, which reproduces
the digits of Mattiasson's Table 1 quoted for 1 ... 5: tests/reference/test_point_loads.py). A backend that
cannot apply a point load says `unsupported` with its reason.

    .venv/bin/python benchmarks/mattiasson.py [--quick | --dry] [BACKEND ...]
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

from trhbench.backends import registry
from trhbench.reference import closed_forms
from trhbench.run import runner
from trhbench.studies import families
from trhbench.studies.convergence import Block, main, scenario_file

LOADS = (1, 2, 3, 4, 5, 6, 7, 8, 9, 10)
FINGER = {"length": 0.1, "width": 0.02, "thickness": 0.006, "youngs_modulus": 3e6, "damping_ratio": 1.0}
OUT = Path(__file__).resolve().parents[1] / "results" / "mattiasson.md"


def scenario_data(k: float) -> dict:
    f = FINGER
    ei = f["youngs_modulus"] * f["width"] * f["thickness"] ** 3 / 12
    period = 1.0 / families.first_mode_hz(f)
    ramp, duration = round(3 * period, 4), round(7 * period, 4)
    return {"id": f"mattiasson_{k}-v1", "description": f"tip-loaded cantilever, P L^2 / EI = {k}", "finger": f,
            "actuator": {"model": "constant_moment", "moment": 0.0}, "environment": {"gravity": [0, 0, 0]},
            "simulation": {"duration": duration, "output_interval": duration / 20},
            "loads": [{"arclength": f["length"], "force": {"times": [0, ramp], "values": [0, k * ei / f["length"] ** 2]},
                       "direction": [0, 0, -1]}]}


def cell(record: dict, k: float) -> str:
    """Tip position error [% of L] / tip angle error [% of theta_0] against the closed form."""
    shape, angle = record.get("shape"), (record.get("metrics") or {}).get("tip_angle_deg")
    if record["status"] != "ok" or angle is None:
        return record["status"] if record["status"] != "ok" else "not settled"
    u, v, th = closed_forms.tip_loaded_cantilever(k)
    L = FINGER["length"]
    pos = 100 * math.hypot(1 - shape["x_m"][-1] / L - u, -shape["z_m"][-1] / L - v)
    return f"{pos:.2f} / {100 * (math.radians(angle) - th) / th:+.2f}"


def table(backends: list[str]):
    def make(ctx) -> str:
        loads = LOADS[:1] if ctx.quick else LOADS
        paths = {k: scenario_file(scenario_data(k), ctx.folder) for k in loads}
        cases = [runner.Case(paths[k], b) for b in (backends[:1] if ctx.quick else backends) for k in loads]
        records = runner.run_cases(cases, progress=ctx.progress)
        lines = ["| P L^2/EI | 1 - x/L | y/L | theta_0 [rad] |", "|---|---|---|---|"]
        lines += ["| {} | {:.5f} | {:.5f} | {:.5f} |".format(k, *closed_forms.tip_loaded_cantilever(k)) for k in loads]
        lines += ["", "| backend | " + " | ".join(f"{k}: pos / angle err [%]" for k in loads) + " |",
                  "|---|" + "---|" * len(loads)]
        rows = [records[i:i + len(loads)] for i in range(0, len(records), len(loads))]
        lines += [f"| {r[0]['backend']} | " + " | ".join(cell(c, k) for c, k in zip(r, loads)) + " |" for r in rows]
        notes = sorted({f"- {r['backend']}: {r['status']}: {r['message']}" for r in records if r["status"] != "ok"})
        return "\n".join(lines + (["", "Not run:", "", *notes] if notes else []))
    return make


if __name__ == "__main__":  # the fork server re-imports this module in each case's process
    names = [a for a in sys.argv[1:] if not a.startswith("-")] or list(registry.BACKENDS)
    sys.exit(main(OUT, [Block("table", table(names))], [a for a in sys.argv[1:] if a.startswith("-")]))
