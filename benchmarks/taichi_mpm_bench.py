"""Convergence and speed of the taichi_mpm backend; writes docs/backends/taichi_mpm.md.

    .venv/bin/python benchmarks/taichi_mpm_bench.py            # full study (a few minutes)
    .venv/bin/python benchmarks/taichi_mpm_bench.py --quick    # smaller, for a smoke check
    .venv/bin/python benchmarks/taichi_mpm_bench.py --compare  # old vs new defaults, shipped scenarios
    .venv/bin/python benchmarks/taichi_mpm_bench.py --gravity  # heavy strip and moment against gravity
    .venv/bin/python benchmarks/taichi_mpm_bench.py --contact  # grasp and edge contact under refinement

Each measurement runs in its own process (Taichi is initialised once per process). Speed is the
adapter's `advance()` (the actuator moment evaluated in Python every step included) against the plain
MLS-MPM step of Taichi's own `examples/simulation/mpm99.py` at the same particle count, timed
alternately in one process, best of three, so that the ratio survives a shared, noisy machine.
"""
import argparse
import json
import math
import platform
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "backends" / "taichi_mpm.md"

ARC_SPEC = """
id = "arc_bench-v1"
[finger]
damping_ratio = 0.5
[actuator]
model = "constant_moment"
moment = {{ times = [0.0, 0.1, 1.0], values = ["0 N*m", "{m} N*m", "{m} N*m"] }}
[environment]
gravity = [0, 0, 0]
[simulation]
duration = "{duration} s"
output_interval = "0.01 s"
"""


GRAVITY_SPEC = """
id = "gravity_bench-v1"
[finger]
youngs_modulus = {E}
damping_ratio = 0.5
[actuator]
model = "constant_moment"
moment = {{ times = [0.0, 0.2, 10.0], values = ["0 N*m", "{m} N*m", "{m} N*m"] }}
[environment]
gravity = [0, 0, {g}]
[simulation]
duration = "0.8 s"
output_interval = "0.1 s"
"""
GRAVITY_CASES = {  # name: (Young's modulus [Pa], gravity z [m/s^2], moment / (EI / L))
    "heavy sag, qL^3/EI = 4.4": (0.85e6, -9.81, 0.0),
    "sag, qL^3/EI = 1.25": (3e6, -9.81, 0.0),
    "moment (90 deg alone) against +z gravity, qL^3/EI = 1.25": (3e6, 9.81, math.pi / 2),
}


def job_gravity(case: str, settings: dict) -> dict:
    """Final tip sag and angle of a gravity case against the static reference (the elastica)."""
    from trhbench import reference, spec
    from trhbench.spec import output_times

    E, g, m = GRAVITY_CASES[case]
    probe = spec.from_dict(tomllib.loads(GRAVITY_SPEC.format(E=E, g=g, m=0.0)))
    moment = m * probe.finger.bending_stiffness / probe.finger.length
    sc = spec.from_dict(tomllib.loads(GRAVITY_SPEC.format(E=E, g=g, m=moment)))
    ref = reference.static(sc)
    with _session(sc, settings) as run:
        for t in output_times(sc):
            run.step_to(float(t), observe=False)
        obs, b = run.backend.observe(), run.backend
    return {"case": case, "settings": settings, "particles": b.n_particles, "wall_s": run.trace.wall_s,
            "tip_deg": math.degrees(obs.tip_angle_rad), "ref_deg": ref["tip_angle_deg"],
            "sag_m": -float(obs.z_m[-1]), "ref_sag_m": -ref["shape"]["z_m"][-1]}


GRAVITY_SETTINGS = [{"gradient": "mls", "cells_per_thickness": 4, "cfl": 0.5, "precision": "f64",
                     "deformation": "integrated", "clamp": "nodes", "schedule": "parallel"}, {},
                    {"deformation": "integrated"}, {"clamp": "nodes"}, {"cells_per_thickness": 3},
                    {"cells_per_thickness": 6}]


