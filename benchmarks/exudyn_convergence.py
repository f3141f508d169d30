"""Convergence and speed of the exudyn_beam backend: the measured blocks of docs/backends/exudyn.md.

    .venv/bin/python benchmarks/exudyn_convergence.py [--quick | --dry | --only NAME]

Static solver: tip angle and curvature profile against the reference for both element types on the
uniform-moment arc and on fold_inflation; the dynamic solver on fold_inflation; time step and contact
stiffness; the shipped scenarios with both solvers; the advance loop against Exudyn's bare
SolveDynamic on the same model.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from trhbench import spec
from trhbench.run.simulate import Session, simulate
from trhbench.studies.convergence import Block, Table, main
from trhbench.testing.scenarios import ramped_arc

DOC = Path(__file__).resolve().parents[1] / "docs" / "backends" / "exudyn.md"
ELEMENTS = [4, 8, 16, 32, 64]
FORCE = ("tip_angle_error_pct", "contact_force_error_pct", "wall_s")


def overhead(ctx) -> str:
    """Adapter steps/s (advance at the output interval, the pre-step function setting the rest
    curvature) against one bare SolveDynamic over the duration with a constant rest curvature."""
    sc, adapter, bare = spec.load("fold_inflation"), [], []
    for _ in range(1 if ctx.quick else 3):
        trace = simulate(sc, "exudyn_beam", record="final")
        adapter.append(trace.steps / trace.wall_s)
        with Session(sc, "exudyn_beam") as run:  # built, never advanced: Exudyn's own solver runs it
            b = run.backend
            b.mbs.SetPreStepUserFunction(0)
            b._set_rest_curvature(b.act.moment(sc.simulation.duration, 0.0))
            start = time.perf_counter()
            b.mbs.SolveDynamic(b.sim)
            bare.append(b.sim.timeIntegration.numberOfSteps / (time.perf_counter() - start))
    return ("| scenario | adapter steps/s | bare SolveDynamic steps/s | adapter / bare |\n|---|---|---|---|\n"
            f"| fold_inflation | {max(adapter):,.0f} | {max(bare):,.0f} | {max(adapter) / max(bare):.2f} |")


PARTS = [
    Table("static", ("exudyn_beam",), (ramped_arc(), "fold_inflation"),
          ("scenario", "element", "n_elements", "tip_angle_error_pct", "order:tip_angle_error_pct", "curvature_error_rel",
           "wall_s"), {"element": ["ancf", "beam2d"], "n_elements": ELEMENTS, "solver": ["static"]}, order="n_elements"),
    Table("dynamic", ("exudyn_beam",), ("fold_inflation",),
          ("n_elements", "tip_angle_error_pct", "order:tip_angle_error_pct", "wall_s", "steps", "realtime_factor"),
          {"n_elements": ELEMENTS}, order="n_elements"),
    Table("steps-fold", ("exudyn_beam",), ("fold_inflation",), ("dt", *FORCE), {"dt": [4e-3, 2e-3, 1e-3, 5e-4]}),
    Table("steps-grasp", ("exudyn_beam",), ("grasp_cube",), ("dt", "contact_stiffness", *FORCE),
          {"dt": [2e-3, 1e-3], "contact_stiffness": [3e3, 1e4, 3e4, 1e5]}),
    Table("shipped", ("exudyn_beam",), ("fold_inflation", "grasp_cube", "underwater_drag"),
          ("scenario", "solver", *FORCE, "realtime_factor"), {"solver": ["static", "dynamic"]}),
    Block("overhead", overhead),
]

if __name__ == "__main__":  # the fork server re-imports this module in each case's process
    sys.exit(main(DOC, PARTS))
