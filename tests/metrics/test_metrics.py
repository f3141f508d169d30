"""The metric registry and the time-series measures, against closed-form responses."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from trhbench.metrics import registry, series

DOC = Path(__file__).resolve().parents[2] / "docs" / "metrics.md"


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


# ----------------------------------------------------------------------------- final window (issue 28)

def _frames(t, tip_deg, force=None):
    """Frames of a straight-line centreline whose tip angle is given (tip_angle_rad set)."""
    return [{"t_s": float(ti), "tip_angle_rad": math.radians(a), "s_m": [0.0, 0.1], "x_m": [0.0, 0.1], "z_m": [0.0, 0.0],
             "contact_force_n": None if force is None else [float(force[i]), 0.0, 0.0]} for i, (ti, a) in enumerate(zip(t, tip_deg))]


def _metrics(frames, ref_data, obstacles=False):
    from trhbench import spec
    from trhbench.reference import Reference

    sc = spec.load("grasp_cube" if obstacles else "fold_inflation")
    timing = {"wall_s": 1.0, "setup_s": 0.0, "sim_time_s": 1.0, "steps": 1, "engine_s": 1.0}
    return registry.compute(sc, frames, timing, Reference(ref_data))


def test_a_release_is_scored_against_its_largest_reference_angle():
    t = np.linspace(0, 1, 101)
    ref = {"tip_angle_deg": 1.3, "dynamic": {"t_s": t.tolist(), "tip_angle_deg": (120 * np.exp(-5 * t) + 1.3).tolist(),
                                             "error_deg": 0.0}}
    m = _metrics(_frames(t, np.full_like(t, 1.0)), ref)
    assert m["tip_angle_error_deg"] == pytest.approx(-0.3)
    assert m["tip_angle_error_pct"] == pytest.approx(-100 * 0.3 / 121.3)  # not -23 % of 1.3 deg


def test_a_near_zero_reference_angle_has_no_percentage():
    t = np.linspace(0, 1, 11)
    m = _metrics(_frames(t, np.full_like(t, 0.5)), {"tip_angle_deg": 0.2})
    assert m["tip_angle_error_pct"] is None and m["tip_angle_error_deg"] == pytest.approx(0.3)


def test_a_ringing_final_window_is_not_settled():
    t = np.linspace(0, 1, 101)
    ringing = 90 + 2.0 * np.sin(2 * np.pi * 12 * t)  # +-2 deg at 12 Hz: 2.2 % of 90 deg
    m = _metrics(_frames(t, ringing), {"tip_angle_deg": 90.0})
    assert m["tip_angle_error_pct"] is None and m["tip_angle_deg"] is None
    assert m["final_tip_amplitude_deg"] == pytest.approx(2.0, rel=0.05)
    assert registry.cell({"metrics": m}, "tip_angle_error_pct").startswith("not settled (tip ±")
    still = _metrics(_frames(t, 90 + 2.0 * np.exp(-40 * t)), {"tip_angle_deg": 90.0})  # decayed before 0.9 s
    assert still["not_settled"] is None and still["tip_angle_error_pct"] == pytest.approx(0.0, abs=1e-12)


def test_a_chattering_contact_force_is_not_settled():
    t = np.linspace(0, 1, 101)
    chatter = np.where(np.arange(t.size) % 2, 0.21, 0.0)  # the contact opens and closes frame by frame
    m = _metrics(_frames(t, np.full_like(t, 110.0), chatter), {"tip_angle_deg": 110.0, "contact_force_n": 0.2}, True)
    assert "force ±0.1" in m["not_settled"]
    assert m["contact_force_error_pct"] is None and m["final_force_amplitude_n"] == pytest.approx(0.105)
    steady = _metrics(_frames(t, np.full_like(t, 110.0), np.full_like(t, 0.19)), {"tip_angle_deg": 110.0, "contact_force_n": 0.2}, True)
    assert steady["contact_force_error_pct"] == pytest.approx(-5.0)


# ----------------------------------------------------------------------------- friction creep (issue 29)

def _held(force, friction):
    """grasp_cube (load constant after 0.6 s) with the cube's friction set, and frames of `force`."""
    import dataclasses

    from trhbench import spec
    from trhbench.reference import Reference

    sc = spec.load("grasp_cube")
    sc = dataclasses.replace(sc, obstacles=[dataclasses.replace(o, friction=friction) for o in sc.obstacles])
    t = np.linspace(0, 1, 101)
    timing = {"wall_s": 1.0, "setup_s": 0.0, "sim_time_s": 1.0, "steps": 1, "engine_s": 1.0}
    return registry.compute(sc, _frames(t, np.full_like(t, 110.0), force(t)), timing,
                            Reference({"tip_angle_deg": 110.0, "contact_force_n": 0.1}))


def test_creep_is_the_force_slope_over_the_holds_second_half():
    # 0.1 N, then +2 mN/s after the load's last change (0.6 s): 2 %/s of 0.1 N; the drift over the
    # final window (0.9-1 s) is 0.1 mN, inside the 1 % settle band, so only the creep bound sees it
    m = _held(lambda t: 0.1 + 0.002 * np.clip(t - 0.6, 0, None), 0.5)
    assert m["contact_force_creep_pct_per_s"] == pytest.approx(100 * 0.002 / 0.1008, rel=1e-6)  # of the larger force, the final 0.1008 N
    assert "friction creeps +2" in m["not_settled"] and m["contact_force_error_pct"] is None
    assert registry.cell({"metrics": m}, "contact_force_n").startswith("not settled (friction creeps")


def test_a_held_force_does_not_creep_and_frictionless_drift_is_left_to_the_settle_band():
    assert _held(lambda t: np.full_like(t, 0.1), 0.5)["contact_force_creep_pct_per_s"] == pytest.approx(0.0, abs=1e-9)
    frictionless = _held(lambda t: 0.1 + 0.002 * np.clip(t - 0.6, 0, None), 0.0)
    assert frictionless["contact_force_creep_pct_per_s"] > 1 and frictionless["not_settled"] is None
