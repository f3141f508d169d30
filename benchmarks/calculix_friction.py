"""The independent check of the frictional reference: CalculiX at Poisson ratio 0, refined.

The 3-D solid with nu = 0 has no plate (anticlastic) stiffening, so its bending stiffness is the
beam's EI; it has the rounded tip cap (C3D6 wedges), surface-to-surface Coulomb friction and a
quasi-static load path, so it includes the cap's rolling that the reference leaves out. Each case
is refined (elements along the length and through the thickness doubled) until the contact
force changes by less than REFINE_TOL between meshes, and its finest mesh is compared with the
frictional reference (`trhbench.reference.static`): F_n and F_t along the reference's contact
normal and tangent, as the metric registry reads them.

Run: .venv/bin/python benchmarks/calculix_friction.py [--publish]   (about 15 minutes on 2 cores)
--publish writes results/calculix_friction.md.
"""
from __future__ import annotations

import dataclasses
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

from trhbench import reference, spec
from trhbench.backends import registry
from trhbench.run.simulate import simulate

REFINE_TOL = 0.5  # [%] change of |F| between two meshes that ends the refinement
MESHES = ((20, 2, 2), (40, 2, 4), (80, 2, 8))  # elements along L, across w, through h
# a narrow edge is resolved by the elements along L: refined there first (4 through h are enough)
EDGE_MESHES = ((40, 2, 4), (80, 2, 4), (160, 2, 4))
TIMEOUT = 3600.0  # [s] of one ccx run: the finest meshes take long on a busy 2-core machine
OUT = Path(__file__).resolve().parents[1] / "results" / "calculix_friction.md"


def propped(friction: float) -> spec.Scenario:
    """The finger's body on a 4 mm frictional edge at 0.9 L under a constant moment EI/L (the
    propped cantilever of `bench validate`'s frictional_support family)."""
    f = dict(length=0.14, width=0.016, thickness=0.005, youngs_modulus=3.4e6, poisson_ratio=0.45, density=1150.0)
    ei = f["youngs_modulus"] * f["width"] * f["thickness"] ** 3 / 12
    m = ei / f["length"]
    return spec.from_dict({
        "id": f"propped_friction_{round(100 * friction)}-v1", "finger": f,
        "actuator": {"model": "constant_moment", "moment": {"times": [0, 1.0, 2.0], "values": [0, m, m]}},
        "environment": {"gravity": [0, 0, 0], "medium": "air"},
        "simulation": {"duration": 2.0, "output_interval": 0.01},
        "obstacles": [{"shape": "box", "size": [0.004, 0.048, 0.01], "position": [0.126, 0.0, -0.0077],
                       "friction": friction}]})


def cases() -> list[tuple[str, spec.Scenario, tuple]]:
    """(name, scenario, meshes from coarse to fine)."""
    return [("grasp_cube_friction", spec.load("grasp_cube_friction"), MESHES),
            ("grasp_cube_underwater", spec.load("grasp_cube_underwater"), MESHES),
            ("propped edge, mu 0.3", propped(0.3), EDGE_MESHES)]


def at_nu0(sc: spec.Scenario) -> spec.Scenario:
    return dataclasses.replace(sc, finger=dataclasses.replace(sc.finger, poisson_ratio=0.0))


def components(final: dict, ref: dict) -> tuple[float, float, float]:
    """|F|, and F along the reference's contact normal and tangent t = (n_z, 0, -n_x) [N]."""
    f, n = np.asarray(final["contact_force_n"], float), np.asarray(ref["contact_normal"], float)
    return float(np.linalg.norm(f)), float(f @ n), float(f @ np.array([n[2], 0.0, -n[0]]))


def pct(value: float, ref: float) -> str:
    return f"{100 * (value - ref) / abs(ref):+.2f} %" if abs(ref) > 1e-12 else "—"


def study(name: str, sc: spec.Scenario, meshes: tuple) -> list[str]:
    """Rows of one case: each mesh until converged, then the verdict."""
    sc = at_nu0(sc)
    ref = reference.static(sc)
    rows, previous = [], None
    for nx, ny, nz in meshes:
        t0 = time.perf_counter()
        try:
            final = simulate(sc, "calculix", {"elements_length": nx, "elements_width": ny,
                                              "elements_thickness": nz, "timeout": TIMEOUT}).final
        except RuntimeError as exc:  # a row, not the end of the study
            rows.append(f"| {name} | {nx}x{ny}x{nz} | failed: {exc} | | | | | | |")
            break
        wall = time.perf_counter() - t0
        total, fn, ft = components(final, ref)
        change = "—" if not previous else f"{100 * abs(total / previous - 1):.2f} %"  # none after a missed contact
        rows.append(f"| {name} | {nx}x{ny}x{nz} | {math.degrees(final['tip_angle_rad']):.2f} "
                    f"({pct(math.degrees(final['tip_angle_rad']), ref['tip_angle_deg'])}) | {fn:.4f} "
                    f"({pct(fn, ref['contact_normal_force_n'])}) | {ft:.4f} ({pct(ft, ref['contact_tangential_force_n'])}) "
                    f"| {change} | {ref['tip_angle_deg']:.2f} | {ref['contact_normal_force_n']:.4f} | "
                    f"{ref['contact_tangential_force_n']:.4f} | {wall:.0f} |")
        print(rows[-1], flush=True)
        if previous and abs(total / previous - 1) * 100 < REFINE_TOL:
            break
        previous = total
    return rows


HEAD = ("| case (nu = 0) | mesh | tip [deg] (err) | F_n [N] (err) | F_t [N] (err) | \\|F\\| change from the "
        "coarser mesh | ref tip [deg] | ref F_n [N] | ref F_t [N] | wall [s] |\n|---|---|---|---|---|---|---|---|---|---|")


def main(publish: bool) -> None:
    print(HEAD, flush=True)
    rows = [row for name, sc, meshes in cases() for row in study(name, sc, meshes)]
    if publish:
        OUT.write_text("\n".join([
            "# CalculiX at nu = 0 against the frictional reference", "",
            "- produced by: `.venv/bin/python benchmarks/calculix_friction.py --publish`",
            f"- {registry.load_class('calculix').version()}, {platform.machine()}, {time.strftime('%Y-%m-%d')}",
            "- the finger's Poisson ratio set to 0 (no 3-D plate stiffening: the solid bends with the beam's EI); "
            "rounded tip cap of C3D6 wedges, surface-to-surface Coulomb friction, static load path",
            f"- each case refined (grasps: elements along L and through h doubled; the edge: along L) until |F| changes by less than "
            f"{REFINE_TOL} % from the coarser mesh; the last row of a case is its converged value",
            "- errors against `trhbench.reference.static` of the same nu = 0 spec (the discrete elastica with "
            "Coulomb contact along the load path); F_n, F_t along the reference's contact normal and tangent", "",
            HEAD, *rows, ""]), encoding="utf-8")
        print(f"wrote {OUT}")


if __name__ == "__main__":
    main("--publish" in sys.argv[1:])
