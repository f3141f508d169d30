"""Friction creep: does an engine's held frictional grasp keep the reference's force? The measured
block of results/friction_creep.md.

grasp_cube_friction with its 40 kPa held from 0.6 s to 5 s. A Coulomb contact that sticks holds
its force; a regularised (soft) friction law lets the tip creep toward the frictionless
equilibrium (0.196 N, 109.9 deg). Each cell is the force's error against the frictional reference
at that hold time; the rest are the registry's metrics of the run.

    .venv/bin/python benchmarks/friction_creep.py [--quick | --dry] [BACKEND[:key=value,...] ...]

Named backends (with settings) replace the default ones, every engine at its defaults.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from trhbench.cli.common import parse_value
from trhbench.metrics import registry
from trhbench.run import runner
from trhbench.studies.convergence import Block, main, scenario_file, variant

TIMES = (0.6, 1.0, 2.0, 3.0, 5.0)  # (seconds) sample times; the load is constant after 0.6 s
BAND = 5.0  # [%] the force must stay this close to the reference at every hold time
DEFAULT = ("pymunk", "mujoco_chain", "mujoco_rod", "exudyn_beam", "pybullet_chain", "pyelastica")
OUT = Path(__file__).resolve().parents[1] / "results" / "friction_creep.md"
HELD = variant("grasp_cube_friction", "grasp_cube_friction_held-v1", actuator__pressure__times=[0.0, 0.6, 5.0],
               simulation__duration="5 s", simulation__output_interval="20 ms")
REGISTRY = ("tip_angle_deg", "contact_friction_ratio", "contact_force_creep_pct_per_s")


def parse(arg: str) -> tuple[str, dict]:
    """'backend:key=value,key=value' into the name and its settings (values as `--set` reads them)."""
    name, _, rest = arg.partition(":")
    pairs = (item.partition("=") for item in filter(None, rest.split(",")))
    return name, {key: parse_value(value, f"{name}.{key}") for key, _, value in pairs}


def row(arg: str, record: dict) -> str:
    """One backend's row: |F| and its error at each hold time, the registry's readings, the verdict."""
    if record["status"] != "ok":
        return f"| {arg} | {record['status']}: {record['message'][:100]} |" + " |" * (len(TIMES) + 4)
    t, force = np.asarray(record["series"]["t_s"]), record["series"]["contact_force_n"]
    f_ref = record["metrics"]["contact_force_ref_n"]
    cells, worst = [], 0.0
    for at in TIMES:
        f = force[int(np.argmin(np.abs(t - at)))] or 0.0
        err = 100 * (f - f_ref) / abs(f_ref)
        worst = max(worst, abs(err)) if at > 0.6 else worst  # 0.6 s is the end of the ramp, not a hold
        cells.append(f"{f:.4f} ({err:+.1f} %)")
    verdict = "holds" if worst <= BAND else "does not hold"
    return (f"| {arg} | " + " | ".join(registry.cell(record, name) for name in REGISTRY[:1]) + " | "
            + " | ".join(cells) + " | " + " | ".join(registry.cell(record, name) for name in REGISTRY[1:])
            + f" | {verdict} | {record['metrics']['wall_s']:.1f} |")


def held(args: list[str]):
    """The block over `args` (BACKEND[:key=value,...])."""
    def make(ctx) -> str:
        chosen = args[:1] if ctx.quick else args
        path = scenario_file(HELD, ctx.folder)
        records = runner.run_cases([runner.Case(path, *parse(a)) for a in chosen], progress=ctx.progress)
        head = ["| backend | tip [deg] at 5 s | " + " | ".join(f"F at {t:g} s [N]" for t in TIMES)
                + " | \\|T/N\\| at 5 s | creep [%/s] | within 5 % from 1 to 5 s | wall [s] |",
                "|---|---|" + "---|" * len(TIMES) + "---|---|---|---|"]
        return "\n".join(head + [row(a, r) for a, r in zip(chosen, records)])
    return make


if __name__ == "__main__":  # the fork server re-imports this module in each case's process
    names = [a for a in sys.argv[1:] if not a.startswith("-")] or list(DEFAULT)
    sys.exit(main(OUT, [Block("held", held(names))], [a for a in sys.argv[1:] if a.startswith("-")]))
