"""pymunk chain against independent values: unit invariance, buoyancy / added mass / drag, the
first mode's damping and the chain's own curvature. The arc, the propped cantilever and an
unshipped spec are in test_physics_contract.py."""
import functools
import math

import numpy as np
import pytest

pytest.importorskip("pymunk")

from helpers import engine_runs, first_mode_ring_down, ramped  # noqa: E402
from trhbench import physics
from trhbench.reference import model  # noqa: E402
from trhbench.testing.scenarios import moment_scenario  # noqa: E402

# the shared constant_moment template, with this file's default duration and sampling
scenario = functools.partial(moment_scenario, duration="0.4 s", interval="0.02 s")

run, tip_angles = engine_runs("pymunk")


def test_result_does_not_depend_on_the_unit_system():
    sc = scenario(moment="8 mN*m", gravity="[0, 0, -9.81]", duration="0.2 s", obstacles="""
[[obstacles]]
size = ["40 mm", "40 mm", "40 mm"]
position = ["60 mm", "0 mm", "-50 mm"]
friction = 0.3
""")
    mm = run(sc, n_links=8, dt=2e-3)
    si = run(sc, n_links=8, dt=2e-3, length_unit=1.0, mass_unit=1.0, time_unit=1.0)
    assert np.linalg.norm(mm.contact_force_n) > 0.01  # the case does touch the cube
    assert si.tip_angle_rad == pytest.approx(mm.tip_angle_rad, rel=1e-6)
    np.testing.assert_allclose(si.contact_force_n, mm.contact_force_n, rtol=1e-5, atol=1e-9)


def test_buoyancy_cancels_weight_in_a_fluid_as_dense_as_the_finger():
    neutral = 'medium = "custom"\nfluid_density = "1150 kg/m^3"\nfluid_viscosity = "1e-3 Pa*s"'
    float_ = run(scenario(moment="0 N*m", gravity="[0, 0, -9.81]", env=neutral, duration="0.1 s"))
    sag = run(scenario(moment="0 N*m", gravity="[0, 0, -9.81]", duration="0.1 s"))
    assert abs(float_.z_m[-1]) < 1e-9
    assert sag.z_m[-1] < -1e-3


def test_added_mass_slows_the_motion_by_the_mass_ratio():
    """Without damping or drag, water's added mass m_a stretches time by sqrt((mu + m_a) / mu):
    the bend at the end of a ramp over T in water is the air bend at the end of a ramp over
    T sqrt(mu / (mu + m_a))."""
    water = 'medium = "fresh_water"\ndrag_coefficient = 0.0'
    sc_w = ramped(water, 0.02)
    mu = sc_w.finger.mass_per_length
    ratio = math.sqrt(mu / (mu + physics.added_mass_per_length(sc_w)))
    in_water = run(sc_w, n_links=10, dt=2e-4).tip_angle_rad
    in_air = run(ramped("", 0.02 * ratio), n_links=10, dt=2e-4).tip_angle_rad
    assert in_water == pytest.approx(in_air, rel=0.04)  # the links' rotary inertia does not scale
    assert in_water < 0.85 * run(ramped("", 0.02), n_links=10, dt=2e-4).tip_angle_rad


def test_drag_takes_energy_out_of_the_swing():
    env = 'medium = "fresh_water"'
    no_drag = 'medium = "fresh_water"\ndrag_coefficient = 0.0'
    kw = dict(moment="20 mN*m", zeta=0.0, duration="0.5 s", interval="0.01 s")
    peak = {}
    for name, e in (("drag", env), ("none", no_drag)):
        angles = tip_angles(scenario(env=e, **kw), np.arange(1, 51) * 0.01, n_links=8, dt=2e-4)
        peak[name] = max(angles[1:])
    assert peak["drag"] < 0.97 * peak["none"]


def test_a_step_too_large_for_undamped_joints_is_refused():
    with pytest.raises(ValueError, match="unstable"):
        run(scenario(zeta=0.0), n_links=20, dt=2e-3)


def test_gravity_out_of_the_plane_is_unsupported():
    from trhbench.backends.base import Unsupported

    with pytest.raises(Unsupported, match="out of the x–z plane"):
        run(scenario(gravity="[0, -9.81, 0]"))


def test_kelvin_voigt_gives_the_first_mode_its_damping_ratio_and_period():
    """A small moment step rings on the first cantilever mode: successive overshoots shrink by
    exp(-2 pi zeta / sqrt(1 - zeta^2)), zeta = finger.damping_ratio, period 2 pi / omega_d."""
    sc = scenario(moment="1 mN*m", zeta=0.2, duration="0.002 s", interval="0.002 s")
    times = np.arange(1, 226) * 0.002
    theta = tip_angles(sc, times, n_links=10, dt=5e-4)
    (decay, decay_expected), (period, period_expected) = first_mode_ring_down(times, theta, sc, 1e-3)
    assert decay == pytest.approx(decay_expected, rel=0.05)
    assert period == pytest.approx(period_expected, rel=0.03)


def test_reported_curvature_is_the_joint_angle_over_the_spring_length():
    sc = scenario()
    obs = run(sc, n_links=10)
    np.testing.assert_allclose(obs.curvature_1pm, 5e-3 / sc.finger.bending_stiffness, rtol=2e-3)
    np.testing.assert_allclose(obs.curvature_s_m, (np.arange(10) + 0.5) * 0.01)


KNIFE_EDGE = """
[finger]
length = "80 mm"
thickness = "{h} mm"
damping_ratio = 1.0
[actuator]
model = "constant_moment"
moment = {{ times = [0.0, 0.3, 1.0], values = ["0 N*m", "{M} N*m", "{M} N*m"] }}
[environment]
gravity = [0, 0, 0]
[[obstacles]]
size = ["2 mm", "40 mm", "10 mm"]
position = ["77 mm", "0 mm", "{z} mm"]
friction = {mu}
"""


@pytest.mark.parametrize("h_mm, mu", [(5, 0.0), (5, 0.3), (10, 0.3)])
def test_knife_edge_prop_carries_the_reaction_less_the_friction_couple(h_mm, mu):
    """A 2 mm wide box whose top is 1 um under the straight finger props it at its far edge a = 78 mm.

    Loading bends the finger, so its bottom face slides toward the clamp over the edge: the friction
    T = mu N on the finger points along +x at h / 2 under the centreline, a couple h T / 2 against M.
    Small deflection: N = 3 (M - h T / 2) / (2 a), i.e. N = 3 M / (2 a) / (1 + 3 mu h / (4 a)).
    """
    from trhbench.testing.scenarios import make

    length, a, h = 0.08, 0.078, h_mm * 1e-3
    probe = make(f'[finger]\nthickness = "{h_mm} mm"\n[actuator]\nmodel = "constant_moment"\nmoment = "0 N*m"\n')
    moment = 2 * probe.finger.bending_stiffness * 0.002 / length**2  # a free tip would sink 2 mm
    body = KNIFE_EDGE.format(h=h_mm, M=moment, z=-h_mm / 2 - 0.001 - 5, mu=mu)
    force = run(make(body, duration="1.0 s", interval="0.1 s")).contact_force_n
    normal = 1.5 * moment / a / (1 + 0.75 * mu * h / a)
    assert -force[2] == pytest.approx(normal, rel=0.01)
    slope = 2 * 0.002 / length  # bound on the tilt of the contact normal at the edge [rad]
    assert abs(force[0] / force[2] - mu) <= slope + 1e-3  # sliding: on the cone, tilted with the finger
