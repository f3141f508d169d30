"""Convergence and speed of the PyElastica rod backend: the measured blocks of docs/backends/pyelastica.md.

    .venv/bin/python benchmarks/pyelastica_convergence.py [--quick | --dry | --only NAME]

Error against the elastica reference versus the number of elements (settled constant moment with
gravity) and versus the time step (fold inflation, against the finest step), the largest stable
step, the shipped scenarios at the default and quick settings, and the adapter against
PyElastica's bare step on the same rod.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

from trhbench.run.simulate import Session
from trhbench.studies.convergence import Bare, Block, Table, main
from trhbench.testing.scenarios import settled_moment

DOC = Path(__file__).resolve().parents[1] / "docs" / "backends" / "pyelastica.md"
SHIPPED = ("fold_inflation", "grasp_cube", "underwater_drag")
ERRORS = ("tip_angle_error_pct", "tip_position_error_rel")


def largest_stable(ctx) -> str:
    """fold_inflation to 0.4 s at growing cfl: ok while finite and within 0.5 deg of the cfl-0.5 run."""
    out = ["| n_elements | cfl | dt [us] | result |", "|---|---|---|---|"]
    for n in (10,) if ctx.quick else (10, 20, 40):
        with Session("fold_inflation", "pyelastica", {"n_elements": n}) as base:
            theta0 = base.step_to(0.4)["tip_angle_rad"]
        for cfl in (0.7, 1.0, 1.3, 1.7):
            with Session("fold_inflation", "pyelastica", {"n_elements": n, "cfl": cfl}) as run:
                try:
                    theta = run.step_to(0.4)["tip_angle_rad"]
                    result = "ok" if abs(math.degrees(theta - theta0)) < 0.5 else f"wrong ({math.degrees(theta):.1f} deg)"
                except (RuntimeError, FloatingPointError, ValueError) as exc:
                    result = f"blew up ({type(exc).__name__})"
            out.append(f"| {n} | {cfl} | {run.backend.dt * 1e6:.3g} | {result} |")
            if result != "ok":
                break
    return "\n".join(out)


PARTS = [
    Table("elements", ("pyelastica",), (settled_moment("1.0 s"),), ("n_elements", "tip_angle_deg", "tip_angle_ref_deg", ERRORS[0],
                                                  "order:" + ERRORS[0], ERRORS[1], "order:" + ERRORS[1]),
          {"n_elements": [5, 10, 20, 40, 80]}, order="n_elements"),
    Table("dt", ("pyelastica",), ("fold_inflation",), ("cfl", "self:trajectory", "order:self:trajectory", *ERRORS),
          {"n_elements": [20], "cfl": [1.0, 0.7, 0.5, 0.35, 0.25]}, order="cfl"),
    Block("largest-stable", largest_stable),
    Table("shipped", ("pyelastica",), SHIPPED, ("scenario", "settings", "tip_angle_deg", "tip_angle_ref_deg", *ERRORS,
                                               "contact_force_error_pct", "setup_s", "steps_per_s", "realtime_factor"),
          ({}, {"quick": True})),
    Bare("bare", ("pyelastica",), ("fold_inflation", "underwater_drag", "underwater_release"),
         ({"n_elements": 20}, {"n_elements": 40})),
]

if __name__ == "__main__":  # the fork server re-imports this module in each case's process
    sys.exit(main(DOC, PARTS))
