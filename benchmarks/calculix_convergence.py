"""Mesh convergence, wall time and the grasp rows of the calculix backend: the measured blocks of
docs/backends/calculix.md.

    .venv/bin/python benchmarks/calculix_convergence.py [--quick | --dry | --only NAME]

arc: constant moment without gravity (circular arc, exact) at nu = 0 and the spec's nu = 0.45;
fold: fold_inflation against the elastica; grasp: grasp_cube with each tip shape and Poisson ratio
against the reference solved for the same tip and finger (about 10 minutes); chambered: PneuNet-style
chambers pressurised by *DLOAD on their walls against the first-order end-cap model
(trhbench.interop.abaqus.chamber_moment_estimate), about 5 minutes a nu.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import tempfile
from pathlib import Path

from trhbench import spec
from trhbench.studies.convergence import Block, Table, main, variant
from trhbench.testing.scenarios import NO_GRAVITY, moment, toml_text

DOC = Path(__file__).resolve().parents[1] / "docs" / "backends" / "calculix.md"


def arc(nu: float) -> str:
    """TOML text: 30 mN*m at t = 0, gravity off, on a finger of Poisson ratio nu."""
    return toml_text(f"arc_nu{round(100 * nu)}-v1", finger={"poisson_ratio": nu}, actuator=moment("30 mN*m"),
                     environment=NO_GRAVITY, simulation={"duration": "1 s"})


def mesh(nx, ny, nz, element="C3D8I", **more) -> dict:
    return {"elements_length": nx, "elements_width": ny, "elements_thickness": nz, "element": element,
            "solve_times": 1, **more}


MESHES = [mesh(10, 2, 2), mesh(20, 2, 2), mesh(40, 2, 4), mesh(40, 4, 4), mesh(20, 2, 2, "C3D20R")]
COLUMNS = ("scenario", "settings", "tip_angle_deg", "tip_angle_ref_deg", "tip_angle_error_pct", "steps", "wall_s")
GRASP = ("scenario", "settings", "tip_angle_deg", "tip_angle_ref_deg", "tip_angle_error_deg", "contact_force_n",
         "contact_force_ref_n", "contact_force_error_pct")
CHAMBER_MESH = (40, 4, 8)
PRESSURES = (2e4, 5e4, 1e5, 1.5e5, 2e5)  # Pa


def grasp(tip: str, nu: float) -> dict:
    """grasp_cube with the finger's tip shape and Poisson ratio replaced."""
    return variant("grasp_cube", f"grasp_cube_{tip}_nu{round(100 * nu)}-v1", finger__tip=tip, finger__poisson_ratio=nu)


def chambered_rows(nu: float) -> tuple[list[str], float]:
    """Tip angle of the chambered finger (gravity off) at PRESSURES against the end-cap model, and ccx's wall [s]."""
    from trhbench.interop import abaqus, ccx

    base = spec.load(spec.resolve("fold_inflation"))
    sc = dataclasses.replace(base, finger=dataclasses.replace(base.finger, poisson_ratio=nu),
                             environment=dataclasses.replace(base.environment, gravity=(0.0, 0.0, 0.0)))
    lines, grid, _ = abaqus.chambered_deck_lines(sc, CHAMBER_MESH, PRESSURES)
    with tempfile.TemporaryDirectory() as tmp:
        proc, wall = ccx.run("\n".join(lines) + "\n", Path(tmp), job="ch", timeout=3600)
        if proc.returncode:
            raise RuntimeError("ccx failed on the chambered deck: " + ccx.errors(proc.stdout, Path(tmp), "ch"))
        blocks = ccx.blocks(Path(tmp, "ch.dat").read_text())
    out = []
    for step, p in enumerate(PRESSURES, start=1):
        disp = blocks[float(step)][("displacements", "NFINGER")]
        pos = grid.coords.copy()
        pos[disp[:, 0].astype(int) - 1] += disp[:, 1:]
        tip = grid.nodes_where(0, CHAMBER_MESH[0])
        layer = grid.grid[tip - 1, 2]
        v = pos[tip[layer == CHAMBER_MESH[2]] - 1].mean(axis=0) - pos[tip[layer == 0] - 1].mean(axis=0)
        estimate = math.degrees(abaqus.chamber_moment_estimate(sc.finger, CHAMBER_MESH, p)[1])
        out.append(f"| {nu:g} | {p / 1e3:g} | {math.degrees(math.atan2(v[0], v[2])):.2f} | {estimate:.2f} |")
    return out, wall


def chambered(ctx) -> str:
    body = [f"Mesh {'x'.join(map(str, CHAMBER_MESH))} C3D8I, 9 chambers 7.5 mm long, 10 mm wide, 2.25 mm tall "
            "above the mid-plane, gravity off.", "",
            "| nu | pressure [kPa] | tip angle [deg] | end-cap model [deg] |", "|---|---|---|---|"]
    walls = []
    for nu in (0.0,) if ctx.quick else (0.0, 0.45):
        rows, wall = chambered_rows(nu)
        body += rows
        walls.append(f"{wall:.0f} s at nu = {nu:g}")
    return "\n".join(body + ["", "ccx wall time for the five pressures: " + ", ".join(walls) + "."])


PARTS = [
    Table("arc", ("calculix",), (arc(0.0), arc(0.45)), COLUMNS,
          MESHES + [{**m, "material": "neo_hooke"} for m in MESHES[1:3]]),
    Table("fold", ("calculix",), ("fold_inflation",), COLUMNS, MESHES),
    Table("grasp", ("calculix",), (grasp("rounded", 0.45), grasp("rounded", 0.0), grasp("square", 0.45),
                                   grasp("square", 0.0)), GRASP, [mesh(40, 2, 4, solve_times=5)]),
    Table("grasp-mesh", ("calculix",), (grasp("rounded", 0.45),), GRASP, [mesh(80, 2, 8, solve_times=5)]),
    Block("chambered", chambered),
]

if __name__ == "__main__":  # the fork server re-imports this module in each case's process
    sys.exit(main(DOC, PARTS))
