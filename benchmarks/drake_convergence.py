"""drake_fem: mesh refinement and time step on the arc, the adapter against Drake's bare step, and the
shipped scenarios at the defaults: the measured blocks of docs/backends/drake.md.

    .venv/bin/python benchmarks/drake_convergence.py [--quick | --dry | --only NAME]   # about 3 minutes on 2 cores
"""
from __future__ import annotations

import sys
from pathlib import Path

from trhbench.studies.convergence import Bare, Table, main

DOC = Path(__file__).resolve().parents[1] / "docs" / "backends" / "drake.md"
ARC = {"id": "drake_arc-v1", "finger": {"damping_ratio": 1.0},  # 5 mN*m from t = 0, gravity off, settled by 0.6 s
       "actuator": {"model": "constant_moment", "moment": "5 mN*m"}, "environment": {"gravity": [0, 0, 0]},
       "simulation": {"duration": "0.6 s", "output_interval": "0.1 s"}}
SHAPES = ((10, 1, 1), (20, 1, 2), (40, 1, 2), (40, 1, 4), (40, 2, 4), (80, 1, 4), (40, 1, 6))
SHIPPED = ("fold_inflation", "grasp_cube", "grasp_cube_friction", "wrap_edge", "underwater_drag",
           "underwater_release", "grasp_cube_underwater")


def mesh(shape, **more) -> dict:
    return {**dict(zip(("elements_length", "elements_width", "elements_thickness"), shape)), **more}


PARTS = [
    Table("refinement", ("drake_fem",), (ARC,), ("settings", "tip_angle_deg", "tip_angle_error_pct", "wall_s",
                                               "engine_share"), [mesh(s) for s in SHAPES]),
    Table("dt", ("drake_fem",), (ARC,), ("dt", "tip_angle_deg", "self:tip_angle", "order:self:tip_angle", "wall_s"),
          {**{k: [v] for k, v in mesh((20, 1, 2)).items()}, "dt": [2e-2, 1e-2, 5e-3, 2e-3, 1e-3]}, order="dt"),
    Bare("bare", ("drake_fem",), (ARC,), (mesh((20, 1, 2)), mesh((40, 1, 4)))),
    Table("shipped", ("drake_fem",), SHIPPED, ("scenario", "tip_angle_deg", "contact_force_n", "contact_force_error_pct",
                                              "setup_s", "wall_s", "steps")),
]

if __name__ == "__main__":  # the fork server re-imports this module in each case's process
    sys.exit(main(DOC, PARTS))
