"""The metric registry and the time-series measures, against closed-form responses."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from trhbench.metrics import registry, series

DOC = Path(__file__).resolve().parent.parent / "docs" / "metrics.md"


def first_order(t, final=90.0, tau=0.1):
    """theta_f (1 - exp(-t / tau)): rise time tau ln 9, 2 % settling time tau ln 50."""
    return final * (1 - np.exp(-t / tau))


def second_order(t, final=90.0, zeta=0.2, omega=20.0):
    """Underdamped step response: peak at pi / omega_d, overshoot exp(-pi zeta / sqrt(1 - zeta^2))."""
    wd = omega * math.sqrt(1 - zeta**2)
    return final * (1 - np.exp(-zeta * omega * t) * (np.cos(wd * t) + zeta * omega / wd * np.sin(wd * t)))


T = np.linspace(0.0, 3.0, 30001)


def test_rise_and_settling_time_of_a_first_order_response():
    theta = first_order(T)
    assert series.rise_time(T, theta) == pytest.approx(0.1 * math.log(9), rel=1e-3)
    # the band is around the curve's own final value, 90 (1 - e^-30): the same to 1e-12
    assert series.settling_time(T, theta) == pytest.approx(0.1 * math.log(50), abs=2 * T[1])


def test_peak_of_an_underdamped_response():
    zeta, omega, final = 0.2, 20.0, 90.0
    theta = second_order(T, final, zeta, omega)
    t_peak, value = series.peak(T, theta)
    assert t_peak == pytest.approx(math.pi / (omega * math.sqrt(1 - zeta**2)), abs=T[1])
    assert value == pytest.approx(final * (1 + math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))), rel=1e-6)


def test_errors_between_two_known_responses():
    ref, slow = second_order(T, zeta=0.2, omega=20.0), second_order(T, zeta=0.2, omega=10.0)
    wd = lambda w: w * math.sqrt(1 - 0.04)
    assert series.peak_time_error_s(T, slow, ref) == pytest.approx(math.pi / wd(10) - math.pi / wd(20), abs=2 * T[1])
    assert series.peak_error_deg(T, slow, ref) == pytest.approx(0.0, abs=1e-4)  # same overshoot ratio
    offset = ref + 1.5
    assert series.max_deviation_deg(T, offset, ref) == pytest.approx(1.5)
    assert series.rms_error_pct(T, offset, ref) == pytest.approx(100 * 1.5 / np.max(np.abs(ref)))


def test_no_overshoot_means_no_peak_metrics():
    theta = first_order(T)
    assert series.peak(T, theta) is None
    assert series.peak_error_deg(T, theta + 1, theta) is None


def test_release_has_a_settling_time_but_no_rise_time():
    theta = 90 * np.exp(-2 * T) * np.cos(30 * T)
    assert series.rise_time(T, theta) is None
    assert 0 < series.settling_time(T, theta) < 2.5


def test_registry_declares_every_metric_once_with_unit_kind_and_format():
    for m in registry.METRICS.values():
        assert m.unit and m.kind in (registry.FINAL, registry.SERIES, registry.TIMING)
        assert m.better in (None, "lower", "higher", "zero")
        assert m.description
    assert len(set(registry.METRIC_NAMES)) == len(registry.METRICS)


def test_metrics_doc_is_generated_from_the_registry():
    assert DOC.read_text(encoding="utf-8") == registry.markdown(), "run: python -m trhbench.metrics"
