"""Dynamic reference (trhbench.reference.dynamics) against closed-form values computed here independently."""
from __future__ import annotations

import math

import numpy as np
import pytest
from trhbench import physics
from trhbench.testing.scenarios import make, moment_scenario

from trhbench import spec
from trhbench.physics.torque import ModelRangeError
from trhbench.reference import dynamics, model

VACUUM = 'medium = "air"\ndrag_coefficient = 0\nadded_mass_coefficient = 0'
BETA1_L = 1.8751040687  # first root of cos(x) cosh(x) = -1 (cantilever first mode)
N_TEST = 8  # resolution of the small-amplitude tests (converged to ~1e-6 deg, see the benchmark)


def omega1_closed_form(finger) -> float:
    """First cantilever bending frequency of Euler–Bernoulli theory [rad/s]."""
    return BETA1_L**2 * math.sqrt(finger.bending_stiffness / (finger.mass_per_length * finger.length**4))


def free_mode1(scenario, tip_angle, periods, per_period=400, n=N_TEST):
    """Release the first linear mode with the given tip-angle amplitude [rad]; sampled solution."""
    ref = dynamics.DynamicReference(scenario, n, 1e-10)
    omega, shapes = ref.linear_modes(1)
    t = np.linspace(0.0, periods * 2 * np.pi / omega[0], int(periods * per_period) + 1)
    return ref.solve(t, y0=ref.state_vector(tip_angle * shapes[0]))


def zero_crossings(t, x):
    """Times [s] where x changes sign, linearly interpolated."""
    i = np.nonzero(np.sign(x[:-1]) * np.sign(x[1:]) < 0)[0]
    return t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])


def peaks(t, x):
    """Extrema of x (parabola through each sampled extremum): values."""
    i = np.nonzero((np.abs(x[1:-1]) >= np.abs(x[:-2])) & (np.abs(x[1:-1]) > np.abs(x[2:])))[0] + 1
    a, b, c = x[i - 1], x[i], x[i + 1]
    return b - 0.125 * (c - a) ** 2 / (a - 2 * b + c)


def measured_omega(sol) -> float:
    """Angular frequency [rad/s] from the mean spacing of tip-angle zero crossings."""
    z = zero_crossings(sol.t_s, sol.tip_angle_rad)
    return np.pi / np.mean(np.diff(z))


def test_first_mode_frequency_in_vacuum():
    sc = moment_scenario(moment="0 mN*m", env=VACUUM, zeta=0.0)
    expected = omega1_closed_form(sc.finger)
    omega, _ = dynamics.DynamicReference(sc, N_TEST).linear_modes(1)
    assert omega[0] == pytest.approx(expected, rel=1e-4)
    assert measured_omega(free_mode1(sc, 1e-3, 4)) == pytest.approx(expected, rel=1e-4)  # issue: 0.1 %


def test_added_mass_lowers_the_frequency_by_the_mass_ratio():
    water = moment_scenario(moment="0 mN*m", env='medium = "fresh_water"\ndrag_coefficient = 0', zeta=0.0)
    vacuum = moment_scenario(moment="0 mN*m", env=VACUUM, zeta=0.0)
    ratio = (1 + physics.added_mass_per_length(water) / water.finger.mass_per_length) ** -0.5
    measured = measured_omega(free_mode1(water, 1e-3, 3)) / measured_omega(free_mode1(vacuum, 1e-3, 3))
    assert measured == pytest.approx(ratio, rel=1e-4)


def test_kelvin_voigt_logarithmic_decrement():
    sc = moment_scenario(moment="0 mN*m", env=VACUUM, zeta=0.05)
    zeta = sc.finger.bending_viscosity * omega1_closed_form(sc.finger) / (2 * sc.finger.bending_stiffness)
    sol = free_mode1(sc, 1e-3, 4)
    p = np.abs(peaks(sol.t_s, sol.tip_angle_rad))
    decrement = 2 * np.mean(np.log(p[:-1] / p[1:]))  # successive extrema are half a period apart
    assert decrement == pytest.approx(2 * np.pi * zeta / math.sqrt(1 - zeta**2), rel=1e-4)


def galerkin_drag_beta(scenario) -> float:
    """beta [1/m] of x'' + w^2 x + beta |x'| x' = 0 for the tip deflection of the first mode."""
    f, env = scenario.finger, scenario.environment
    s = np.linspace(0.0, f.length, 20001)
    b = BETA1_L / f.length
    sigma = (np.cosh(BETA1_L) + np.cos(BETA1_L)) / (np.sinh(BETA1_L) + np.sin(BETA1_L))
    phi = np.cosh(b * s) - np.cos(b * s) - sigma * (np.sinh(b * s) - np.sin(b * s))
    phi /= phi[-1]
    inertia = (f.mass_per_length + physics.added_mass_per_length(scenario)) * np.trapezoid(phi**2, s)
    return 0.5 * env.drag_coefficient * env.fluid_density * f.width * np.trapezoid(np.abs(phi) ** 3, s) / inertia


