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


def mpm99_step(n_particles: int):
    """The substep of Taichi's examples/simulation/mpm99.py, unchanged but for its size (quality
    chosen so that it holds n_particles, as the example scales them); returns the kernel."""
    import taichi as ti

    quality = (n_particles / 9000) ** 0.5
    n_grid = max(16, int(round(128 * quality)))
    dx, inv_dx = 1 / n_grid, float(n_grid)
    dt = 1e-4 / quality
    p_vol, p_rho = (dx * 0.5) ** 2, 1
    p_mass = p_vol * p_rho
    E, nu = 0.1e4, 0.2
    mu_0, lambda_0 = E / (2 * (1 + nu)), E * nu / ((1 + nu) * (1 - 2 * nu))
    x = ti.Vector.field(2, dtype=float, shape=n_particles)
    v = ti.Vector.field(2, dtype=float, shape=n_particles)
    C = ti.Matrix.field(2, 2, dtype=float, shape=n_particles)
    F = ti.Matrix.field(2, 2, dtype=float, shape=n_particles)
    material = ti.field(dtype=int, shape=n_particles)
    Jp = ti.field(dtype=float, shape=n_particles)
    grid_v = ti.Vector.field(2, dtype=float, shape=(n_grid, n_grid))
    grid_m = ti.field(dtype=float, shape=(n_grid, n_grid))

    @ti.kernel
    def substep():
        for i, j in grid_m:
            grid_v[i, j] = [0, 0]
            grid_m[i, j] = 0
        for p in x:
            base = (x[p] * inv_dx - 0.5).cast(int)
            fx = x[p] * inv_dx - base.cast(float)
            w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1) ** 2, 0.5 * (fx - 0.5) ** 2]
            F[p] = (ti.Matrix.identity(float, 2) + dt * C[p]) @ F[p]
            h = ti.exp(10 * (1.0 - Jp[p]))
            if material[p] == 1:
                h = 0.3
            mu, la = mu_0 * h, lambda_0 * h
            if material[p] == 0:
                mu = 0.0
            U, sig, V = ti.svd(F[p])
            for d in ti.static(range(2)):
                sig[d, d] = ti.max(sig[d, d], 1e-6)
            J = 1.0
            for d in ti.static(range(2)):
                new_sig = sig[d, d]
                if material[p] == 2:
                    new_sig = ti.min(ti.max(sig[d, d], 1 - 2.5e-2), 1 + 4.5e-3)
                Jp[p] *= sig[d, d] / new_sig
                sig[d, d] = new_sig
                J *= new_sig
            if material[p] == 0:
                F[p] = ti.Matrix.identity(float, 2) * ti.sqrt(J)
            elif material[p] == 2:
                F[p] = U @ sig @ V.transpose()
            stress = 2 * mu * (F[p] - U @ V.transpose()) @ F[p].transpose() + ti.Matrix.identity(
                float, 2) * la * J * (J - 1)
            stress = (-dt * p_vol * 4 * inv_dx * inv_dx) * stress
            affine = stress + p_mass * C[p]
            for i, j in ti.static(ti.ndrange(3, 3)):
                offset = ti.Vector([i, j])
                dpos = (offset.cast(float) - fx) * dx
                weight = w[i][0] * w[j][1]
                grid_v[base + offset] += weight * (p_mass * v[p] + affine @ dpos)
                grid_m[base + offset] += weight * p_mass
        for i, j in grid_m:
            if grid_m[i, j] > 0:
                grid_v[i, j] = (1 / grid_m[i, j]) * grid_v[i, j]
                grid_v[i, j][1] -= dt * 50
                if i < 3 and grid_v[i, j][0] < 0:
                    grid_v[i, j][0] = 0
                if i > n_grid - 3 and grid_v[i, j][0] > 0:
                    grid_v[i, j][0] = 0
                if j < 3 and grid_v[i, j][1] < 0:
                    grid_v[i, j][1] = 0
                if j > n_grid - 3 and grid_v[i, j][1] > 0:
                    grid_v[i, j][1] = 0
        for p in x:
            base = (x[p] * inv_dx - 0.5).cast(int)
            fx = x[p] * inv_dx - base.cast(float)
            w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
            new_v = ti.Vector.zero(float, 2)
            new_C = ti.Matrix.zero(float, 2, 2)
            for i, j in ti.static(ti.ndrange(3, 3)):
                dpos = ti.Vector([i, j]).cast(float) - fx
                g_v = grid_v[base + ti.Vector([i, j])]
                weight = w[i][0] * w[j][1]
                new_v += weight * g_v
                new_C += 4 * inv_dx * weight * g_v.outer_product(dpos)
            v[p], C[p] = new_v, new_C
            x[p] += dt * v[p]

    group_size = n_particles // 3

    @ti.kernel
    def initialize():
        for i in range(n_particles):
            x[i] = [ti.random() * 0.2 + 0.3 + 0.10 * (i // group_size),
                    ti.random() * 0.2 + 0.05 + 0.32 * (i // group_size)]
            material[i] = i // group_size
            v[i] = ti.Matrix([0, 0])
            F[i] = ti.Matrix([[1, 0], [0, 1]])
            Jp[i] = 1

    initialize()
    return substep


def job_speed(cells: int, precision: str, steps: int) -> dict:
    """Adapter vs mpm99 step at the same particle count, alternately, best of three [particle-steps/s]
    (23 cells per thickness with 3 particles per cell: 80 k particles, as in REFERENCE.md's figure)."""
    import taichi as ti
    from trhbench.run.simulate import Session

    with Session("fold_inflation", "taichi_mpm", {"cells_per_thickness": cells, "precision": precision}) as run:
        b = run.backend
        n, t0 = b.n_particles, time.perf_counter()
        ref = mpm99_step(n)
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
