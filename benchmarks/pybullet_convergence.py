"""Convergence and speed of the PyBullet backends: the measured blocks of docs/backends/pybullet.md.

    .venv/bin/python benchmarks/pybullet_convergence.py [--quick | --dry | --only NAME]

Chain: the three shipped scenarios for 5-80 links and a time-step sweep; FEM: a uniform moment
against the circular arc (five meshes, two more time steps, two more Poisson ratios), the in-air
shipped scenarios and the gravity sag of the default finger; the adapter against the bare
stepSimulation on the same model; the error against real-time factor plot.
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # threaded BLAS on 80x80 matrices is 5-10x slower here

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from trhbench.metrics import circle_fit  # noqa: E402
from trhbench.studies.convergence import Bare, Column, Plot, Table, main  # noqa: E402
from trhbench.testing.scenarios import NO_GRAVITY, moment, ramp, toml_text  # noqa: E402

DOC = Path(__file__).resolve().parents[1] / "docs" / "backends" / "pybullet.md"
SHIPPED = ("fold_inflation", "grasp_cube", "underwater_drag")
SAG = toml_text("gravity_sag-v1", actuator=moment("0 mN*m"), simulation={"duration": "1.0 s", "output_interval": "10 ms"})


def arc(nu: float) -> str:
    """TOML text: 17 mN*m ramped on over 0.2 s, gravity off, on a finger of Poisson ratio nu."""
    return toml_text(f"fem_arc_nu{round(100 * nu)}-v1", finger={"damping_ratio": 1.0, "poisson_ratio": nu},
                     actuator=ramp("17 mN*m", 0.2, 0.6), environment=NO_GRAVITY,
                     simulation={"duration": "0.6 s", "output_interval": "50 ms"})


ARC_45 = arc(0.45)


def mesh(nx, ny, nz, **more) -> dict:
    return {"elements_length": nx, "elements_width": ny, "elements_thickness": nz, **more}


REFINED = ("elements_width", "elements_thickness")  # refined along with elements_length
MESHES = [mesh(5, 1, 1), mesh(10, 1, 1), mesh(20, 1, 2), mesh(20, 2, 2), mesh(30, 2, 3)]
CHAIN = ("scenario", "links", "dt", "tip_angle_error_pct", "order:tip_angle_error_pct", "tip_position_error_rel",
         "curvature_error_rel", "contact_force_error_pct", "steps_per_s", "realtime_factor", "setup_s")
FEM = ("settings", "tip_angle_error_pct", "tip_position_error_rel", "steps_per_s", "realtime_factor", "setup_s")


def arc_residual(r) -> str:
    """The final centreline's largest distance from its least-squares circle [L]."""
    shape = r["shape"]
    return f"{circle_fit(shape['x_m'], shape['z_m'])[1] / shape['s_m'][-1]:.3g}"


def stretch(r) -> str:
    """The final centreline's length over its rest length, minus 1 [%]."""
    shape = r["shape"]
    return f"{100 * (np.hypot(*np.diff([shape['x_m'], shape['z_m']])).sum() / shape['s_m'][-1] - 1):+.3f}"


ARC_RESIDUAL, STRETCH = Column("arc residual [L]", arc_residual), Column("centreline stretch [%]", stretch)

PARTS = [
    Table("chain-links", ("pybullet_chain",), SHIPPED, CHAIN, [{"links": n, "dt": 1e-3} for n in (5, 10, 20, 40, 80)]
          + [{"links": 80, "dt": 5e-4}], order="links"),  # the grasp's tip impact needs a shorter step on 1.25 mm links
    Table("chain-dt", ("pybullet_chain",), SHIPPED, CHAIN, {"links": [10], "dt": [5e-3, 2e-3, 1e-3, 5e-4]}, order="dt"),
    Bare("chain-bare", ("pybullet_chain",), SHIPPED, ({"links": 10}, {"links": 20}, {"links": 40})),
    Table("fem-arc", ("pybullet_fem",), (ARC_45,), (*FEM[:3], ARC_RESIDUAL, STRETCH, *FEM[3:]),
          [{**m, "cfl": 0.5} for m in MESHES] + [mesh(10, 1, 1, cfl=c) for c in (0.25, 1.0)], order="elements_length",
          along=REFINED),
    Table("fem-arc-nu", ("pybullet_fem",), tuple(arc(nu) for nu in (0.3, 0.2)),
          ("scenario", *FEM[:3], ARC_RESIDUAL, STRETCH), [mesh(10, 1, 1)]),
    Table("fem-shipped", ("pybullet_fem",), SHIPPED[:2], ("scenario", *FEM[:2], "order:tip_angle_error_pct", *FEM[2:]),
          [mesh(5, 1, 1), mesh(10, 1, 1), mesh(20, 1, 2), mesh(30, 2, 3)], order="elements_length", along=REFINED),
    Table("fem-sag", ("pybullet_fem",), (SAG,), FEM, MESHES),
    Bare("fem-bare", ("pybullet_fem",), (ARC_45, SAG), (mesh(10, 1, 1), mesh(20, 1, 2))),
    Plot("plot", DOC.parent / "pybullet_error_vs_rtf.png", ("chain-links:fold_inflation", "fem-shipped:fold_inflation",
                                                          "fem-arc"),
         title="PyBullet backends: accuracy against speed (one run, 2 shared cores)"),
]

if __name__ == "__main__":  # the fork server re-imports this module in each case's process
    sys.exit(main(DOC, PARTS))
