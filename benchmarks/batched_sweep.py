"""Batched sweep: variants per second of a MuJoCo settings sweep run as batches (many cases in one
worker process) against one process per case, on the `bench sweep` code path; and whether the
records are the same.

    .venv/bin/python benchmarks/batched_sweep.py [--links 2 41] [--dt 2e-3 1.6e-3 1.3e-3 1.1e-3 1e-3] [--workers 2]
    .venv/bin/python benchmarks/batched_sweep.py --rollout [--variants 64]

Default: mujoco_chain on fold_inflation, n_links 2..41 x 5 time steps (2 to 1 ms: cases of tens of
milliseconds, the sweeps batching is for) = 200 variants, both runs
through `execution.execute` (journal, progress, results.json) with the same workers, references
computed once before either. Records are compared field by field, measured timings left out
(`metrics` of kind timing, `*_per_s`, `process_s`, `notes`).

`--rollout` measures what `mujoco.rollout` could buy where it applies at all (a load that does not
depend on the state: constant_moment in air on the chain), against the adapter's own stepping.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from trhbench import spec
from trhbench.metrics.registry import METRICS, TIMING
from trhbench.run.execution import execute
from trhbench.run.runner import Case, reference_for, run_case
from trhbench.testing.scenarios import moment, toml_text

MEASURED = {m.name for m in METRICS.values() if m.kind == TIMING} - {"steps", "sim_time_s"}
CONSTANT_MOMENT = toml_text("constant_moment_air-v1", actuator=moment("4 mN*m"),
                            simulation={"duration": "0.5 s", "output_interval": "5 ms"})


def without_timings(record: dict) -> dict:
    """A record without what is measured rather than computed."""
    out = {k: v for k, v in record.items() if k not in ("process_s", "stderr_tail", "notes")}
    out["metrics"] = {k: v for k, v in (record.get("metrics") or {}).items()
                      if k not in MEASURED and not k.endswith("_per_s")}
    return out


def differences(a, b, where="") -> list[str]:
    """Paths of the fields where two records differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b)) for d in differences(a.get(k), b.get(k), f"{where}.{k}")]
    return [] if a == b else [f"{where}: {str(a)[:80]} / {str(b)[:80]}"]


def timed_run(cases: list[Case], folder: Path, scenario: spec.Scenario, workers: int, batch) -> tuple[float, list]:
    """Wall time [s] of the cases through `execute`, and the records."""
    t0 = time.perf_counter()
    records, complete = execute(cases, folder, [scenario], workers=workers, batch=batch)
    wall = time.perf_counter() - t0
    assert complete
    return wall, records


def sweep(args) -> None:
    """The batched and the one-process-per-case run of the same sweep, side by side."""
    scenario = spec.load(args.scenario)
    cases = [Case(args.scenario, "mujoco_chain", {"n_links": n, "dt": dt}, timeout_s=600)
             for n in range(args.links[0], args.links[1] + 1) for dt in args.dt]
    reference_for(scenario)  # once, cached: not part of either run
    run_case(cases[0])  # start the fork server
    with tempfile.TemporaryDirectory(prefix="trhbench-batched-") as tmp:
        alone_s, alone = timed_run(cases, Path(tmp, "alone"), scenario, args.workers, 1)
        load_a = load()
        batched_s, batched = timed_run(cases, Path(tmp, "batched"), scenario, args.workers, args.batch)
    same = sum(without_timings(a) == without_timings(b) for a, b in zip(alone, batched))
    for a, b in zip(alone, batched):
        if without_timings(a) != without_timings(b):
            print(f"differ: {a['settings']}: {differences(without_timings(a), without_timings(b))}")
    engine = sum(r["metrics"]["setup_s"] + r["metrics"]["wall_s"] for r in batched if r["status"] == "ok")
    print(f"{len(cases)} variants, mujoco_chain on {scenario.id}, {args.workers} worker(s), "
          f"statuses {sorted({r['status'] for r in batched})}")
    print(f"one process per case: {alone_s:.1f} s, {len(cases) / alone_s:.1f} variants/s  ({load_a})")
    print(f"batched (--batch {args.batch or 'auto'}): {batched_s:.1f} s, {len(cases) / batched_s:.1f} variants/s  "
          f"({load()})")
    print(f"speed-up {alone_s / batched_s:.2f}x; engine build + stepping {engine:.1f} s of CPU in all; "
          f"records identical (timings aside): {same} of {len(cases)}")


