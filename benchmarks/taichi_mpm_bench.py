"""Convergence and speed of the taichi_mpm backend: the measured blocks of docs/backends/taichi_mpm.md.

    .venv/bin/python benchmarks/taichi_mpm_bench.py [--quick | --dry | --only NAME]

arc: the uniform-moment arc at growing resolution; shipped: the shipped scenarios; speed: the
adapter's `advance()` (the actuator moment evaluated in Python every step included) against the plain
MLS-MPM step of Taichi's own `examples/simulation/mpm99.py` at the same particle count, timed
alternately in one process, best of three; compare: the old against the new defaults; gravity: a
heavy strip and a moment against gravity; contact: grasp and edge contact under refinement. Every
case runs in its own process (Taichi is initialised once per process); so does each speed row.
"""
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from trhbench import spec
from trhbench.studies.convergence import Block, Table, main
from trhbench.testing.scenarios import NO_GRAVITY, from_toml, ramp, toml_text

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "backends" / "taichi_mpm.md"


def arc_text(m: float) -> str:
    """TOML text: m [N*m] ramped on over 0.1 s, gravity off, at damping ratio 0.5."""
    return toml_text("arc_bench-v1", finger={"damping_ratio": 0.5}, actuator=ramp(f"{m} N*m", 0.1, 1.0),
                     environment=NO_GRAVITY, simulation={"duration": "0.5 s", "output_interval": "0.01 s"})


def gravity_text(m: float, E: float, g: float, tag: str) -> str:
    """TOML text: m [N*m] ramped on over 0.2 s against gravity g [m/s^2] along z, on a finger of modulus E [Pa]."""
    return toml_text(f"gravity_bench_{tag}-v1", finger={"youngs_modulus": E, "damping_ratio": 0.5},
                     actuator=ramp(f"{m} N*m", 0.2, 10.0), environment={"gravity": [0, 0, g]},
                     simulation={"duration": "0.8 s", "output_interval": "0.1 s"})


GRAVITY_CASES = {  # tag: (Young's modulus [Pa], gravity z [m/s^2], moment / (EI / L))
    "heavy_sag": (0.85e6, -9.81, 0.0),  # qL^3/EI = 4.4
    "sag": (3e6, -9.81, 0.0),  # qL^3/EI = 1.25
    "moment_against_gravity": (3e6, 9.81, math.pi / 2),  # a 90 deg moment against +z gravity, qL^3/EI = 1.25
}
GRAVITY_SETTINGS = [{"gradient": "mls", "cells_per_thickness": 4, "cfl": 0.5, "precision": "f64",
                     "deformation": "integrated", "clamp": "nodes", "schedule": "parallel"}, {},
                    {"deformation": "integrated"}, {"clamp": "nodes"}, {"cells_per_thickness": 3},
                    {"cells_per_thickness": 6}]
OLD_DEFAULTS = {"cells_per_thickness": 4, "particles_per_cell": 3, "cfl": 0.5, "gradient": "mls",
                "precision": "f64", "deformation": "integrated", "clamp": "nodes",
                "schedule": "parallel", "contact": "grid"}  # the defaults when the runtime issue was filed
COMPARED = ("fold_inflation", "grasp_cube", "grasp_cube_friction", "grasp_cube_underwater", "wrap_edge",
            "underwater_drag", "underwater_release")
CONTACT_VARIANTS = ({k: v for k, v in OLD_DEFAULTS.items() if k != "cells_per_thickness"}, {"contact": "grid"}, {})
SPEED = [(4, "f64", 1000), (4, "f32", 1000), (23, "f64", 30), (23, "f32", 30)]  # cells / h, precision, steps
ACCURACY = ("settings", "particles", "steps", "tip_angle_deg", "tip_angle_ref_deg", "tip_angle_error_pct",
            "contact_force_n", "contact_force_ref_n", "contact_force_error_pct", "wall_s")


def scaled(text, moment_per_ei_l: float, **fields) -> str:
    """The scenario text(m, **fields) whose moment m is moment_per_ei_l x EI / L of its finger [N*m]."""
    probe = from_toml(text(0.0, **fields))
    return text(moment_per_ei_l * probe.finger.bending_stiffness / probe.finger.length, **fields)


ARC = scaled(arc_text, math.pi / 2)
GRAVITY = {tag: scaled(gravity_text, m, E=E, g=g, tag=tag) for tag, (E, g, m) in GRAVITY_CASES.items()}


def mpm99_step(n_particles: int, folder: Path):
    """The substep of Taichi's own examples/simulation/mpm99.py, read from the installed package and
    run unchanged but for its size (quality chosen so that it holds n_particles, as the example
    scales them) and its ti.init (the caller's); written to `folder` (Taichi reads a kernel's source
    from its file) and imported; returns the kernel, its particles initialised."""
    import importlib.util
    from importlib.resources import files

    source = (files("taichi") / "examples" / "simulation" / "mpm99.py").read_text()
    quality = (n_particles / 9000) ** 0.5
    sized = {"ti.init(arch=ti.gpu)": "",
             "n_particles, n_grid = 9000 * quality**2, 128 * quality":
                 f"n_particles, n_grid = {n_particles}, {max(16, int(round(128 * quality)))}",
             "quality = 1 ": f"quality = {quality!r} "}
    for old, new in sized.items():
        if old not in source:  # a Taichi release that rewrote its example: this baseline must be revisited
            raise RuntimeError(f"taichi's examples/simulation/mpm99.py no longer has {old!r}")
        source = source.replace(old, new, 1)
    path = folder / "mpm99_sized.py"
    path.write_text(source)
    spec_ = importlib.util.spec_from_file_location("mpm99_sized", path)
    example = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(example)
    example.initialize()
    return example.substep