def gravity_section(rows: list[dict], command: str) -> list[str]:
    out = ["<!-- gravity -->", "", "### Gravity: heavy strip and moment against gravity", "",
           f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on the shared 2-core machine, "
           f"command `{command}`. Default finger (L = 100 mm, h = 6 mm) but for E, damping ratio 0.5, "
           "gravity from t = 0, moment ramped over 0.2 s, state at 0.8 s (settled: < 0.2 % from 2 s); "
           "reference `trhbench.reference.static` (the elastica under its distributed weight). Settings "
           "not named are the new defaults; the first row of each case is the old defaults.", "",
           "| case | settings | particles | sag [mm] (reference) | sag error [%] | tip [deg] (reference) | "
           "tip error [%] |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        tag = ", ".join(f"{k} = {v}" for k, v in r["settings"].items()) or "defaults"
        out.append(f"| {r['case']} | {tag} | {r['particles']} | {1e3 * r['sag_m']:.2f} ({1e3 * r['ref_sag_m']:.2f}) "
                   f"| {100 * (r['sag_m'] / r['ref_sag_m'] - 1):+.2f} | {r['tip_deg']:.2f} ({r['ref_deg']:.2f}) "
                   f"| {100 * (r['tip_deg'] / r['ref_deg'] - 1):+.2f} |")
    return out + ["", "<!-- /gravity -->"]


def gravity_study(quick: bool) -> list[dict]:
    rows = []
    for case in GRAVITY_CASES:
        for settings in GRAVITY_SETTINGS[:2] if quick or not case.startswith("heavy") else GRAVITY_SETTINGS:
            rows.append(_spawn("gravity", case, settings))
    return rows


def write_section(name: str, lines: list[str]) -> None:
    """Replace (or insert before the measured part) the doc's <!-- name --> section."""
    text = DOC.read_text(encoding="utf-8")
    section = "\n".join(lines)
    if f"<!-- {name} -->" in text:
        head, rest = text.split(f"<!-- {name} -->", 1)
        text = head + section + rest.split(f"<!-- /{name} -->", 1)[1]
    else:
        head, rest = text.split("<!-- measured -->", 1)
        text = head + section + "\n\n<!-- measured -->" + rest
    DOC.write_text(text, encoding="utf-8")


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


def _session(scenario, settings: dict):
    """A Session on taichi_mpm (`with _session(...) as run:`); times from its Trace (perf_counter)."""
    from trhbench.run.simulate import Session

    return Session(scenario, "taichi_mpm", settings, record="final")


def job_speed(cells: int, precision: str, steps: int) -> dict:
    """Adapter vs mpm99 step at the same particle count, alternately, best of three [particle-steps/s]
    (23 cells per thickness with 3 particles per cell: 80 k particles, as in REFERENCE.md's figure)."""
    import taichi as ti
    from trhbench import spec

    with _session(spec.load(spec.resolve("fold_inflation")), {"cells_per_thickness": cells, "precision": precision}) as run:
        return _speed(run, ti, cells, precision, steps)


def _speed(run, ti, cells: int, precision: str, steps: int) -> dict:
    """job_speed on a built Session."""
    b = run.backend
    n = b.n_particles
    t0 = time.perf_counter()
    ref = mpm99_step(n)
    ref()
    ti.sync()
    jit_ref = time.perf_counter() - t0
    ours, theirs = [], []
    for _ in range(3):
        wall = run.trace.wall_s
        run.step_to((b.t_step + steps) * b.dt, observe=False)
        ours.append(run.trace.wall_s - wall)
        t0 = time.perf_counter()
        for _ in range(steps):
            ref()
        ti.sync()
        theirs.append(time.perf_counter() - t0)
    return {"cells": cells, "precision": precision, "particles": n, "steps": steps, "arch": b.arch,
            "ours": n * steps / min(ours), "mpm99": n * steps / min(theirs),
            "jit_ours_s": b.jit_s, "jit_mpm99_s": jit_ref}


def job_accuracy(kind: str, cells: int, precision: str, extra: dict) -> dict:
    """Final tip angle (and contact force) of the uniform-moment arc or of a shipped scenario against
    its reference."""
    from trhbench import spec
    from trhbench.reference import model

    if kind == "arc":
        base = spec.from_dict(tomllib.loads(ARC_SPEC.format(m=1.0, duration=0.5)))
        m = base.finger.bending_stiffness * (math.pi / 2) / base.finger.length
        sc = spec.from_dict(tomllib.loads(ARC_SPEC.format(m=m, duration=0.5)))
        ref = math.degrees(model.uniform_moment_tip_angle(sc, sc.simulation.duration))
    else:
        sc = spec.load(spec.resolve(kind))
        ref = math.degrees(model.equilibrium(sc, sc.simulation.duration).tip_angle)
    from trhbench.spec import output_times

    with _session(sc, {"cells_per_thickness": cells, "precision": precision, **extra}) as run:
        for t in output_times(sc):
            run.step_to(float(t), observe=False)
        b, obs, rate = run.backend, run.backend.observe(), run.backend.extra_metrics()["particle_steps_per_s"]
    wall = run.trace.wall_s
    force = None if obs.contact_force_n is None else [float(f) for f in obs.contact_force_n]
    ref_force = None
    if sc.obstacles:
        ref_force = [float(f) for f in model.equilibrium(sc, sc.simulation.duration).contact_force]
    return {"kind": kind, "cells": cells, "ref_force": ref_force, "precision": precision, "extra": extra, "used_precision": b.precision,
            "dx_mm": b.dx * 1e3,
            "particles": b.n_particles, "steps": b.steps, "tip_deg": math.degrees(obs.tip_angle_rad),
            "ref_deg": ref, "wall_s": wall, "jit_s": b.jit_s, "force": force,
            "rate": rate}


def _spawn(job: str, *args) -> dict:
    """Run one job in a fresh process (one ti.init each) and return its JSON result."""
    out = subprocess.run([sys.executable, __file__, "--job", job, json.dumps(args)], cwd=ROOT,
                         capture_output=True, text=True, timeout=1800)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if out.returncode or not lines:
        raise RuntimeError(f"{job}{args} failed:\n{out.stderr[-3000:]}")
    print(lines[-1], flush=True)
    return json.loads(lines[-1])


def study(quick: bool) -> dict:
    ppc3 = [_spawn("accuracy", "arc", c, "f64", {}) for c in ([2, 3] if quick else [2, 3, 4, 6])]
    ppc2 = [_spawn("accuracy", "arc", c, "f64", {"particles_per_cell": 2}) for c in ([3] if quick else [3, 4, 6, 8])]
    variants = [] if quick else [_spawn("accuracy", "arc", 4, "f32", {}),
                                 _spawn("accuracy", "arc", 4, "f64", {"cfl": 0.15})]
    shipped = [_spawn("accuracy", k, c, "f64", {}) for k, c in
               ([("fold_inflation", 2)] if quick else
                [("fold_inflation", 4), ("grasp_cube", 4), ("underwater_drag", 4)])]
    speed = [_spawn("speed", c, p, s) for c, p, s in
             ([(3, "f64", 300), (35, "f64", 10)] if quick else
              [(4, "f64", 1000), (4, "f32", 1000), (23, "f64", 30), (23, "f32", 30)])]
    return {"arc": ppc3 + ppc2, "variants": variants, "shipped": shipped, "speed": speed}


OLD_DEFAULTS = {"cells_per_thickness": 4, "particles_per_cell": 3, "cfl": 0.5, "gradient": "mls",
                "precision": "f64", "deformation": "integrated", "clamp": "nodes",
                "schedule": "parallel", "contact": "grid"}  # the defaults when the runtime issue was filed
COMPARED = ("fold_inflation", "grasp_cube", "grasp_cube_friction", "grasp_cube_underwater", "wrap_edge",
            "underwater_drag", "underwater_release")


def compare(scenarios=COMPARED, candidate: dict | None = None) -> list[dict]:
    """Old and new defaults (updated by `candidate`) on each shipped scenario, alternately in one run
    (fresh process each)."""
    from trhbench.backends.taichi_mpm import TaichiMpm

    new = {k: f.default for k, f in TaichiMpm.settings_schema.items() if k in OLD_DEFAULTS} | (candidate or {})
    rows = []
    for kind in scenarios:
        old_r = _spawn("accuracy", kind, OLD_DEFAULTS["cells_per_thickness"], OLD_DEFAULTS["precision"],
                       {k: v for k, v in OLD_DEFAULTS.items() if k not in ("cells_per_thickness", "precision")})
        new_r = _spawn("accuracy", kind, new["cells_per_thickness"], new["precision"],
                       {k: v for k, v in new.items() if k not in ("cells_per_thickness", "precision")})
        rows.append({"kind": kind, "old": old_r, "new": new_r})
    return rows


CONTACT_CASES = ("grasp_cube", "wrap_edge")
CONTACT_VARIANTS = {"old defaults": {k: v for k, v in OLD_DEFAULTS.items() if k != "cells_per_thickness"},
                    "contact = grid": {"contact": "grid"}, "defaults (contact = particles)": {}}


def contact_study(cells=(3, 4, 6)) -> list[dict]:
    """Contact scenarios under refinement: the old defaults, the grid boundary and the point contacts."""
    rows = []
    for kind in CONTACT_CASES:
        for name, extra in CONTACT_VARIANTS.items():
            for c in cells:
                prec = extra.get("precision", "auto")
                r = _spawn("accuracy", kind, c, prec, {k: v for k, v in extra.items() if k != "precision"})
                rows.append(r | {"variant": name})
    return rows


def contact_section(rows: list[dict], command: str) -> list[str]:
    out = ["<!-- contact -->", "", "### Contact under refinement", "",
           f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, command `{command}`: final tip angle "
           "and contact force against the reference (`trhbench.reference.model.equilibrium`), at 3, 4 and 6 cells per "
           "thickness (4 is the default). Settings not named are the new defaults.", "",
           "| scenario | variant | tip error [%] at 3 / 4 / 6 cells | force error [%] at 3 / 4 / 6 cells |",
           "|---|---|---|---|"]
    for kind in CONTACT_CASES:
        for name in CONTACT_VARIANTS:
            rs = sorted((r for r in rows if r["kind"] == kind and r["variant"] == name), key=lambda r: r["cells"])
            out.append(f"| {kind} | {name} | {' / '.join(f'{_err(r):+.2f}' for r in rs)} | "
                       f"{' / '.join(_force_err(r) for r in rs)} |")
    return out + ["", "<!-- /contact -->"]


def _rtf(r: dict) -> float:
    """Real-time factor: simulated over stepping wall time (JIT excluded)."""
    from trhbench import spec

    return spec.load(spec.resolve(r["kind"])).simulation.duration / r["wall_s"]


def compare_section(rows: list[dict], command: str) -> list[str]:
    old = ", ".join(f"{k} = {v}" for k, v in OLD_DEFAULTS.items())
    new = ", ".join(f"{k} = {v}" for k, v in rows[0]["new"]["extra"].items())
    out = ["<!-- compare -->", "", "### Old against new defaults, side by side", "",
           f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on the shared 2-core machine, "
           f"command `{command}`; each row's two runs back to back, each in its own process. "
           f"Old: {old}. New: cells_per_thickness = {rows[0]['new']['cells']}, "
           f"precision = {rows[0]['new']['precision']}, {new}. RTF = simulated time / stepping wall time "
           "(JIT excluded); the error is the final tip angle's against the static elastica reference.", "",
           "| scenario | old RTF | new RTF | ratio | old tip error [%] | new tip error [%] | old force error [%] "
           "| new force error [%] | old / new particles | new precision |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        o, n = r["old"], r["new"]
        out.append(f"| {r['kind']} | {_rtf(o):.4f} | {_rtf(n):.4f} | {_rtf(n) / _rtf(o):.2f} | {_err(o):+.2f} | "
                   f"{_err(n):+.2f} | {_force_err(o)} | {_force_err(n)} | {o['particles']} / {n['particles']} | "
                   f"{n['used_precision']} |")
    return out + ["", "<!-- /compare -->"]


def _force_err(r: dict) -> str:
    """Error [%] of the contact force's magnitude against the reference's, or a dash."""
    if r["force"] is None:
        return "—"
    return f"{100 * (np.linalg.norm(r['force']) / np.linalg.norm(r['ref_force']) - 1):+.1f}"


def _err(r: dict) -> float:
    return 100 * (r["tip_deg"] - r["ref_deg"]) / r["ref_deg"]


def _acc_rows(rows: list[dict]) -> list[str]:
    out = ["| case | cells / h | dx [mm] | particles | steps | tip [deg] | reference [deg] | error [%] | "
           "contact force x, z [N] (reference) | wall [s] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        force = "—" if r["force"] is None else (f"({r['force'][0]:.3f}, {r['force'][2]:.3f}) "
                                                f"(({r['ref_force'][0]:.3f}, {r['ref_force'][2]:.3f}))")
        tag = "".join(f", {k} = {v}" for k, v in r["extra"].items()) + ("" if r.get("used_precision", r["precision"]) == "f64" else ", f32")
        out.append(f"| {r['kind']} | {r['cells']}{tag} | {r['dx_mm']:.2f} | {r['particles']} | {r['steps']} | "
                   f"{r['tip_deg']:.2f} | {r['ref_deg']:.2f} | {_err(r):+.2f} | {force} | {r['wall_s']:.1f} |")
    return out


def write_doc(res: dict, command: str) -> None:
    import taichi

    out = ["<!-- measured -->", "",
           f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on {platform.machine()} "
           f"(shared 2-core machine), taichi {'.'.join(map(str, taichi.__version__))}, "
           f"command `{command}`.", "",
           "### Uniform moment without gravity against the circular arc",  "",
           "Default finger (L/h = 16.7), moment ramped over 0.1 s to a 90 deg arc, damping ratio 0.5, "
           "tip angle at 0.5 s; defaults (3 particles per cell, cfl 0.5, f64) unless the row says.", ""]
    out += _acc_rows(res["arc"] + res["variants"])
    out += ["", "### Shipped scenarios against the elastica reference (final time)", ""]
    out += _acc_rows(res["shipped"])
    out += ["", "### Throughput: adapter `advance()` vs the mpm99 step, same particle count, same process", "",
            "| cells / h | precision | particles | adapter [M particle-steps/s] | mpm99 step [M particle-steps/s] "
            "| ratio | JIT adapter [s] | JIT mpm99 [s] |", "|---|---|---|---|---|---|---|---|"]
    notes = ["", "The adapter runs `fold_inflation` (actuator moment evaluated in Python for every step, "
             "the steps launched in serial blocks); the mpm99 step runs in the same precision (the process's "
             "`default_fp`); best of three alternating trials each. Shipped scenarios at the default "
             "resolution; the grasp finger's rounded tip is a cap of particles."]
    for r in res["speed"]:
        out.append(f"| {r['cells']} | {r['precision']} | {r['particles']} | {r['ours'] / 1e6:.2f} | "
                   f"{r['mpm99'] / 1e6:.2f} | {r['ours'] / r['mpm99']:.2f} | {r['jit_ours_s']:.2f} | "
                   f"{r['jit_mpm99_s']:.2f} |")
    write_section("measured", out + notes + ["", "<!-- /measured -->"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--compare", action="store_true", help="old vs new defaults on shipped scenarios only")
    ap.add_argument("--gravity", action="store_true", help="the gravity cases only")
    ap.add_argument("--contact", action="store_true", help="the contact scenarios under refinement only")
    ap.add_argument("--candidate", help="with --compare: JSON settings replacing new defaults (printed only)")
    ap.add_argument("--job")
    ap.add_argument("args", nargs="?")
    a = ap.parse_args()
    if a.job:
        fn = {"speed": job_speed, "accuracy": job_accuracy, "gravity": job_gravity}[a.job]
        print(json.dumps(fn(*json.loads(a.args))))
        return 0
    if a.compare:
        if a.candidate:  # a candidate's table is printed, the doc keeps the defaults' one
            print("\n".join(compare_section(compare(candidate=json.loads(a.candidate)), "--candidate")))
            return 0
        write_section("compare", compare_section(compare(), "benchmarks/taichi_mpm_bench.py --compare"))
        return 0
    if a.contact:
        write_section("contact", contact_section(contact_study(), "benchmarks/taichi_mpm_bench.py --contact"))
        return 0
    if a.gravity:
        command = "benchmarks/taichi_mpm_bench.py --gravity" + (" --quick" if a.quick else "")
        write_section("gravity", gravity_section(gravity_study(a.quick), command))
        return 0
    res = study(a.quick)
    write_doc(res, "benchmarks/taichi_mpm_bench.py" + (" --quick" if a.quick else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
