"""What each case cost when it last ran, so that the next run starts the longest cases first.

Kept beside the reference cache (costs.json): case -> the seconds its process took. A run orders its
work longest first (LPT), so that the workers finish together instead of one core waiting on the
last long case; a case never run is estimated by its backend's median, or put first when the
backend has never run here.
"""
from __future__ import annotations

import json
import math
import statistics
from pathlib import Path

from trhbench.run import results

MAX_ENTRIES = 20000  # past this the oldest entries go: a cache, never a growing log
MAX_BYTES = 8 << 20


def path() -> Path:
    return results.cache_root() / "costs.json"


def key(case) -> str:
    """What identifies a case's cost: its scenario file, backend, setting overrides and quick flag."""
    return json.dumps([str(case.scenario), case.backend, case.settings, bool(case.quick)], sort_keys=True)


def load() -> dict[str, float]:
    """The recorded costs [s] ({} when none, or when the file is unreadable: it is only a cache)."""
    from trhbench.spec import read_text_bounded

    try:
        data = json.loads(read_text_bounded(path(), MAX_BYTES))
    except (OSError, ValueError, RecursionError):
        return {}
    if not isinstance(data, dict):
        return {}
    return {k: float(v) for k, v in data.items() if isinstance(v, (int, float)) and math.isfinite(v) and v >= 0}


def record(pairs) -> None:
    """Store the cost [s] of each (case, record) whose record has a process time; never raises."""
    fresh = {key(case): rec["process_s"] for case, rec in pairs if isinstance(rec.get("process_s"), (int, float))}
    if not fresh:
        return
    costs = load()
    for k in fresh:
        costs.pop(k, None)  # re-inserted last: the newest entries survive the trim
    costs.update(fresh)
    costs = dict(list(costs.items())[-MAX_ENTRIES:])
    try:
        path().parent.mkdir(parents=True, exist_ok=True)
        results.atomic_write(path(), json.dumps(costs))
    except OSError:  # a read-only cache costs the ordering of the next run, nothing else
        pass


def estimates(cases, known: dict[str, float] | None = None) -> list[float]:
    """Per case its expected cost [s]: recorded, else its backend's median, else infinity (unknown: first)."""
    known = load() if known is None else known
    by_backend: dict[tuple, list[float]] = {}
    for k, seconds in known.items():
        try:
            _, backend, _, quick = json.loads(k)
        except (ValueError, TypeError):
            continue
        by_backend.setdefault((backend, quick), []).append(seconds)
    medians = {b: statistics.median(v) for b, v in by_backend.items()}
    return [known.get(key(c), medians.get((c.backend, bool(c.quick)), math.inf)) for c in cases]


def longest_first(units: list[list[int]], cost: list[float]) -> list[list[int]]:
    """The units (lists of case indices) ordered by their summed cost, the longest first."""
    return sorted(units, key=lambda unit: -sum(cost[i] for i in unit))
