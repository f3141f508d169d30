"""Runs start their longest cases first, by the costs recorded when they last ran, and report
their critical path (issue 33)."""
import json
import math

import pytest

from trhbench.run import costs, runner
from trhbench.run.execution import critical_path, describe_critical_path
from trhbench.run.runner import Case


@pytest.fixture
def cache(monkeypatch, tmp_path):
    monkeypatch.setenv("TRHBENCH_CACHE", str(tmp_path))
    return tmp_path


def test_estimates_are_the_recorded_cost_else_the_backends_median_else_first(cache):
    a, b, c, d = Case("a.toml", "x"), Case("b.toml", "x"), Case("c.toml", "x"), Case("a.toml", "y")
    costs.record([(a, {"process_s": 1.0}), (b, {"process_s": 5.0}), (Case("e.toml", "x"), {"process_s": 2.0}),
                  (d, {"status": "failed"})])  # a record without a process time leaves no cost
    assert costs.estimates([a, b, c, d]) == [1.0, 5.0, 2.0, math.inf]
    assert costs.estimates([Case("a.toml", "x", quick=True)]) == [math.inf]  # quick runs are costed apart


def test_the_longest_recorded_case_starts_first(cache, monkeypatch):
    cases = [Case("a.toml", "x"), Case("b.toml", "x"), Case("c.toml", "y"), Case("d.toml", "x")]
    costs.record([(cases[0], {"process_s": 1.0}), (cases[1], {"process_s": 5.0}), (cases[3], {"process_s": 3.0})])
    started = []
    monkeypatch.setattr(runner, "_run_safely", lambda case, live: started.append(case.scenario) or {"status": "ok"})
    assert sorted(i for i, _ in runner.iter_cases(cases, workers=1, batch=1)) == [0, 1, 2, 3]
    assert started == ["c.toml", "b.toml", "d.toml", "a.toml"]  # y never ran here: it goes first


def test_batches_are_ordered_by_their_summed_cost():
    assert costs.longest_first([[0, 1], [2], [3, 4]], [1.0, 1.0, 5.0, 2.0, 2.5]) == [[2], [3, 4], [0, 1]]


def test_an_unreadable_cost_file_is_an_empty_cache(cache):
    costs.path().parent.mkdir(parents=True, exist_ok=True)
    costs.path().write_text("{not json")
    assert costs.load() == {}
    costs.record([(Case("a.toml", "x"), {"process_s": 2.0})])  # and the next run rewrites it
    assert list(json.loads(costs.path().read_text()).values()) == [2.0]


def test_the_critical_path_is_the_slowest_cases_share_of_the_wall():
    records = [{"scenario": "s-v1", "backend": "x", "process_s": 6.0}, {"scenario": "t-v1", "backend": "y", "process_s": 2.0},
               None, {"scenario": "u-v1", "backend": "z"}]
    path = critical_path(records, wall_s=8.0, workers=2)
    assert path == {"wall_s": 8.0, "slowest_case": "s-v1 x x", "slowest_s": 6.0, "slowest_share": 0.75, "busy": 0.5}
    assert "75% of it" in describe_critical_path(path) and "busy 50%" in describe_critical_path(path)
    assert critical_path([None], 1.0, 1) is None


def test_a_run_is_estimated_from_its_recorded_costs(cache):
    from trhbench.run.execution import estimated_duration

    cases = [Case("a.toml", "x"), Case("b.toml", "x"), Case("c.toml", "y")]
    assert estimated_duration(costs.estimates(cases), workers=2) is None  # nothing ran here yet
    costs.record([(cases[0], {"process_s": 30.0}), (cases[1], {"process_s": 50.0})])
    line = estimated_duration(costs.estimates(cases), workers=2)
    assert line.startswith("estimated 50 s for 3 case(s)") and "1 case(s) never ran here" in line  # the longest bounds it
    assert estimated_duration(costs.estimates(cases[:2]), workers=1).startswith("estimated 80 s")


def test_the_eta_scales_the_recorded_costs_left_by_the_pace_so_far(monkeypatch):
    import io

    from trhbench.run import execution

    now = [0.0]
    monkeypatch.setattr(execution.time, "monotonic", lambda: now[0])
    bar = execution.Progress(3, stream=io.StringIO(), expected_s=60.0)  # three cases costing 5, 25 and 30 s
    now[0] = 10.0  # the first case finishes at 10 s
    bar.update({"status": "ok", "scenario": "a-v1", "backend": "x", "settings": {}}, expected_s=5.0)
    # 10 s for a case recorded at 5 s: twice as slow, so the 55 s left take 110 s
    assert bar.eta() == "110 s"
    throughput = execution.Progress(3, stream=io.StringIO())  # no recorded costs: cases per second
    assert throughput.expected_left is None
