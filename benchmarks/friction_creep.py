"""Friction creep: does an engine's held frictional grasp keep the reference's force?

grasp_cube_friction with its 40 kPa held from 0.6 s to 5 s. A Coulomb contact that sticks holds
its force; a regularised (soft) friction law lets the tip creep toward the frictionless
equilibrium (0.196 N, 109.9 deg). Each cell is the force's error against the frictional reference
at that hold time; `creep` is the registry's contact_force_creep_pct_per_s (the slope of |F| over
the hold's second half, 2.8-5 s).

Usage: .venv/bin/python benchmarks/friction_creep.py [--publish] [BACKEND[:key=value,...] ...]
--publish writes results/friction_creep.md (the default backends at their defaults).
"""
from __future__ import annotations

import math
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from trhbench import reference, spec
from trhbench.cli.common import parse_value
from trhbench.metrics import core, registry
from trhbench.run.simulate import simulate

TIMES = (0.6, 1.0, 2.0, 3.0, 5.0)  # (seconds) sample times; the load is constant after 0.6 s
BAND = 5.0  # [%] the force must stay this close to the reference at every hold time
DEFAULT = ("pymunk", "mujoco_chain", "mujoco_rod", "exudyn_beam", "pybullet_chain", "pyelastica")
OUT = Path(__file__).resolve().parents[1] / "results" / "friction_creep.md"


def held_grasp() -> spec.Scenario:
    """grasp_cube_friction with the load held to 5 s."""
    data = tomllib.loads(spec.resolve("grasp_cube_friction").read_text(encoding="utf-8"))
    data["id"] = "grasp_cube_friction_held-v1"
    data["actuator"]["pressure"]["times"] = [0.0, 0.6, 5.0]
    data["simulation"].update(duration="5 s", output_interval="20 ms")
    return spec.from_dict(data)


def parse(arg: str) -> tuple[str, dict]:
    """'backend:key=value,key=value' into the name and its settings (values as `--set` reads them)."""
    name, _, rest = arg.partition(":")
    pairs = (item.partition("=") for item in filter(None, rest.split(",")))
    return name, {key: parse_value(value, f"{name}.{key}") for key, _, value in pairs}


def row(scenario: spec.Scenario, ref: dict, arg: str) -> str:
    name, settings = parse(arg)
    t0 = time.perf_counter()
    trace = simulate(scenario, name, settings)
    wall = time.perf_counter() - t0
    f_ref = ref["contact_force_n"]
    cells, worst = [], 0.0
    for t in TIMES:
        f = trace.frames[int(np.argmin(np.abs(trace.t_s - t)))]
        force = float(np.linalg.norm(f["contact_force_n"]))
        err = 100 * (force / f_ref - 1)
        worst = max(worst, abs(err)) if t > 0.6 else worst  # 0.6 s is the end of the ramp, not a hold
        cells.append(f"{force:.4f} ({err:+.1f} %)")
    final = np.asarray(trace.frames[-1]["contact_force_n"], float)
    creep = core.force_creep_pct_per_s(core.hold_window(trace.frames, registry._last_change(scenario)),
                                       max(f_ref, float(np.linalg.norm(final))))
    ratio = abs(final[0] / final[2]) if final[2] else float("nan")  # |F_t / F_n| on the cube's top face
    verdict = "holds" if worst <= BAND else "does not hold"
    return (f"| {arg} | {math.degrees(trace.frames[-1]['tip_angle_rad']):.1f} | " + " | ".join(cells)
            + f" | {ratio:.3f} | {creep:+.2f} | {verdict} | {wall:.1f} |")


def main(args: list[str]) -> None:
    publish = "--publish" in args
    names = [a for a in args if a != "--publish"] or list(DEFAULT)
    sc = held_grasp()
    ref = reference.static(sc)
    head = ["| backend | tip [deg] at 5 s | " + " | ".join(f"F at {t:g} s [N]" for t in TIMES)
            + " | \\|F_t/F_n\\| at 5 s | creep [%/s] | within 5 % from 1 to 5 s | wall [s] |",
            "|---|---|" + "---|" * len(TIMES) + "---|---|---|---|"]
    print("\n".join(head), flush=True)
    rows = []
    for name in names:
        rows.append(row(sc, ref, name))
        print(rows[-1], flush=True)
    if publish:
        OUT.write_text("\n".join([
            "# Held friction: grasp_cube_friction with the load held from 0.6 s to 5 s", "",
            "- produced by: `.venv/bin/python benchmarks/friction_creep.py --publish`, every engine at its defaults",
            f"- reference (`trhbench.reference.static`, Coulomb contact): tip {ref['tip_angle_deg']:.2f} deg, "
            f"|F| {ref['contact_force_n']:.4f} N, F_n {ref['contact_normal_force_n']:.4f} N, "
            f"F_t {ref['contact_tangential_force_n']:.4f} N (|F_t/F_n| = mu = 0.5: the tip slid back and holds at the "
            "friction limit); frictionless equilibrium 0.196 N, 109.9 deg",
            "- F: |contact force| and its error against the reference; 0.6 s is the end of the pressure ramp",
            "- creep: the registry's contact_force_creep_pct_per_s over the hold's second half (2.8-5 s)",
            "- the CalculiX nu = 0 check of the reference: results/calculix_friction.md", "",
            *head, *rows, ""]), encoding="utf-8")
        print(f"wrote {OUT}")


if __name__ == "__main__":
    main(sys.argv[1:])