def job_speed(cells: int, precision: str, steps: int) -> dict:
    """Adapter vs mpm99 step at the same particle count, alternately, best of three [particle-steps/s]
    (23 cells per thickness with 3 particles per cell: 80 k particles, as in REFERENCE.md's figure)."""
    import taichi as ti
    from trhbench.run.simulate import Session

    with (Session("fold_inflation", "taichi_mpm", {"cells_per_thickness": cells, "precision": precision}) as run,
          tempfile.TemporaryDirectory(prefix="trhbench-mpm99-") as folder):
        b = run.backend
        n, t0 = b.n_particles, time.perf_counter()
        ref = mpm99_step(n, Path(folder))
        ref()
        ti.sync()
        jit_ref, ours, theirs = time.perf_counter() - t0, [], []
        for _ in range(3):
            wall = run.trace.wall_s
            run.step_to((b.t_step + steps) * b.dt, observe=False)
            ours.append(run.trace.wall_s - wall)
            t0 = time.perf_counter()
            for _ in range(steps):
                ref()
            ti.sync()
            theirs.append(time.perf_counter() - t0)
    return {"cells": cells, "precision": precision, "particles": n, "ours": n * steps / min(ours),
            "mpm99": n * steps / min(theirs), "jit_ours_s": b.jit_s, "jit_mpm99_s": jit_ref}


def speed(ctx) -> str:
    """The throughput table, each row from a fresh process (one ti.init each)."""
    out = ["| cells / h | precision | particles | adapter [M particle-steps/s] | mpm99 step [M particle-steps/s] "
           "| ratio | JIT adapter [s] | JIT mpm99 [s] |", "|---|---|---|---|---|---|---|---|"]
    for cells, precision, steps in [(3, "f64", 300)] if ctx.quick else SPEED:
        done = subprocess.run([sys.executable, __file__, "--job", json.dumps([cells, precision, steps])], cwd=ROOT,
                              capture_output=True, text=True, timeout=1800)
        lines = [ln for ln in done.stdout.splitlines() if ln.startswith("{")]
        if done.returncode or not lines:
            out.append(f"| {cells} | {precision} | failed: {done.stderr[-200:]!r} | | | | | |")
            continue
        r = json.loads(lines[-1])
        out.append(f"| {cells} | {precision} | {r['particles']} | {r['ours'] / 1e6:.2f} | {r['mpm99'] / 1e6:.2f} | "
                   f"{r['ours'] / r['mpm99']:.2f} | {r['jit_ours_s']:.2f} | {r['jit_mpm99_s']:.2f} |")
    return "\n".join(out)


PARTS = [
    Table("arc", ("taichi_mpm",), (ARC,), ACCURACY[:7], [{"cells_per_thickness": c, "precision": "f64"} for c in (2, 3, 4, 6)]
          + [{"cells_per_thickness": c, "precision": "f64", "particles_per_cell": 2} for c in (3, 4, 6, 8)]
          + [{"cells_per_thickness": 4, "precision": "f32"}, {"cells_per_thickness": 4, "precision": "f64", "cfl": 0.15}],
          order="cells_per_thickness"),
    Table("shipped", ("taichi_mpm",), ("fold_inflation", "grasp_cube", "underwater_drag"), ("scenario", *ACCURACY),
          [{"cells_per_thickness": 4, "precision": "f64"}]),
    Block("speed", speed),
    Table("compare", ("taichi_mpm",), COMPARED, ("scenario", "settings", "realtime_factor", "tip_angle_error_pct",
                                                "contact_force_error_pct", "particles"), (OLD_DEFAULTS, {})),
    Table("gravity", ("taichi_mpm",), (GRAVITY["heavy_sag"],), ACCURACY[:6] + ("tip_position_error_rel",), GRAVITY_SETTINGS),
    Table("gravity-more", ("taichi_mpm",), (GRAVITY["sag"], GRAVITY["moment_against_gravity"]),
          ("scenario",) + ACCURACY[:6] + ("tip_position_error_rel",), GRAVITY_SETTINGS[:2]),
    Table("contact", ("taichi_mpm",), ("grasp_cube", "wrap_edge"), ("scenario", "settings", "tip_angle_error_pct",
                                                                    "order:tip_angle_error_pct", "contact_force_error_pct"),
          [{**v, "cells_per_thickness": c} for v in CONTACT_VARIANTS for c in (3, 4, 6)], order="cells_per_thickness"),
]

if __name__ == "__main__":  # the fork server re-imports this module in each case's process
    if sys.argv[1:2] == ["--job"]:
        print(json.dumps(job_speed(*json.loads(sys.argv[2]))))
        sys.exit(0)
    sys.exit(main(DOC, PARTS))
