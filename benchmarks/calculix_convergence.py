"""Mesh convergence and wall time of the calculix backend; writes docs/backends/calculix.md.

Run: .venv/bin/python benchmarks/calculix_convergence.py   (a few minutes on 2 cores)
Constant moment without gravity (circular arc, exact) at nu = 0 and the spec's nu = 0.45, and the
fold_inflation scenario against the elastica, each at four mesh resolutions.

.venv/bin/python benchmarks/calculix_convergence.py --chambered   (about 5 minutes a nu)
PneuNet-style chambers pressurised by *DLOAD on their walls: tip angle at five pressures against
the first-order end-cap model (trhbench.interop.abaqus.chamber_moment_estimate), at nu = 0 and 0.45.
"""
from __future__ import annotations

import math
import sys
import time
import tomllib
from pathlib import Path

from trhbench import spec
from trhbench.reference import model
from trhbench.run.simulate import Session

DOC = Path(__file__).resolve().parent.parent / "docs" / "backends" / "calculix.md"
MESHES = ((10, 2, 2, "C3D8I"), (20, 2, 2, "C3D8I"), (40, 2, 4, "C3D8I"), (40, 4, 4, "C3D8I"),
          (20, 2, 2, "C3D20R"))
ARC = """id = "arc-v1"
[finger]
poisson_ratio = {nu}
[actuator]
model = "constant_moment"
moment = "30 mN*m"
[environment]
gravity = [0, 0, 0]
[simulation]
duration = "1 s"
"""


def run(sc, nx, ny, nz, element, solve_times=1, material="linear"):
    """(tip angle [deg], wall [s] of the solve, increments, "N ccx run(s)", fraction of wall in ccx)."""
    settings = {"elements_length": nx, "elements_width": ny, "elements_thickness": nz, "element": element,
                "solve_times": solve_times, "material": material}
    with Session(sc, "calculix", settings) as session:
        session.step_to(sc.simulation.duration)  # the whole load path: one solve
        runs, in_ccx = session.backend.ccx_runs, session.backend.ccx_seconds
    trace = session.trace
    return (math.degrees(trace.final["tip_angle_rad"]), trace.wall_s, trace.steps, f"{runs} ccx run(s)",
            in_ccx / trace.wall_s)


def rows(sc, reference_deg, solve_times=1, meshes=MESHES, material="linear"):
    out = []
    for nx, ny, nz, element in meshes:
        try:
            angle, wall, steps, runs, in_ccx = run(sc, nx, ny, nz, element, solve_times, material)
        except RuntimeError as exc:  # a failed solve is a result too
            out.append(f"| {nx}x{ny}x{nz} {element} {material} | failed: {str(exc)[:60]} | {reference_deg:.2f} | | | | | |")
            print(out[-1], flush=True)
            continue
        out.append(f"| {nx}x{ny}x{nz} {element} {material} | {angle:.2f} | {reference_deg:.2f} | {100 * (angle / reference_deg - 1):+.2f} % "
                   f"| {runs} | {steps} | {wall:.1f} | {100 * in_ccx:.0f} % |")
        print(out[-1], flush=True)
    return out


CHAMBER_MESH = (40, 4, 8)
PRESSURES = (2e4, 5e4, 1e5, 1.5e5, 2e5)  # Pa


