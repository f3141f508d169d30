"""Parallel speed-up of a 16-case CPU-bound sweep: 2 local workers and a 2-worker Dask LocalCluster
against 1 worker, next to the speed-up two plain busy processes get on this machine right now.

    .venv/bin/python benchmarks/parallel_speedup.py [--cases 16] [--repeat 1]

Each case is the analytic backend on fold_inflation (the elastica solved at 100 load steps, about
1.5 s of CPU on an idle core). The machine may be shared: the load average is printed with each
figure, and the busy-loop ceiling says what speed-up the free cores allowed at that moment.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import time

from trhbench.run.runner import Case, run_cases

BUSY_LOOPS = 30_000_000  # iterations of the ceiling's busy loop (about 1.5 s on an idle core)


def sweep_cases(n: int) -> list[Case]:
    """n cases of about equal CPU cost (only the reported point count differs)."""
    return [Case("fold_inflation", "analytic", {"points": 3 + 2 * i}) for i in range(n)]


def timed(cases: list[Case], **how) -> tuple[float, list[dict]]:
    """Wall time [s] of running the cases, and the records (checked to be ok)."""
    t0 = time.perf_counter()
    records = run_cases(cases, **how)
    wall = time.perf_counter() - t0
    bad = [r["message"] for r in records if r["status"] != "ok"]
    if bad:
        raise RuntimeError(f"cases failed: {bad[:3]}")
    return wall, records


def _busy(n: int) -> None:
    x = 0
    for i in range(n):
        x += i


def ceiling() -> float:
    """Speed-up of 2 busy processes over 1 doing the same total work, measured now."""
    ctx = multiprocessing.get_context("fork")

    def run(procs: int) -> float:
        t0 = time.perf_counter()
        ps = [ctx.Process(target=_busy, args=(BUSY_LOOPS // procs,)) for _ in range(procs)]
        for p in ps:
            p.start()
        for p in ps:
            p.join()
        return time.perf_counter() - t0

    return run(1) / run(2)


def dask_wall(cases: list[Case], daemon: bool) -> float:
    """Wall time on a fresh 2-worker LocalCluster (startup and worker warm-up excluded)."""
    import dask
    from distributed import LocalCluster

    with dask.config.set({"distributed.worker.daemon": daemon}):
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None) as cluster:
            timed(cases[:2], scheduler=cluster.scheduler_address)  # imports on both workers
            return timed(cases, scheduler=cluster.scheduler_address)[0]


def load() -> str:
    return "load avg %.1f %.1f %.1f" % os.getloadavg()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=16)
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    cases = sweep_cases(args.cases)
    timed(cases[:1])  # start the fork server
    print(f"{len(cases)} cases, {os.cpu_count()} cores")
    for _ in range(args.repeat):
        print(f"busy-loop ceiling (2 vs 1 process): {ceiling():.2f}x  ({load()})")
        one, records = timed(cases, workers=1)
        work = sum(r["metrics"]["setup_s"] + r["metrics"]["wall_s"] for r in records)
        print(f"1 worker:  {one:6.1f} s wall, {work:.1f} s of engine work  ({load()})")
        two = timed(cases, workers=2)[0]
        print(f"2 workers: {two:6.1f} s wall, speed-up {one / two:.2f}x  ({load()})")
        for daemon in (True, False):
            wall = dask_wall(cases, daemon)
            how = "daemonic workers: a fresh interpreter per case" if daemon else "worker.daemon=False: forked cases"
            print(f"Dask 2 workers ({how}): {wall:6.1f} s wall, speed-up {one / wall:.2f}x  ({load()})")
        print(f"busy-loop ceiling (2 vs 1 process): {ceiling():.2f}x  ({load()})")


if __name__ == "__main__":  # the fork server re-imports this module in each case's process
    main()