def test_quadratic_drag_decay_follows_the_one_mode_law():
    sc = moment_scenario(moment="0 mN*m", env='medium = "sea_water"', zeta=0.0)
    sol = free_mode1(sc, 0.03, 4, per_period=200)
    amplitude = np.abs(peaks(sol.t_s, sol.tip_z_m))
    slope = np.polyfit(np.arange(len(amplitude)) / 2, 1 / amplitude, 1)[0]  # per full cycle
    # the one-mode estimate neglects drag-driven higher modes and the slow decay within a cycle:
    # measured 2e-4 off at this amplitude (docs/dynamic-reference.md), so 0.2 % is its accuracy bound here
    assert slope == pytest.approx(8 / 3 * galerkin_drag_beta(sc), rel=2e-3)


STATIC = """
[finger]
damping_ratio = 1.0
[actuator]
model = "flexor"
pressure = { times = [0.0, 0.3, 3.0], values = ["0 kPa", "50 kPa", "50 kPa"] }
"""


def test_slow_critically_damped_inflation_settles_on_the_elastica():
    # the flexor's moment grows as the finger curls (eq 4), which softens the last approach: hold long
    sc = make(STATIC, duration="3.0 s", interval="0.1 s")
    sol = dynamics.DynamicReference(sc, 12).solve(np.linspace(0.0, 3.0, 31))
    shape, final = model.equilibrium(sc, 3.0), sol.at(3.0, n_points=len(model.equilibrium(sc, 0.0).s))
    assert final["tip_angle_rad"] == pytest.approx(shape.tip_angle, abs=1e-8)
    assert final["x_m"] == pytest.approx(shape.x, abs=1e-8)
    assert final["z_m"] == pytest.approx(shape.z, abs=1e-8)


def test_energy_balance_with_gravity_drag_and_damping():
    sc = moment_scenario(moment="5 mN*m", gravity="[0, 0, -9.81]", env='medium = "sea_water"', zeta=0.2)
    sol = dynamics.DynamicReference(sc, 10, 1e-10).solve(np.linspace(0.0, 0.4, 41))
    for t, theta in zip(sol.t_s[::10], sol.tip_angle_rad[::10]):
        e = sol.energy(t)
        assert e["actuator_work"] == pytest.approx(5e-3 * theta, rel=1e-7, abs=1e-12)
        stored = e["kinetic"] + e["elastic"] + e["potential"] + e["damping"] + e["drag"]
        assert stored == pytest.approx(e["actuator_work"], rel=1e-6, abs=1e-12)
    assert e["drag"] > 0.01 * e["actuator_work"] and e["damping"] > 0.01 * e["actuator_work"]


def test_centreline_output_is_consistent():
    sc = moment_scenario(moment="5 mN*m", env=VACUUM)
    sol = dynamics.DynamicReference(sc, N_TEST).solve([0.0, 0.05, 0.1])
    start, mid = sol.at(0.0), sol.at(0.05)
    assert start["z_m"] == pytest.approx(0.0, abs=1e-15) and start["x_m"][-1] == pytest.approx(sc.finger.length)
    assert mid["tip_angle_rad"] == pytest.approx(sol.tip_angle_rad[1], rel=1e-12)
    assert mid["z_m"][-1] == pytest.approx(sol.tip_z_m[1], rel=1e-12)
    steps = np.hypot(np.diff(mid["x_m"]), np.diff(mid["z_m"]))
    assert np.sum(steps) == pytest.approx(sc.finger.length, rel=1e-4)  # inextensible (chord sum)


def test_obstacles_are_refused_with_a_reason():
    with pytest.raises(ModelRangeError, match="contact in time is not resolved"):
        dynamics.DynamicReference(spec.load("grasp_cube"))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["fold_inflation", "underwater_drag"])
def test_shipped_scenarios_converge_below_a_tenth_of_a_degree(name):
    sc = spec.load(name)
    t = np.arange(0.0, sc.simulation.duration + 1e-9, sc.simulation.output_interval)
    sol = dynamics.dynamic_reference(sc, t)
    assert sol.error_deg < 0.1
    assert sol.info["wall_s"] < 60
