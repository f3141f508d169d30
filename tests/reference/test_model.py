"""The analytic reference against closed forms and published values, never against itself."""
import math

import numpy as np
import pytest

from trhbench import physics
from trhbench.physics import actuation
from trhbench.physics import torque
from trhbench.physics.torque import ModelRangeError
from trhbench.reference import model
from trhbench.testing.scenarios import make

NO_GRAVITY = "[environment]\ngravity = [0, 0, 0]\n"


def constant_moment(m="20 mN*m", extra=NO_GRAVITY):
    return make(f"[actuator]\nmodel = 'constant_moment'\nmoment = '{m}'\n" + extra)


def test_uniform_moment_bends_a_circular_arc():
    s = constant_moment()
    kappa = 0.02 / s.finger.bending_stiffness
    sh = model.equilibrium(s, 0.5)
    theta = kappa * s.finger.length
    assert sh.tip_angle == pytest.approx(theta, rel=1e-9)
    assert sh.x[-1] == pytest.approx(math.sin(theta) / kappa, rel=1e-7)
    assert sh.z[-1] == pytest.approx(-(1 - math.cos(theta)) / kappa, rel=1e-7)
    assert np.allclose(sh.curvature, kappa, rtol=1e-7)


def test_small_gravity_sag_matches_euler_bernoulli():
    s = make("[actuator]\nmodel = 'constant_moment'\nmoment = 0\n[environment]\ngravity = [0, 0, -0.05]\n")
    f = s.finger
    w = (f.density - 1.204) * f.area * 0.05  # weight less the air's buoyancy
    expected = w * f.length**4 / (8 * f.bending_stiffness)
    assert -model.equilibrium(s, 0.5).z[-1] == pytest.approx(expected, rel=1e-3)


def test_large_tip_load_matches_bisshopp_drucker():
    # Bisshopp & Drucker (1945): P L^2 / EI = 1 gives tip deflections 0.30172 L down and 0.05643 L back.
    s = constant_moment("0 N*m")
    f = s.finger
    el = model.Elastica(s, 0.5, tip_force=(0.0, -f.bending_stiffness / f.length**2))
    sh = el.shape(el.solve())
    assert -sh.z[-1] / f.length == pytest.approx(0.30172, abs=2e-5)
    assert 1 - sh.x[-1] / f.length == pytest.approx(0.05643, abs=2e-5)


def test_small_deflection_tip_contact_force_matches_beam_theory():
    # Cantilever under end moment M resting on a frictionless support d below the clamp line:
    # P = 3 EI / L^3 (M L^2 / (2 EI) - d) for small deflections (superposed moment and tip load).
    m, d = 1e-3, 2e-3
    s = constant_moment(f"{m} N*m", NO_GRAVITY + "[[obstacles]]\nsize = [0.04, 0.04, 0.04]\n"
                        f"position = [0.1, 0, {-(d + 0.003) - 0.02}]\n")
    f = s.finger
    expected = 3 * f.bending_stiffness / f.length**3 * (m * f.length**2 / (2 * f.bending_stiffness) - d)
    sh = model.equilibrium(s, 0.5)
    assert sh.contact.startswith("tip on top face")
    assert sh.contact_force[2] == pytest.approx(-expected, rel=0.02)  # finger pushes the obstacle down


def test_uniform_moment_root_is_the_fixed_point_of_the_flexor():
    s = make("[actuator]\npressure = '30 kPa'\n" + NO_GRAVITY)
    theta = model.uniform_moment_tip_angle(s, 0.5)
    act, f = actuation.Actuation(s), s.finger
    assert theta == pytest.approx(f.length * act.moment(0.5, theta) / f.bending_stiffness, rel=1e-10)
    assert model.equilibrium(s, 0.5).tip_angle == pytest.approx(theta, rel=1e-7)


def test_flexor_half_width_tends_to_half_a_segment_when_fully_curled():
    # eq 4: (r + n w / (2 pi - theta)) sin((2 pi - theta) / 2n) -> w / 2 as theta -> 2 pi
    assert torque.flexor_half_width(2 * np.pi - 1e-7, 10, 6e-3, 6e-3) == pytest.approx(3e-3, rel=1e-6)


