"""engine_share per backend at the defaults, and the adapter / bare step-rate ratio where the engine
can be stepped bare on the same model (issue 19): `python benchmarks/engine_share.py SCENARIOS BACKEND...`;
with `--before REV` first, each backend's file at git revision REV runs beside it, interleaved
(rows marked REV and now), for a before/after measured in one run.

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
from trhbench.run.simulate import Session
from trhbench.spec import output_times

# fast enough to run 3 times: the best of them against the noise of the shared cores
REPEATED = ("mujoco_rod", "mujoco_chain", "pybullet_chain", "pymunk", "pyelastica", "exudyn_beam")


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


def measure(scenario: str, name: str, classes=(None,)):
    """Per backend class (None: the registry's), (fastest Trace, best bare rate [1/s] or None) over
    the repeats, the classes interleaved."""
    best, bare = [None] * len(classes), [None] * len(classes)
    for _ in range(3 if name in REPEATED else 1):
        for i, cls in enumerate(classes):
            with Session(scenario, name, backend_class=cls) as run:
                for t in output_times(run.scenario):
                    run.step_to(float(t))
                rate = bare_rate(name, run.backend, run.trace.steps)
            if best[i] is None or run.trace.wall_s < best[i].wall_s:
                best[i] = run.trace
            bare[i] = rate if bare[i] is None else max(bare[i], rate)
    return list(zip(best, bare))


def class_at(rev: str, name: str):
    """The backend class `name` as its file was at git revision `rev`."""
    import importlib.util
    import inspect
    import subprocess
    import tempfile
    from pathlib import Path

    from trhbench.backends import registry

    current = registry.load_class(name)
    path = Path(inspect.getsourcefile(current))
    root = subprocess.run(["git", "rev-parse", "--show-toplevel"], capture_output=True, text=True, check=True,
                          cwd=path.parent).stdout.strip()
    source = subprocess.run(["git", "show", f"{rev}:{path.relative_to(root)}"], capture_output=True, text=True,
                            check=True, cwd=root).stdout
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:
        f.write(source)
    loader = importlib.util.spec_from_file_location(f"{path.stem}_at_{rev}", f.name)
    module = importlib.util.module_from_spec(loader)
    loader.loader.exec_module(module)
    return getattr(module, current.__name__)


def main(argv):
    before = argv[1] if argv[:1] == ["--before"] else None
    argv = argv[2:] if before else argv
    for scenario in argv[0].split(","):
        for name in argv[1:]:
            classes, labels = ((class_at(before, name), None), (f"{name} {before}", f"{name} now")) if before \
                else ((None,), (name,))
            try:
                results = measure(scenario, name, classes)
            except Unsupported:
                print(f"| {scenario} | {name} | unsupported | | | | |", flush=True)
                continue
            for label, (tr, bare) in zip(labels, results):
                ratio = f"{tr.steps / tr.wall_s / bare:.2f}" if bare else "-"
                print(f"| {scenario} | {label} | {tr.wall_s:.3g} | {tr.engine_s:.3g} | "
                      f"{tr.engine_s / tr.wall_s:.2f} | {tr.steps} | {ratio} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
