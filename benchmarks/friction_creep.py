"""Friction creep: does an engine's held frictional grasp drift toward the frictionless state?

grasp_cube_friction with its 40 kPa held from 0.6 s to 5 s. A Coulomb contact that sticks holds
its force; a regularised (soft) friction law lets the tip creep toward the frictionless
equilibrium (0.196 N, 109.9 deg). Usage: .venv/bin/python benchmarks/friction_creep.py [BACKEND ...]
"""
from __future__ import annotations

import math
import sys
import tomllib

import numpy as np

from trhbench import spec
from trhbench.simulate import simulate

TIMES = (0.8, 1.0, 2.0, 3.0, 5.0)  # (seconds) sample times; the load is constant after 0.6 s
DEFAULT = ("mujoco_chain", "mujoco_rod", "exudyn_beam", "pybullet_chain", "pymunk", "pyelastica")


def held_grasp() -> spec.Scenario:
    """grasp_cube_friction with the load held to 5 s."""
    data = tomllib.loads(spec.resolve("grasp_cube_friction").read_text(encoding="utf-8"))
    data["id"] = "grasp_cube_friction_held-v1"
    data["actuator"]["pressure"]["times"] = [0.0, 0.6, 5.0]
    data["simulation"].update(duration="5 s", output_interval="50 ms")
    return spec.from_dict(data)


def row(scenario: spec.Scenario, backend: str) -> str:
    trace = simulate(scenario, backend)
    cells = []
    for t in TIMES:
        f = trace.frames[int(np.argmin(np.abs(trace.t_s - t)))]
        cells.append(f"{math.degrees(f['tip_angle_rad']):.2f}° / {np.linalg.norm(f['contact_force_n']):.4f} N")
    return f"| {backend} | " + " | ".join(cells) + " |"


if __name__ == "__main__":
    sc = held_grasp()
    print("| backend | " + " | ".join(f"t = {t:g} s" for t in TIMES) + " |")
    print("|---|" + "---|" * len(TIMES))
    for name in sys.argv[1:] or DEFAULT:
        print(row(sc, name), flush=True)
