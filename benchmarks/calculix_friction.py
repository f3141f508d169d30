"""The independent check of the frictional reference: CalculiX at Poisson ratio 0, refined; the
measured blocks of results/calculix_friction.md.

    .venv/bin/python benchmarks/calculix_friction.py [--quick | --dry | --only NAME]   # about 15 minutes on 2 cores

The 3-D solid with nu = 0 has no plate (anticlastic) stiffening, so its bending stiffness is the
beam's EI; it has the rounded tip cap (C3D6 wedges), surface-to-surface Coulomb friction and a
quasi-static load path, so it includes the cap's rolling that the reference leaves out. Each case
is refined until |F| changes by less than REFINE_TOL between meshes.
"""
from __future__ import annotations

import sys
from pathlib import Path

from trhbench.studies.convergence import Table, main, variant

REFINE_TOL = 0.5  # [%] change of |F| between two meshes that ends the refinement
TIMEOUT_S = 3600.0  # one ccx run: the finest meshes take long on a busy 2-core machine
OUT = Path(__file__).resolve().parents[1] / "results" / "calculix_friction.md"
FINGER = {"length": 0.14, "width": 0.016, "thickness": 0.005, "youngs_modulus": 3.4e6, "poisson_ratio": 0.0,
          "density": 1150.0}
MOMENT = 3.4e6 * 0.016 * 0.005**3 / 12 / 0.14  # EI / L [N*m]
PROPPED = {  # the finger's body on a 4 mm edge at 0.9 L, mu 0.3 (`bench validate`'s frictional_support family)
    "id": "propped_friction_30_nu0-v1", "finger": FINGER,
    "actuator": {"model": "constant_moment", "moment": {"times": [0, 1.0, 2.0], "values": [0, MOMENT, MOMENT]}},
    "environment": {"gravity": [0, 0, 0], "medium": "air"}, "simulation": {"duration": 2.0, "output_interval": 0.01},
    "obstacles": [{"shape": "box", "size": [0.004, 0.048, 0.01], "position": [0.126, 0.0, -0.0077], "friction": 0.3}]}
COLUMNS = ("scenario", "settings", "tip_angle_deg", "tip_angle_error_pct", "contact_normal_force_n",
           "contact_normal_force_error_pct", "contact_tangential_force_n", "contact_tangential_force_error_n",
           "change:contact_force_n", "tip_angle_ref_deg", "contact_normal_force_ref_n",
           "contact_tangential_force_ref_n", "wall_s")


def meshes(*shapes) -> list[dict]:
    """Elements along L, across w, through h, coarse to fine (the `order` runs along the length)."""
    return [{"elements_length": nx, "elements_width": ny, "elements_thickness": nz, "timeout": TIMEOUT_S}
            for nx, ny, nz in shapes]


PARTS = [
    Table("grasps", ("calculix",), tuple(variant(n, f"{n}_nu0-v1", finger__poisson_ratio=0.0)
                                        for n in ("grasp_cube_friction", "grasp_cube_underwater")),
          COLUMNS, meshes((20, 2, 2), (40, 2, 4), (80, 2, 8)), order="elements_length", along=("elements_thickness",),
          timeout_s=TIMEOUT_S + 60, stop=("contact_force_n", REFINE_TOL)),
    # a narrow edge is resolved by the elements along L: refined there first (4 through h are enough)
    Table("edge", ("calculix",), (PROPPED,), COLUMNS, meshes((40, 2, 4), (80, 2, 4), (160, 2, 4)),
          order="elements_length", timeout_s=TIMEOUT_S + 60, stop=("contact_force_n", REFINE_TOL)),
]

if __name__ == "__main__":  # the fork server re-imports this module in each case's process
    sys.exit(main(OUT, PARTS))
