"""`trhbench.studies.calibrate`: recovers known parameters from a noisy synthetic target within its
confidence intervals, flags a parameter the target cannot determine, refuses bad input clearly."""
from __future__ import annotations

import tomllib

import numpy as np
import pytest

from trhbench import spec
from trhbench.cli import main
from trhbench.metrics.core import tip_angle_series
from trhbench.run.simulate import simulate
from trhbench.studies import calibrate as cal

E, CD, CA = "finger.youngs_modulus", "environment.drag_coefficient", "environment.added_mass_coefficient"
NOISE_DEG = 0.5  # measurement noise added to the synthetic target [deg]


def synthetic(backend: str, names, truth, times=None, seed=0):
    """A target made by `backend` at the true values, with Gaussian noise of NOISE_DEG."""
    data, source = cal.load_raw("underwater_release")
    trace = simulate(cal.scenario_at(data, source, names, truth), backend, times=times)
    angle = np.array(tip_angle_series(trace.frames))
    noisy = angle + np.random.default_rng(seed).normal(0.0, NOISE_DEG, angle.size)
    return data, source, cal.Target(trace.t_s, noisy, None, f"synthetic {backend}")


def problem(backend, names, bounds, target, data, source, **kw):
    params = [cal.parse_parameter(n, lo, hi, data, source) for n, (lo, hi) in zip(names, bounds)]
    return cal.Problem(data, source, backend, params, target, **kw)


# A 95 % interval misses the truth for 1 noise draw in 20 by construction: seed 0 is such a draw
# (C_D 1.5914, interval [1.5835, 1.5994] against 1.6; seeds 1-5 all cover), so these seeds are fixed.
@pytest.mark.parametrize("seed", [1, 2])
def test_recovers_synthetic_parameters_within_their_intervals(seed):
    truth = [2.4e6, 1.6]  # away from the scenario's defaults (3 MPa, 1.2), where the fit starts
    data, source, target = synthetic("mujoco_chain", [E, CD], truth, seed=seed)
    result = cal.calibrate(problem("mujoco_chain", [E, CD], [(1e6, 1e7), (0.1, 10.0)], target, data, source))
    for row, true in zip(result.parameters, truth):
        assert row["identifiable"], row
        assert row["ci_low"] <= true <= row["ci_high"], row
    assert result.residual_rms["tip_angle_deg"] == pytest.approx(NOISE_DEG, rel=0.3)  # the fit leaves the noise
    assert result.simulations > 0 and result.wall_s > 0


def static_problem(tmp_path=None):
    """E and added mass of the quasi-static engine against a static curve: added mass cannot show."""
    times = np.linspace(0.05, 0.4, 8)  # load points along the pressure ramp
    data, source, target = synthetic("analytic", [E], [2.4e6], times=times, seed=1)
    return problem("analytic", [E, CA], [(1e6, 1e7), (0.1, 5.0)], target, data, source,
                   cache_path=None if tmp_path is None else tmp_path / "evaluations.json")


def test_flags_a_parameter_the_target_does_not_determine(tmp_path):
    result = cal.calibrate(static_problem(tmp_path))
    by_name = {row["name"]: row for row in result.parameters}
    assert by_name[E]["identifiable"]
    assert not by_name[CA]["identifiable"] and "does not depend" in by_name[CA]["why"]
    assert any("NOT IDENTIFIABLE" in line for line in cal.summary_lines(result))
    again = cal.calibrate(static_problem(tmp_path))  # resumed from the evaluations file
    assert again.simulations == 0 and again.parameters[0]["value"] == result.parameters[0]["value"]


def test_isolated_processes_give_the_in_process_series():
    data, source, target = synthetic("mujoco_chain", [E], [3e6], times=np.linspace(0.1, 1.0, 10))
    values = [np.array([2.5e6]), np.array([3.5e6])]
    inline = cal.Evaluator(problem("mujoco_chain", [E], [(1e6, 1e7)], target, data, source)).series(values)
    spawned = cal.Evaluator(problem("mujoco_chain", [E], [(1e6, 1e7)], target, data, source, workers=2)).series(values)
    for a, b in zip(inline, spawned):
        np.testing.assert_allclose(a["tip_angle_deg"], b["tip_angle_deg"], atol=1e-9)


def test_bounds_outside_the_schema_and_unknown_names_are_refused():
    data, source = cal.load_raw("underwater_release")
    with pytest.raises(cal.CalibrationError, match="refused by the schema"):
        cal.parse_parameter(E, 1.0, 1e7, data, source)  # the schema checks E within [1e3, 1e12] Pa
    with pytest.raises(cal.CalibrationError, match="expected one of"):
        cal.parse_parameter("finger.colour", 0.0, 1.0, data, source)
    with pytest.raises(cal.CalibrationError, match="lower < upper"):
        cal.parse_parameter(CD, 2.0, 1.0, data, source)


@pytest.mark.parametrize("path", spec.shipped(), ids=lambda p: p.stem)
def test_scenario_files_written_for_the_workers_read_back_unchanged(path):
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    again = spec.from_dict(tomllib.loads(spec.dump_toml(data)))
    assert again.spec_hash == spec.load(path).spec_hash


def test_command_line_errors_are_one_line(capsys):
    assert main(["calibrate", "underwater_release", "--backend", "mujoco_chain", "--param", "finger.youngs_modulus=1:2"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "refused by the schema" in err
    assert main(["calibrate", "underwater_release", "--backend", "mujoco_chain", "--param", "finger.nothing=1:2"]) == 2


def test_a_backend_without_contact_force_is_never_fitted_as_zero_force():
    """Frames without a contact force (a backend that reports none, as pybullet_fem): the sampled
    series keeps None, as the run's records do, and a fit of the force is refused, not fitted to zeros."""
    data, source = cal.load_raw("grasp_cube")
    target = cal.Target(np.array([0.5, 1.0]), np.array([10.0, 20.0]), np.array([0.01, 0.02]), "target")
    p = problem("lagrangian", [E], [(1e6, 5e6)], target, data, source, use_force=True)
    frames = [{"t_s": t, "tip_angle_rad": 0.1 * t, "contact_force_n": None, "s_m": [0, 0.1], "x_m": [0, 0.1],
               "z_m": [0, 0]} for t in (0.0, 0.5, 1.0)]
    sampled = cal.Evaluator(p)._sample(frames, [3e6], 1)
    assert sampled["contact_force_n"] is None
    assert cal._evaluation_problem("[3000000.0]", sampled, 2) is None  # the cache keeps it as it is
    with pytest.raises(cal.CalibrationError, match="reports no contact force"):
        cal.Residuals(p, None).of_series(sampled)
