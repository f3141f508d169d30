"""Convergence and speed of the PyBullet backends; writes docs/backends/pybullet.md.

    .venv/bin/python benchmarks/pybullet_convergence.py            # a few minutes
    .venv/bin/python benchmarks/pybullet_convergence.py --quick    # smaller sweep, no doc written
    .venv/bin/python benchmarks/pybullet_convergence.py --replot   # redraw the plot from the saved rows
    .venv/bin/python benchmarks/pybullet_convergence.py --adapter  # only the adapter against bare loops (~1 min)

Chain: errors against the elastica reference (`model.equilibrium` at the final time) of the three
shipped scenarios for 5-80 links, and a time-step sweep; FEM: a uniform moment against the circular
arc (five meshes, two more time steps, two more Poisson ratios), the two in-air shipped scenarios and
the gravity sag of the default finger. Speed: steps/s and real-time factor of the `advance` calls
(setup apart), and the adapter against bare PyBullet loops on the same model.
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # threaded BLAS on 80x80 matrices is 5-10x slower here

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
import tomllib  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from trhbench import spec
from trhbench.metrics import circle_fit  # noqa: E402
from trhbench.reference import model  # noqa: E402
from trhbench.spec import output_times  # noqa: E402

import common  # noqa: E402  (benchmarks/common.py)

DOC = Path(__file__).resolve().parent.parent / "docs" / "backends" / "pybullet.md"
SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
PLOT = DOC.parent / "pybullet_error_vs_rtf.png"
ROWS = DOC.parent / "pybullet_convergence.json"  # the plotted rows, for --replot
FEM_MESHES = [(5, 1, 1), (10, 1, 1), (20, 1, 2), (20, 2, 2), (30, 2, 3)]
SAG = """
id = "gravity_sag-v1"
[actuator]
model = "constant_moment"
moment = "0 mN*m"
[simulation]
duration = "1.0 s"
output_interval = "10 ms"
"""


def simulate(name: str, sc, settings: dict):
    """Run one case like the harness does (observed at every output time); returns the backend
    (closed), last observation, setup and wall [s] from the Trace (perf_counter)."""
    with common.session(name, sc, settings) as run:
        for t in output_times(sc):
            run.step_to(float(t))
        obs = run.backend.observe()
    return run.backend, obs, run.trace.setup_s, run.trace.wall_s


def errors(sc, obs, ref, joint_length=None) -> dict:
    """Tip-angle error [%], tip-position error [% of L], curvature error [% of max |kappa_ref|], force error [%].

    Curvature at the interior centreline points is the turning angle over the length each point
    stands for: `joint_length` for a chain (a joint carries the bending of one link length), else the
    distance between the neighbouring segment midpoints."""
    L = sc.finger.length
    out = {"tip_angle": 100 * (obs.tip_angle_rad / ref.tip_angle - 1) if ref.tip_angle else float("nan"),
           "tip_pos": 100 * math.hypot(obs.x_m[-1] - ref.x[-1], obs.z_m[-1] - ref.z[-1]) / L}
    s_mid = 0.5 * (obs.s_m[1:] + obs.s_m[:-1])
    phi = np.unwrap(np.arctan2(-np.diff(obs.z_m), np.diff(obs.x_m)))
    kappa = np.diff(phi) / (joint_length or np.diff(s_mid))
    kappa_ref = np.interp(obs.s_m[1:-1], ref.s, ref.curvature)
    out["curvature"] = 100 * np.max(np.abs(kappa - kappa_ref)) / np.max(np.abs(ref.curvature))
    if sc.obstacles and obs.contact_force_n is not None:
        out["force"] = 100 * (np.linalg.norm(obs.contact_force_n) / np.linalg.norm(ref.contact_force) - 1)
    return out


def chain_links(scenarios, links, dt) -> list[dict]:
    rows = []
    for name in scenarios:
        sc = spec.load(spec.resolve(name))
        ref = model.equilibrium(sc, sc.simulation.duration)
        for n in links:
            b, obs, setup, wall = simulate("pybullet_chain", sc, {"links": n, "dt": dt})
            rows.append({"scenario": name, "links": n, "dt": dt, "setup": setup, "steps_s": b.steps / wall,
                         "rtf": sc.simulation.duration / wall, **errors(sc, obs, ref, sc.finger.length / n)})
            print(rows[-1], flush=True)
    return rows


def chain_dt(scenarios, n, dts) -> list[dict]:
    rows = []
    for name in scenarios:
        sc = spec.load(spec.resolve(name))
        ref = model.equilibrium(sc, sc.simulation.duration)
        for dt in dts:
            try:
                b, obs, setup, wall = simulate("pybullet_chain", sc, {"links": n, "dt": dt})
            except Exception as exc:  # a diverged run is a result of the sweep
                rows.append({"scenario": name, "links": n, "dt": dt, "failed": type(exc).__name__})
                continue
            rows.append({"scenario": name, "links": n, "dt": dt, "setup": setup, "steps_s": b.steps / wall,
                         "rtf": sc.simulation.duration / wall, **errors(sc, obs, ref, sc.finger.length / n)})
            print(rows[-1], flush=True)
    return rows


def _timed_chain():
    """PybulletChain with perf_counter totals [s] of its torque computation (trhbench's physics:
    implicit spring-damper, weight, fluid loads, held contacts) and of its state and contact reads."""
    from trhbench.backends.pybullet import PybulletChain

    class Timed(PybulletChain):
        def build(self):
            super().build()
            self.physics_s = self.reads_s = 0.0

        def _torques(self, t):
            t0 = time.perf_counter()
            tau = super()._torques(t)
            self.physics_s += time.perf_counter() - t0
            return tau

        def _read_state(self):
            t0 = time.perf_counter()
            super()._read_state()
            self.reads_s += time.perf_counter() - t0

        def _read_contacts(self):
            t0 = time.perf_counter()
            super()._read_contacts()
            self.reads_s += time.perf_counter() - t0

    return Timed


def bare_loops(n: int, dt: float, steps: int, scenario: str = "fold_inflation", blocks: int = 7) -> dict:
    """Steps/s of the adapter and of two bare loops on the same chain (n links), each the best of
    `blocks` interleaved blocks of `steps` steps, and the adapter's step split into its parts [us].

    bare step: stepSimulation only, on a second copy of the chain set to the adapter's moving state
    before each block (Bullet's step costs about 1.5 times more moving than at rest), zero torques; SoMo
    loop: read joint states, explicit spring torques, set torques, step (what a minimal
    torque-controlled chain needs each step). The parts come from a second adapter run whose
    torque computation and reads are timed (`_timed_chain`).
    """
    sc = spec.load(spec.resolve(scenario))
    with common.session("pybullet_chain", sc, {"links": n, "dt": dt}) as run, \
            common.session("pybullet_chain", sc, {"links": n, "dt": dt}) as rest:
        row = _bare_loops(run, rest.backend, n, steps, blocks)
    with common.session("pybullet_chain", sc, {"links": n, "dt": dt}, _timed_chain()) as run:
        run.step_to(0.2, observe=False)
        b, tr = run.backend, run.trace
        w0, e0, p0, r0, k0 = tr.wall_s, tr.engine_s, b.physics_s, b.reads_s, tr.steps
        run.step_to(0.2 + blocks * steps * dt, observe=False)
        k = (tr.steps - k0) / 1e6  # per step, in us
        parts = {"step_us": (tr.engine_s - e0) / k, "physics_us": (b.physics_s - p0) / k,
                 "reads_us": (b.reads_s - r0) / k}
        parts["rest_us"] = (tr.wall_s - w0) / k - sum(parts.values())
    return {"scenario": scenario, **row, **parts}


def _copy_state(chain, q, v) -> None:
    """Set a PybulletChain's joint angles q [rad] and rates v [rad/s]."""
    for j, (angle, rate) in enumerate(zip(q, v)):
        chain.p.resetJointState(chain.body, j, float(angle), float(rate), physicsClientId=chain.cid)


def _bare_loops(run, rest, n: int, steps: int, blocks: int) -> dict:
    """bare_loops on built Sessions: the adapter `run` from t = 0.2 s in blocks of `steps`, alternated
    with the two bare loops on the second chain `rest` (a Backend), each started from the adapter's state."""
    b, dt = run.backend, run.backend.step_s
    p, cid, body, joints = rest.p, rest.cid, rest.body, rest.joints
    p.setJointMotorControlArray(body, joints, p.TORQUE_CONTROL, forces=[0.0] * n, physicsClientId=cid)
    k, m = rest.k_joint, 0.01 * rest.k_joint
    run.step_to(0.2, observe=False)
    adapter, bare, somo = [], [], []
    for _ in range(blocks):
        wall = run.trace.wall_s
        run.step_to(run.t + steps * dt, observe=False)
        adapter.append(steps / (run.trace.wall_s - wall))
        _copy_state(rest, b.q, b.v)
        t0 = time.perf_counter()
        for _ in range(steps):
            p.stepSimulation(physicsClientId=cid)
        bare.append(steps / (time.perf_counter() - t0))
        _copy_state(rest, b.q, b.v)
        t0 = time.perf_counter()
        for _ in range(steps):
            q = np.array([s[0] for s in p.getJointStates(body, joints, physicsClientId=cid)])
            p.setJointMotorControlArray(body, joints, p.TORQUE_CONTROL, forces=(m - k * q).tolist(), physicsClientId=cid)
            p.stepSimulation(physicsClientId=cid)
        somo.append(steps / (time.perf_counter() - t0))
        p.setJointMotorControlArray(body, joints, p.TORQUE_CONTROL, forces=[0.0] * n, physicsClientId=cid)
    return {"links": n, "adapter": max(adapter), "bare": max(bare), "somo": max(somo)}


def fem_meshes(meshes) -> list[dict]:
    sc = spec.from_dict(tomllib.loads(SAG))
    ref = model.equilibrium(sc, sc.simulation.duration)
    rows = []
    for nx, ny, nz in meshes:
        settings = {"elements_length": nx, "elements_width": ny, "elements_thickness": nz}
        b, obs, setup, wall = simulate("pybullet_fem", sc, settings)
        rows.append({"mesh": f"{nx}x{ny}x{nz}", "tets": 6 * nx * ny * nz, "setup": setup, "steps_s": b.steps / wall,
                     "rtf": sc.simulation.duration / wall, "sag_ratio": obs.z_m[-1] / ref.z[-1],
                     "tip_angle": 100 * (obs.tip_angle_rad / ref.tip_angle - 1),
                     "tip_pos": 100 * math.hypot(obs.x_m[-1] - ref.x[-1], obs.z_m[-1] - ref.z[-1]) / sc.finger.length})
        print(rows[-1], flush=True)
    return rows, ref


ARC = """
id = "fem_arc-v1"
[finger]
damping_ratio = 1.0
poisson_ratio = {nu}
[actuator]
model = "constant_moment"
moment = {{ times = [0.0, 0.2, 0.6], values = ["0 mN*m", "17 mN*m", "17 mN*m"] }}
[environment]
gravity = [0, 0, 0]
[simulation]
duration = "0.6 s"
output_interval = "50 ms"
"""


def fem_run(sc, mesh, cfl) -> tuple:
    """One FEM case; (backend, observation, setup, wall) or a row saying it diverged."""
    nx, ny, nz = mesh
    settings = {"elements_length": nx, "elements_width": ny, "elements_thickness": nz, "cfl": cfl}
    row = {"mesh": f"{nx}x{ny}x{nz}", "tets": 6 * nx * ny * nz, "cfl": cfl}
    try:
        b, obs, setup, wall = simulate("pybullet_fem", sc, settings)
    except RuntimeError as exc:
        print(row, exc, flush=True)
        return None, {**row, "failed": str(exc)}
    return (b, obs, setup, wall), {**row, "dt": b.dt, "setup": setup, "steps_s": b.steps / wall,
                                   "rtf": sc.simulation.duration / wall}


def fem_arc(runs) -> list[dict]:
    """Uniform moment M = 17 mN*m (a 90 deg arc), no gravity, damping ratio 1: tip angle against the arc
    M L / EI, arc-ness of the shape, stretch of the centreline; `runs` are (mesh, cfl, poisson ratio)."""
    rows = []
    for mesh, cfl, nu in runs:
        sc = spec.from_dict(tomllib.loads(ARC.format(nu=nu)))
        arc = model.Actuation(sc).moment(sc.simulation.duration, 0.0) * sc.finger.length / sc.finger.bending_stiffness
        done, row = fem_run(sc, mesh, cfl)
        row["nu"] = nu
        if done:
            obs = done[1]
            row.update(ratio=obs.tip_angle_rad / arc, tip_angle=100 * (obs.tip_angle_rad / arc - 1),
                       arc_res=100 * circle_fit(obs.x_m, obs.z_m)[1] / sc.finger.length,
                       stretch=100 * (np.hypot(np.diff(obs.x_m), np.diff(obs.z_m)).sum() / sc.finger.length - 1))
        rows.append(row)
        print(rows[-1], flush=True)
    return rows


def fem_scenarios(names, runs) -> list[dict]:
    """The shipped (actuated, in-air) scenarios on the FEM: errors against the reference."""
    rows = []
    for name in names:
        sc = spec.load(SCENARIOS / f"{name}.toml")
        ref = model.equilibrium(sc, sc.simulation.duration)
        for mesh, cfl in runs:
            done, row = fem_run(sc, mesh, cfl)
            row["scenario"] = name
            if done:
                obs = done[1]
                row.update(errors(sc, obs, ref))
                if obs.contact_force_n is not None:
                    row["force_n"] = float(np.linalg.norm(obs.contact_force_n))
                    row["force_ref_n"] = float(np.linalg.norm(ref.contact_force))
            rows.append(row)
            print(rows[-1], flush=True)
    return rows


def fem_bare(sc, settings, steps) -> dict:
    """Steps/s of the adapter's `advance` and of a bare stepSimulation loop on the same built model."""
    with common.session("pybullet_fem", sc, settings) as run:
        b = run.backend
        run.step_to(steps * b.dt, observe=False)
        adapter = steps / run.trace.wall_s
        t0 = time.perf_counter()
        for _ in range(steps):
            b.p.stepSimulation(physicsClientId=b.cid)
        bare = steps / (time.perf_counter() - t0)
    mesh = "x".join(str(settings[k]) for k in ("elements_length", "elements_width", "elements_thickness"))
    return {"mesh": mesh, "scenario": sc.id, "adapter": adapter, "bare": bare, "ratio": adapter / bare}


def write_plot(links_rows, fem_scen_rows, fem_arc_rows) -> None:
    """|Tip-angle error| against real-time factor for the chain and the FEM, one point per setting."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    series = [("pybullet_chain, fold_inflation (links)", [r for r in links_rows if r["scenario"] == "fold_inflation"],
               "links", "o-"),
              ("pybullet_fem, fold_inflation (mesh)", [r for r in fem_scen_rows if r["scenario"] == "fold_inflation"],
               "mesh", "s-"),
              ("pybullet_fem, uniform moment (mesh)", [r for r in fem_arc_rows if r["nu"] == 0.45 and r["cfl"] == 0.5],
               "mesh", "^--")]
    for (label, rows, key, style), offset in zip(series, [(4, 4), (-10, 8), (4, -11)]):
        rows = [r for r in rows if "failed" not in r]
        rtf, err = [r["rtf"] for r in rows], [abs(r["tip_angle"]) for r in rows]
        ax.loglog(rtf, err, style, label=label)
        for r, x, y in zip(rows, rtf, err):
            ax.annotate(str(r[key]), (x, y), textcoords="offset points", xytext=offset, fontsize=7)
    ax.set_xlim(ax.get_xlim()[0], 2 * ax.get_xlim()[1])  # room for the labels of the fastest points
    ax.axvline(1.0, color="0.6", lw=0.8, ls=":")
    ax.plot([5], [2], "k*", ms=9, label="chain target (>= 5x real time, <= 2 %)")
    ax.set_xlabel("real-time factor (simulated s per wall s)")
    ax.set_ylabel("|tip-angle error| [%]")
    ax.set_title("PyBullet backends: accuracy against speed (one run, 2 shared cores)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(PLOT, dpi=110)
    plt.close(fig)


def table(rows, cols) -> list[str]:
    out = ["| " + " | ".join(h for h, _ in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        out.append("| " + " | ".join(fmt(r, key) for _, key in cols) + " |")
    return out


def fmt(row, key) -> str:
    if "failed" in row and key not in ("scenario", "links", "dt", "mesh", "tets", "cfl", "nu"):
        return "diverged" if key == "tip_angle" else ""
    v = row.get(key, "")
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1e3 else f"{v:.0f}"
    return str(v)


CHAIN_COLS = [("scenario", "scenario"), ("links", "links"), ("dt [s]", "dt"), ("tip angle err [%]", "tip_angle"),
              ("tip pos err [% L]", "tip_pos"), ("curvature err [% max]", "curvature"), ("force err [%]", "force"),
              ("steps/s", "steps_s"), ("real-time factor", "rtf"), ("setup [s]", "setup")]


ADAPTER_HEADING = "### pybullet_chain: adapter against bare loops"


def adapter_section(bare_rows) -> list[str]:
    """The doc's section on the adapter's speed against bare loops, with the adapter step's parts."""
    rows = [{**r, "ratio_bare": r["adapter"] / r["bare"], "ratio_somo": r["adapter"] / r["somo"],
             "physics_share": r["physics_us"] / r["step_us"]} for r in bare_rows]
    lines = ["", f"{ADAPTER_HEADING} (steps/s, best of 7 interleaved blocks of 1000 steps in one run)", "",
             "bare: `stepSimulation` alone on a second copy of the chain, set to the adapter's moving state before each "
             "block (Bullet's step costs about 1.5 times more moving than at rest), zero torques; SoMo loop: read the joint states, "
             "explicit springs, set the torques, step (the least a torque-controlled chain needs). The parts of the "
             "adapter's step [us] come from a second run with the torque computation and the reads timed: Bullet's "
             "step, the trhbench physics (the joint torques: implicit spring-damper, weight, fluid loads and held "
             "contacts, which Bullet has no joint springs for), the reads (`getJointStates`, `getContactPoints`) "
             "and the rest (`setJointMotorControlArray`, the loop).", ""]
    lines += table(rows, [("scenario", "scenario"), ("links", "links"), ("adapter", "adapter"),
                          ("bare stepSimulation", "bare"), ("SoMo loop", "somo"), ("adapter / bare", "ratio_bare"),
                          ("adapter / SoMo loop", "ratio_somo"), ("Bullet step [us]", "step_us"),
                          ("trhbench physics [us]", "physics_us"), ("reads [us]", "reads_us"), ("rest [us]", "rest_us"),
                          ("physics / Bullet step", "physics_share")])
    return lines


def adapter_rows() -> list[dict]:
    """bare_loops over the link counts on fold_inflation, and on the contact and water scenarios at 20."""
    rows = [bare_loops(n, 1e-3, 1000) for n in (5, 10, 20, 40, 80)]
    return rows + [bare_loops(20, 1e-3, 1000, name) for name in ("grasp_cube", "underwater_drag")]


def rewrite_adapter_section(rows) -> None:
    """Replace the adapter section of the existing doc (up to the next heading) with new measurements."""
    text = DOC.read_text(encoding="utf-8")
    start = text.index(ADAPTER_HEADING)
    end = text.index("\n#", start)
    stamp = (f"\n\nRe-measured alone ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, 1-min load "
             f"{os.getloadavg()[0]:.1f}): `.venv/bin/python benchmarks/pybullet_convergence.py --adapter`.\n")
    DOC.write_text(text[:start] + "\n".join(adapter_section(rows)[1:]).rstrip() + stamp + text[end:], encoding="utf-8")


def write_doc(links_rows, dt_rows, bare_rows, fem_arc_rows, fem_scen_rows, fem_rows, fem_ref, fem_bare_rows,
              elapsed) -> None:
    import pybullet  # noqa: F401 (version below)
    from importlib.metadata import version

    lines = DOC.read_text(encoding="utf-8").split("<!-- measured -->")[0] if DOC.exists() else ""
    lines = [lines.rstrip(), "<!-- measured -->", "",
             f"## Measured ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, pybullet {version('pybullet')}, "
             f"Python {platform.python_version()}, {os.cpu_count()} shared CPU cores, OPENBLAS_NUM_THREADS="
             f"{os.environ['OPENBLAS_NUM_THREADS']}; {elapsed:.0f} s in all)", "",
             "Reproduce: `.venv/bin/python benchmarks/pybullet_convergence.py`. Timings are noisy (the machine is "
             "shared); compare ratios within one run.", "",
             f"![tip-angle error against real-time factor]({PLOT.name})", "",
             "### pybullet_chain: links (errors against `model.equilibrium` at the final time)", ""]
    lines += table(links_rows, CHAIN_COLS)
    lines += ["", "### pybullet_chain: time step", ""]
    lines += table(dt_rows, CHAIN_COLS)
    lines += adapter_section(bare_rows)
    lines += ["", "### pybullet_fem: uniform moment M = 17 mN*m (arc M L / EI = 90.2 deg), no gravity, damping ratio 1", ""]
    lines += table(fem_arc_rows, [("mesh (hexahedra x 6 tets)", "mesh"), ("tets", "tets"), ("nu", "nu"), ("cfl", "cfl"),
                                  ("dt [s]", "dt"), ("tip angle / arc", "ratio"), ("tip angle err [%]", "tip_angle"),
                                  ("arc residual [% L]", "arc_res"), ("centreline stretch [%]", "stretch"),
                                  ("steps/s", "steps_s"), ("real-time factor", "rtf"), ("setup [s]", "setup")])
    lines += ["", "### pybullet_fem: shipped scenarios (errors against `model.equilibrium` at the final time)", ""]
    lines += table(fem_scen_rows, [("scenario", "scenario"), ("mesh", "mesh"), ("dt [s]", "dt"),
                                   ("tip angle err [%]", "tip_angle"), ("tip pos err [% L]", "tip_pos"),
                                   ("curvature err [% max]", "curvature"), ("force [N]", "force_n"),
                                   ("reference force [N]", "force_ref_n"), ("steps/s", "steps_s"),
                                   ("real-time factor", "rtf"), ("setup [s]", "setup")])
    lines += ["", f"### pybullet_fem: gravity sag of the default finger, unactuated (reference "
              f"tip z = {fem_ref.z[-1] * 1e3:.2f} mm, tip angle {math.degrees(fem_ref.tip_angle):.2f} deg)", ""]
    lines += table(fem_rows, [("mesh (hexahedra x 6 tets)", "mesh"), ("tets", "tets"), ("sag / reference", "sag_ratio"),
                              ("tip angle err [%]", "tip_angle"), ("tip pos err [% L]", "tip_pos"),
                              ("steps/s", "steps_s"), ("real-time factor", "rtf"), ("setup [s]", "setup")])
    lines += ["", "### pybullet_fem: adapter against a bare stepSimulation loop on the same model (steps/s in one run)", ""]
    lines += table(fem_bare_rows, [("mesh", "mesh"), ("scenario", "scenario"), ("adapter", "adapter"),
                                   ("bare stepSimulation", "bare"), ("adapter / bare", "ratio")])
    lines += [""]
    DOC.parent.mkdir(parents=True, exist_ok=True)
    DOC.write_text("\n".join(lines), encoding="utf-8")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sweep, print only")
    ap.add_argument("--replot", action="store_true", help=f"redraw {PLOT.name} from {ROWS.name}, run nothing")
    ap.add_argument("--adapter", action="store_true", help="re-measure only the adapter against bare loops, in the doc")
    args = ap.parse_args()
    if args.adapter:
        rewrite_adapter_section(adapter_rows())
        return
    if args.replot:
        write_plot(**json.loads(ROWS.read_text(encoding="utf-8")))
        return
    t0 = time.perf_counter()
    names = ["fold_inflation", "grasp_cube", "underwater_drag"]
    if args.quick:
        chain_links(names[:1], [5, 10], 1e-3)
        print(bare_loops(10, 1e-3, 300, blocks=2))
        fem_meshes([(5, 1, 1)])
        fem_arc([((5, 1, 1), 0.5, 0.45)])
        return
    links_rows = chain_links(names, [5, 10, 20, 40, 80], 1e-3)
    links_rows += chain_links(["grasp_cube"], [80], 5e-4)  # the tip impact needs a shorter step on 1.25 mm links
    dt_rows = chain_dt(names, 10, [5e-4, 1e-3, 2e-3, 5e-3])
    bare_rows = adapter_rows()
    fem_arc_rows = fem_arc([(m, 0.5, 0.45) for m in FEM_MESHES] + [((10, 1, 1), c, 0.45) for c in (0.25, 1.0)]
                           + [((10, 1, 1), 0.5, nu) for nu in (0.3, 0.2)])
    fem_scen_rows = fem_scenarios(names[:2], [((5, 1, 1), 0.5), ((10, 1, 1), 0.5), ((20, 1, 2), 0.5), ((30, 2, 3), 0.5)])
    fem_rows, fem_ref = fem_meshes(FEM_MESHES)
    arc = spec.from_dict(tomllib.loads(ARC.format(nu=0.45)))
    sag = spec.from_dict(tomllib.loads(SAG))
    fem_bare_rows = [fem_bare(sc, {"elements_length": nx, "elements_width": ny, "elements_thickness": nz}, steps)
                     for sc, (nx, ny, nz), steps in ((arc, (10, 1, 1), 20000), (arc, (20, 1, 2), 5000), (sag, (20, 1, 2), 5000))]
    plotted = {"links_rows": links_rows, "fem_scen_rows": fem_scen_rows, "fem_arc_rows": fem_arc_rows}
    ROWS.write_text(json.dumps(plotted, indent=1, default=float), encoding="utf-8")
    write_plot(**plotted)
    write_doc(links_rows, dt_rows, bare_rows, fem_arc_rows, fem_scen_rows, fem_rows, fem_ref, fem_bare_rows,
              time.perf_counter() - t0)


if __name__ == "__main__":
    main()