def chambered_rows(nu: float) -> tuple[list[str], float]:
    """Tip angle of the chambered finger (gravity off) at PRESSURES against the end-cap model."""
    import dataclasses
    import subprocess
    import tempfile

    from trhbench.backends.calculix import _blocks
    from trhbench.interop import abaqus

    base = spec.load(spec.resolve("fold_inflation"))
    sc = dataclasses.replace(base, finger=dataclasses.replace(base.finger, poisson_ratio=nu),
                             environment=dataclasses.replace(base.environment, gravity=(0.0, 0.0, 0.0)))
    lines, mesh, _ = abaqus.chambered_deck_lines(sc, CHAMBER_MESH, PRESSURES)
    with tempfile.TemporaryDirectory() as tmp:
        Path(tmp, "ch.inp").write_text("\n".join(lines) + "\n")
        start = time.perf_counter()
        subprocess.run(["ccx", "-i", "ch"], cwd=tmp, capture_output=True, check=True)
        wall = time.perf_counter() - start
        blocks = _blocks(Path(tmp, "ch.dat").read_text())
    out = []
    for step, p in enumerate(PRESSURES, start=1):
        disp = blocks[float(step)][("displacements", "NFINGER")]
        pos = mesh.coords.copy()
        pos[disp[:, 0].astype(int) - 1] += disp[:, 1:]
        tip = mesh.nodes_where(0, CHAMBER_MESH[0])
        layer = mesh.grid[tip - 1, 2]
        v = pos[tip[layer == CHAMBER_MESH[2]] - 1].mean(axis=0) - pos[tip[layer == 0] - 1].mean(axis=0)
        estimate = math.degrees(abaqus.chamber_moment_estimate(sc.finger, CHAMBER_MESH, p)[1])
        out.append(f"| {nu:g} | {p / 1e3:g} | {math.degrees(math.atan2(v[0], v[2])):.2f} | {estimate:.2f} |")
        print(out[-1], flush=True)
    return out, wall


def write_section(marker: str, body: list[str]) -> None:
    """Replace the text between <!-- marker --> and <!-- /marker --> in the doc (or append it)."""
    text, head, tail = DOC.read_text(), f"<!-- {marker} -->", f"<!-- /{marker} -->"
    block = "\n".join([head, *body, tail])
    DOC.write_text(text.split(head)[0] + block + text.split(tail)[-1] if head in text else text + "\n" + block + "\n")


def main_chambered() -> None:
    body = ["", f"Measured by `.venv/bin/python benchmarks/calculix_convergence.py --chambered`; mesh "
            f"{'x'.join(map(str, CHAMBER_MESH))} C3D8I, 9 chambers 7.5 mm long, 10 mm wide, 2.25 mm tall "
            "above the mid-plane, gravity off.", "",
            "| nu | pressure [kPa] | tip angle [deg] | end-cap model [deg] |", "|---|---|---|---|"]
    walls = []
    for nu in (0.0, 0.45):
        rows_nu, wall = chambered_rows(nu)
        body += rows_nu
        walls.append(f"{wall:.0f} s at nu = {nu:g}")
    write_section("chambered", body + ["", "ccx wall time for the five pressures: " + ", ".join(walls) + ".", ""])


def main() -> None:
    head = ["| mesh (x·y·z), element, material | tip angle [deg] | reference [deg] | error | ccx runs | increments | wall [s] | in ccx |",
            "|---|---|---|---|---|---|---|---|"]
    tables = {}
    for nu in (0.0, 0.45):
        sc = spec.from_dict(tomllib.loads(ARC.format(nu=nu)))
        tables[f"arc, nu = {nu:g}"] = head + rows(sc, math.degrees(model.uniform_moment_tip_angle(sc, 1.0)))
    for nu in (0.0, 0.45):
        sc = spec.from_dict(tomllib.loads(ARC.format(nu=nu)))
        tables[f"arc, nu = {nu:g}"] += rows(sc, math.degrees(model.uniform_moment_tip_angle(sc, 1.0)),
                                            meshes=MESHES[1:3], material="neo_hooke")
    fold = spec.load(spec.resolve("fold_inflation"))
    ref = math.degrees(model.equilibrium(fold, fold.simulation.duration).tip_angle)
    tables["fold_inflation (flexor, gravity), solve_times = 1"] = head + rows(fold, ref)
    body = ["", f"Measured by `{' '.join(['.venv/bin/python', *sys.argv])}` (machine shared by ~8 "
            "engineers, 2 cores: wall times are noisy, compare within a table).", ""]
    for title, table in tables.items():
        body += [f"### {title}", "", *table, ""]
    write_section("measured", body)

if __name__ == "__main__":
    main_chambered() if "--chambered" in sys.argv else main()
