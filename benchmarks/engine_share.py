"""engine_share per backend at the defaults, and the adapter / bare step-rate ratio where the engine
can be stepped bare on the same model (issue 19): `python benchmarks/engine_share.py SCENARIOS BACKEND...`.

SCENARIOS is comma-separated. Prints markdown rows: scenario, backend, wall_s, engine_s [s],
engine_share, steps, adapter/bare. The fast backends (REPEATED) are run 3 times (best wall time
kept, best bare rate), the others once. The bare loop runs as many steps as the adapter on the built model:
MuJoCo from its reset state with the last loads frozen, Bullet and Chipmunk from the final state,
PyElastica's PositionVerlet on a new straight rod of the same section, elements and dt with its clamp
only (no forcing or damper: in water too, the bare engine has no fluid).
"""
import sys
import time

from trhbench.backends.base import Unsupported
from trhbench.simulate import Session, output_times

REPEATED = ("mujoco_rod", "mujoco_chain", "pybullet_chain", "pymunk", "pyelastica")  # fast: best of 3 against noise


def bare_rate(name, b, n):
    """Engine steps per second with no adapter work, on the same built model [1/s]; None if not offered."""
    if name.startswith("mujoco"):
        m, d, step = b.model, b.data, b.mj.mj_step
        xfrc, qfrc = d.xfrc_applied.copy(), d.qfrc_applied.copy()
        b.mj.mj_resetData(m, d)  # same initial state, loads frozen at their last values
        d.xfrc_applied[:], d.qfrc_applied[:] = xfrc, qfrc
        t0 = time.perf_counter()
        for _ in range(n):
            step(m, d)
    elif name == "pybullet_chain":
        p, cid = b.p, b.cid
        t0 = time.perf_counter()
        for _ in range(n):
            p.stepSimulation(physicsClientId=cid)
    elif name == "pymunk":
        step, dt = b.space.step, b.dt_s / b.u.T
        t0 = time.perf_counter()
        for _ in range(n):
            step(dt)
    elif name == "pyelastica":
        import elastica as ea
        from pyelastica_convergence import bare_simulator

        sim, step, t, dt = bare_simulator(b), ea.PositionVerlet().step, 0.0, b.dt
        t0 = time.perf_counter()
        for _ in range(n):
            t = step(sim, t, dt)
    else:
        return None
    return n / (time.perf_counter() - t0)


def measure(scenario: str, name: str):
    """(fastest Trace, best bare rate [1/s] or None) over the repeats."""
    best, bare = None, None
    for _ in range(3 if name in REPEATED else 1):
        with Session(scenario, name) as run:
            for t in output_times(run.scenario):
                run.step_to(float(t))
            rate = bare_rate(name, run.backend, run.trace.steps)
        if best is None or run.trace.wall_s < best.wall_s:
            best = run.trace
        bare = rate if bare is None else max(bare, rate)
    return best, bare


def main(argv):
    for scenario in argv[0].split(","):
        for name in argv[1:]:
            try:
                tr, bare = measure(scenario, name)
            except Unsupported:
                print(f"| {scenario} | {name} | unsupported | | | | |", flush=True)
                continue
            ratio = f"{tr.steps / tr.wall_s / bare:.2f}" if bare else "-"
            print(f"| {scenario} | {name} | {tr.wall_s:.3g} | {tr.engine_s:.3g} | {tr.engine_s / tr.wall_s:.2f} | "
                  f"{tr.steps} | {ratio} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
