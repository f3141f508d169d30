"""What remains of the CalculiX grasp row's error once it models the spec's tip: tip shape x
Poisson ratio x mesh, each against the reference solved for the same tip and finger.

Run: .venv/bin/python benchmarks/calculix_grasp.py   (about 10 minutes on 2 cores)
Prints markdown rows: tip, nu, mesh, CalculiX tip angle and contact force, the reference's, and
the errors. nu = 0 removes the solid's Poisson stiffening in bending (anticlastic curvature and
the clamp's restraint of it: the 3-D plate effect); the finer mesh bounds the discretisation.
"""
from __future__ import annotations

import dataclasses
import math
import sys

import numpy as np

from trhbench import reference, spec
from trhbench.run.simulate import simulate

CASES = (("rounded", 0.45, (40, 2, 4)), ("rounded", 0.45, (80, 2, 8)), ("rounded", 0.0, (40, 2, 4)),
         ("square", 0.45, (40, 2, 4)), ("square", 0.0, (40, 2, 4)))


def variant(tip: str, nu: float):
    """grasp_cube with the finger's tip shape and Poisson ratio replaced."""
    sc = spec.load("grasp_cube")
    return dataclasses.replace(sc, finger=dataclasses.replace(sc.finger, tip=tip, poisson_ratio=nu))


def main(cases=CASES) -> None:
    print("| tip | nu | mesh | CalculiX tip angle | reference | error | CalculiX force | reference | error |")
    print("|---|---|---|---|---|---|---|---|---|")
    for tip, nu, (nx, ny, nz) in cases:
        sc = variant(tip, nu)
        ref = reference.static(sc)
        try:
            final = simulate(sc, "calculix", {"elements_length": nx, "elements_width": ny, "elements_thickness": nz}).final
        except RuntimeError as exc:  # a row, not the end of the study
            print(f"| {tip} | {nu:g} | {nx}x{ny}x{nz} | failed: {exc} | {ref['tip_angle_deg']:.2f} deg | | | "
                  f"{ref['contact_force_n']:.4f} N | |", flush=True)
            continue
        angle, force = math.degrees(final["tip_angle_rad"]), float(np.linalg.norm(final["contact_force_n"]))
        print(f"| {tip} | {nu:g} | {nx}x{ny}x{nz} | {angle:.2f} deg | {ref['tip_angle_deg']:.2f} deg | "
              f"{angle - ref['tip_angle_deg']:+.2f} deg | {force:.4f} N | {ref['contact_force_n']:.4f} N | "
              f"{100 * (force / ref['contact_force_n'] - 1):+.1f} % |", flush=True)


if __name__ == "__main__":
    main(CASES if len(sys.argv) < 2 else [c for c in CASES if c[0] in sys.argv[1:]])  # e.g. `square`