def test_extensor_at_zero_deflection_is_pi_r3_p_and_guards_its_pole():
    assert torque.extensor_torque(1e4, 0.0, 0.006, 0.02) == pytest.approx(math.pi * 0.006**3 * 1e4)
    with pytest.raises(ModelRangeError):
        torque.extensor_torque(1e4, torque.extensor_limit_angle(0.006, 0.02), 0.006, 0.02)


def test_textile_tubes_give_no_torque_without_pressure():
    assert torque.flexor_torque(-5e3, 4e-3, 6e-3, 0.02) == 0.0
    with pytest.raises(ModelRangeError):
        torque.flexor_torque(5e3, 7e-3, 6e-3, 0.02)


def test_hydrostatics_by_supply_type():
    sea = "[environment]\nmedium = 'sea_water'\ndepth = '5 m'\n"
    pneu = actuation.Actuation(make("[actuator]\npressure = '100 kPa'\n" + sea))
    hydr = actuation.Actuation(make("[actuator]\npressure = '100 kPa'\nsupply = 'hydraulic'\nline_fluid_density = 1025\n" + sea))
    seed = actuation.Actuation(make("[actuator]\npressure = '100 kPa'\nhydrostatics = 'seed_eq19'\n" + sea))
    assert pneu.membrane_pressure(1.0) == pytest.approx(100e3 - (1025 - 1.2) * 9.81 * 5)
    assert hydr.membrane_pressure(1.0) == pytest.approx(100e3)
    assert seed.membrane_pressure(1.0) == pytest.approx(100e3 + 1025 * 9.81 * 5)


def test_lagrangian_conserves_energy_without_dissipation():
    s = make("[finger]\ndamping_ratio = 0\n[actuator]\nmodel = 'constant_moment'\nmoment = '20 mN*m'\n"
             "[environment]\ndrag_coefficient = 0\n")
    lg = model.Lagrangian(s)
    t = np.linspace(0, 0.3, 61)
    kappa, rate = lg.simulate(t, rtol=1e-11, atol=1e-13)
    kinetic = np.array([0.5 * lg.mass(k)[0] * r**2 for k, r in zip(kappa, rate)])
    energy = kinetic + [lg.potential(k) - 0.02 * lg.L * k for k in kappa]
    assert np.ptp(energy) < 1e-8 * np.max(kinetic)
    assert np.ptp(kappa) > 10  # it really oscillated


def test_lagrangian_settles_on_the_circular_arc():
    s = constant_moment()
    kappa = model.Lagrangian(s).simulate(np.array([0.0, 2.0]))[0][-1]
    assert kappa == pytest.approx(0.02 / s.finger.bending_stiffness, rel=1e-5)


def test_lagrangian_small_oscillation_period_grows_with_added_mass():
    # constant-curvature mode: omega^2 = EI L / M(0), M(0) = (mu + c_a m_w) L^5 / 20 for a straight strip
    for medium, extra in (("air", 0.0), ("fresh_water", 1.0)):
        s = make(f"[finger]\ndamping_ratio = 0\n[actuator]\nmodel = 'constant_moment'\nmoment = '0.1 mN*m'\n"
                 f"[environment]\ngravity = [0, 0, 0]\nmedium = '{medium}'\ndrag_coefficient = 0\n")
        lg = model.Lagrangian(s)
        m_line = s.finger.mass_per_length + physics.added_mass_per_length(s)
        omega = math.sqrt(s.finger.bending_stiffness * lg.L / (m_line * lg.L**5 / 20))
        t = np.linspace(0, 2 * math.pi / omega, 401)
        kappa = lg.simulate(t)[0]
        assert np.argmax(kappa) == pytest.approx(200, abs=2)  # peak at half the period
        assert kappa[-1] == pytest.approx(0.0, abs=1e-4 * np.max(kappa))


def test_contact_force_angle_and_friction_at_hand_computed_points():
    # eq 1 at a = 0: F = pi l P r / 2; eq 3 with a = (r + r_c) / 2: beta = 30 deg; eq 8: mu F r
    assert torque.flexor_contact_force(1e4, 0.0, 0.006, 0.02) == pytest.approx(math.pi * 0.02 * 1e4 * 0.006 / 2)
    assert math.degrees(torque.flexor_contact_angle(0.006, 0.006, 0.006)) == pytest.approx(30.0)
    assert torque.friction_torque(0.3, 2.0, 0.006) == pytest.approx(0.0036)
