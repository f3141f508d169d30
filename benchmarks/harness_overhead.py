"""Harness overhead: what a case costs beyond the engine's own work (build + stepping), as a share of
its wall time, and how the whole run scales with the number of cases.

    .venv/bin/python benchmarks/harness_overhead.py [--long-s 10] [--counts 100 1000]

Overhead parts, per case: process start (fork from the preloaded server, or a fresh interpreter)
with the worker's spec loading and the transfer of its frames, spec loading in the parent, metrics
(parent), and writing results.json/.csv. The share is measured on real cases of about `--long-s`
seconds (pymunk on fold_inflation with a finer step; the analytic backend on a long scenario, which
has many frames); the scaling on N tiny analytic cases through the same code path as `bench run`
(journal, progress lines, results.json, results.csv), one worker.
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from trhbench import spec
from trhbench.run import runner
from trhbench.run.execution import execute
from trhbench.run.runner import Case, Live
from trhbench.testing.scenarios import NO_GRAVITY, moment, toml_text

TINY = toml_text("tiny-v1", actuator=moment("5 mN*m"), environment=NO_GRAVITY,
                 simulation={"duration": "0.1 s", "output_interval": "0.1 s"})
LONG = """id = "long-v1"
[actuator]
pressure = {{ times = [0.0, {ramp}], values = ["0 kPa", "50 kPa"] }}
[simulation]
duration = "{duration} s"
output_interval = "10 ms"
"""


def breakdown(case: Case, launch=None) -> dict:
    """Seconds of each part of one case run through the runner's own steps; `launch` picks fork or exec."""
    t0 = time.perf_counter()
    scenario = spec.load(case.scenario)
    ref = runner.reference_for(scenario)  # cached after the first call: not a per-case cost
    t1 = time.perf_counter()
    raw = runner.spawn(case, Live(), fork=None if launch is None else launch())
    t2 = time.perf_counter()
    record = runner.record(scenario, case, raw, ref)
    t3 = time.perf_counter()
    if record["status"] != "ok":
        raise RuntimeError(f"{case}: {record['message']}")
    engine = raw["setup_s"] + raw["wall_s"]
    return {"spec_s": t1 - t0, "process_s": (t2 - t1) - engine, "engine_s": engine, "metrics_s": t3 - t2,
            "frames": len(raw["frames"]), "record": record}


def write_cost(records: list[dict], scenario: spec.Scenario) -> float:
    """Seconds to write results.json + .csv for these records."""
    from trhbench.run import results

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        refs = {results.reference_key(scenario.id, scenario.spec_hash): runner.reference_for(scenario)}
        results.write(Path(tmp), records, refs)
        return time.perf_counter() - t0


def scenario_file(folder: Path, name: str, duration: float) -> Path:
    path = folder / f"{name}.toml"
    path.write_text(LONG.format(ramp=round(duration * 0.6, 3), duration=duration))
    return path


def long_case(folder: Path, seconds: float) -> None:
    """Overhead share of cases of about `seconds` of engine work (forked and fresh interpreter).

    pymunk on fold_inflation (101 frames, dt scaled to the length wanted), and the analytic backend on a
    long scenario (many frames: the worst case for transfer and metrics).
    """
    from trhbench.backends import registry

    long = []
    if not registry.missing("pymunk"):
        probe = breakdown(Case("fold_inflation", "pymunk", {"dt": 1e-4}))["engine_s"]
        long.append(Case("fold_inflation", "pymunk", {"dt": float(f"{1e-4 * probe / seconds:.2g}")}))
    probe = breakdown(Case(str(scenario_file(folder, "probe", 0.3)), "analytic"))
    per_frame = probe["engine_s"] / probe["frames"]  # calibrated now, on this machine's current load
    long.append(Case(str(scenario_file(folder, "long", round(max(0.1, seconds / per_frame / 100), 2))), "analytic"))
    for case in long:
        runner.reference_for(spec.load(case.scenario))  # once per scenario (cached), not a per-case cost
        for how, launch in (("forked", None), ("fresh interpreter", lambda: False)):
            b = breakdown(case, launch=launch)
            writing = write_cost([b["record"]], spec.load(case.scenario))
            over = b["spec_s"] + b["process_s"] + b["metrics_s"] + writing
            print(f"{case.backend} {case.settings} {b['engine_s']:.2f} s case ({b['frames']} frames), {how}: "
                  f"process {b['process_s']:.3f} s, spec {b['spec_s']:.3f} s, metrics {b['metrics_s']:.3f} s, "
                  f"writing {writing:.3f} s: overhead {over:.3f} s = {100 * over / (b['engine_s'] + over):.2f} % "
                  f"of the case  ({load()})")


def scaling(folder: Path, counts: list[int]) -> None:
    """Wall time of N tiny cases through `execute` (the `bench run` path), one worker."""
    path = folder / "tiny.toml"
    path.write_text(TINY)
    scenario = spec.load(path)
    totals = []
    for n in counts:
        cases = [Case(str(path), "analytic") for _ in range(n)]  # alike, so that records keep one size
        t0 = time.perf_counter()
        records, _ = execute(cases, folder / f"run{n}", [scenario], workers=1)
        wall = time.perf_counter() - t0
        engine = sum(r["metrics"]["setup_s"] + r["metrics"]["wall_s"] for r in records)
        totals.append(wall - engine)
        size = (folder / f"run{n}" / "results.json").stat().st_size / 1e6
        print(f"{n:5d} tiny cases: {wall:7.1f} s wall, engine {engine:.1f} s, overhead {1e3 * totals[-1] / n:.1f} ms "
              f"a case, results.json {size:.1f} MB  ({load()})")
    if len(counts) > 1 and max(counts) < 1000:
        per_case = (totals[-1] - totals[0]) / (counts[-1] - counts[0])  # linear in N: T = T0 + N t
        fixed = totals[0] - per_case * counts[0]
        print(f"EXTRAPOLATED (linear through N = {counts[0]} and {counts[-1]}, not measured): 1000 tiny cases "
              f"~ {fixed + 1000 * per_case:.0f} s of overhead ({1e3 * per_case:.1f} ms a case + {fixed:.1f} s fixed)")


def load() -> str:
    return "load avg %.1f %.1f %.1f" % os.getloadavg()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--long-s", type=float, default=10.0, help="engine seconds of the long case")
    parser.add_argument("--counts", type=int, nargs="+", default=[100, 1000])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="trhbench-overhead-") as tmp:
        folder = Path(tmp)
        (folder / "warm.toml").write_text(TINY)
        warm = Case(str(folder / "warm.toml"), "analytic")
        runner.run_case(warm)  # start the fork server
        tiny = [breakdown(warm) for _ in range(5)]
        print("tiny case, forked: " + ", ".join(f"{k} {statistics.median(b[k] for b in tiny) * 1e3:.1f} ms"
                                                for k in ("process_s", "spec_s", "metrics_s", "engine_s")))
        long_case(folder, args.long_s)
        scaling(folder, args.counts)


if __name__ == "__main__":  # the fork server re-imports this module in each case's process
    main()
