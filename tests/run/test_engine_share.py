"""The engine/adapter time split (`engine_share`) and output intervals shorter than a backend's step.

One short run per installed backend (quick settings, 1 ms outputs for 2 ms) serves both checks.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from trhbench import spec
from trhbench.backends import registry
from trhbench.backends.base import EngineClock, fit_step
from trhbench.metrics.registry import METRICS, TIMING, Context, markdown
from trhbench.run.simulate import Session
from trhbench.spec import output_times

ROOT = Path(__file__).resolve().parents[2]
INTERVAL_S, DURATION_S = 1e-3, 2e-3  # shorter than mujoco_rod's quick dt (4 ms) and most backends' steps


def _fast_scenario() -> spec.Scenario:
    """fold_inflation cut to DURATION_S with an output every INTERVAL_S."""
    sc = spec.load("fold_inflation")
    sim = dataclasses.replace(sc.simulation, duration=DURATION_S, output_interval=INTERVAL_S)
    return dataclasses.replace(sc, simulation=sim)


@pytest.fixture(scope="module", params=sorted(registry.BUILTIN))
def run(request):
    """(backend name, its Session after stepping through every output time, engine time per output)."""
    name = request.param
    if registry.missing(name):
        pytest.skip(f"{name} not installed: {registry.missing(name)}")
    scenario = _fast_scenario()
    with Session(scenario, name, quick=True) as session:
        at = []
        for t in output_times(scenario):
            session.step_to(float(t))
            at.append((float(t), session.backend.steps, session.backend.step_s))
    return name, session, at


def test_every_backend_has_an_engine_share(run):
    name, session, _ = run
    trace = session.trace
    share = METRICS["engine_share"].compute(Context(session.scenario, trace.frames, trace.timing(), None))
    assert 0 < share <= 1, f"{name}: engine_s {trace.engine_s:.3g} s of wall {trace.wall_s:.3g} s"
    assert trace.to_dict()["engine_s"] == trace.engine_s


def test_output_interval_shorter_than_the_step(run):
    name, session, at = run
    times = [f["t_s"] for f in session.trace.frames]
    assert times == [0.0, *(t for t, _, _ in at)], name
    for t, steps, step_s in at:  # a time-stepping backend's own clock lands on every output time
        if step_s is not None:
            assert steps * step_s == pytest.approx(t, rel=1e-9, abs=1e-12), f"{name} at t = {t:g} s"


def test_fit_step_keeps_dividing_steps_and_shortens_the_rest():
    assert fit_step(1e-3, 1e-2) == 1e-3  # unchanged to the bit: results stay identical
    assert fit_step(2e-3, 1e-3) == 1e-3
    assert fit_step(4e-3, 1e-2) == pytest.approx(1e-2 / 3)
    assert fit_step(3e-5, 1e-2) == pytest.approx(1e-2 / 334)


def test_engine_clock_counts_inside_and_takes_callbacks_back_out():
    clock = EngineClock()
    with clock:
        with clock.outside():
            sum(range(100_000))
    assert abs(clock.s) < 1e-3  # the callback's time cancels what the enclosing call counted


def test_engine_share_is_a_registered_table_metric_in_the_docs():
    m = METRICS["engine_share"]
    assert (m.kind, m.unit, m.better, m.label) == (TIMING, "1", "higher", "engine share")
    assert "engine_s" in METRICS
    assert markdown() == (ROOT / "docs" / "metrics.md").read_text(encoding="utf-8"), \
        "docs/metrics.md is stale: run python -m trhbench.metrics"