def rollout(args) -> None:
    """Stepping time of `variants` chains under a constant moment in air: the adapter's loop (load +
    mj_step per step), a bare mj_step loop, and one mujoco.rollout call on 1 and 2 threads."""
    import mujoco
    import numpy as np
    from mujoco import rollout as mj_rollout

    from trhbench.run.simulate import Session

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp, "cm.toml")
        path.write_text(CONSTANT_MOMENT)
        sessions = [Session(str(path), "mujoco_chain", {"n_links": 10, "dt": 1e-3 * (1 + 0.002 * i)})
                    for i in range(args.variants)]
        for s in sessions:
            s.build()
        duration = spec.load(str(path)).simulation.duration
    backends = [s.backend for s in sessions]
    nstep = int(round(duration / backends[0].model.opt.timestep))
    models = [b.model for b in backends]
    spec_bits = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
    starts = []
    for b in backends:
        state = np.empty(mujoco.mj_stateSize(b.model, spec_bits))
        mujoco.mj_getState(b.model, b.data, state, spec_bits)
        starts.append(state)
    moment = [b.act.moment(0.0, 0.0) for b in backends]  # constant_moment: the same at every state
    control = np.array([[np.full(b.model.nv, m)] for b, m in zip(backends, moment)])
    t0 = time.perf_counter()
    for s, b in zip(sessions, backends):
        s.step_to(nstep * b.model.opt.timestep, observe=False)
    adapter = time.perf_counter() - t0
    t0 = time.perf_counter()
    for b in backends:
        d = mujoco.MjData(b.model)
        d.qfrc_applied[:] = moment[0]
        for _ in range(nstep):
            mujoco.mj_step(b.model, d)
    bare = time.perf_counter() - t0
    times = {}
    for threads in (1, 2):
        datas = [mujoco.MjData(models[0]) for _ in range(threads)]
        t0 = time.perf_counter()
        state, _ = mj_rollout.rollout(models, datas, np.array(starts), control, nstep=nstep,
                                      control_spec=mujoco.mjtState.mjSTATE_QFRC_APPLIED.value)
        times[threads] = time.perf_counter() - t0
    last = [b.data.qpos.copy() for b in backends]
    qpos0 = 1 + models[0].nq  # FULLPHYSICS state: time, qpos, qvel, ...
    diff = max(float(np.max(np.abs(state[i, -1, 1:qpos0] - last[i]))) for i in range(len(backends)))
    print(f"{args.variants} variants x {nstep} steps, mujoco_chain 10 links, constant moment in air ({load()}):")
    print(f"adapter loop {adapter:.3f} s; bare mj_step loop {bare:.3f} s; rollout 1 thread {times[1]:.3f} s, "
          f"2 threads {times[2]:.3f} s; adapter / rollout(2) = {adapter / times[2]:.2f}x; "
          f"max |qpos| difference rollout vs adapter {diff:.2g} rad")


def load() -> str:
    return "load avg %.1f %.1f %.1f" % os.getloadavg()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="fold_inflation")
    parser.add_argument("--links", type=int, nargs=2, default=[2, 41], metavar=("FIRST", "LAST"))
    parser.add_argument("--dt", type=float, nargs="+", default=[2e-3, 1.6e-3, 1.3e-3, 1.1e-3, 1e-3])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--batch", type=int, default=None, help="cases per process (default: automatic)")
    parser.add_argument("--rollout", action="store_true", help="measure mujoco.rollout instead")
    parser.add_argument("--variants", type=int, default=64, help="chains in the rollout measurement")
    args = parser.parse_args()
    rollout(args) if args.rollout else sweep(args)


if __name__ == "__main__":  # the fork server re-imports this module in each case's process
    main()
