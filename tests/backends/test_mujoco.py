"""MuJoCo backends against independent values: the rod's convergence order, the added-mass frequency
drop, the first mode's damping ratio and the buoyancy's sag reduction. The arc, the propped
cantilever and an unshipped spec are in test_physics_contract.py."""
import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from trhbench import physics
from trhbench.reference import model  # noqa: E402
from trhbench.run.simulate import simulate  # noqa: E402
from trhbench.testing.scenarios import (  # noqa: E402
    NO_GRAVITY, box, from_toml, gravity_sag, moment, ramp, ring_down, toml_text)


def run(name: str, sc, settings=None):
    """The last frame over the scenario, and the tip z [m] at every output time after t = 0."""
    trace = simulate(sc, name, settings)
    return trace.final, np.array([f["z_m"][-1] for f in trace.frames[1:]])


ARC = toml_text("t-v1", actuator=moment("20 mN*m"), environment=NO_GRAVITY, simulation={"duration": "2 s"})


def test_rod_tip_angle_converges_under_refinement():
    sc = from_toml(ARC)
    theta = model.uniform_moment_tip_angle(sc, 2.0)
    errors = [abs(run("mujoco_rod", sc, {"n_elements": n, "dt": 4e-3})[0]["tip_angle_rad"] - theta)
              for n in (4, 8)]
    assert errors[1] < errors[0] / 3  # second order: 4x expected


def _period(zs, dt):
    """Mean period [s] from the upward zero crossings about the mean, after a 15 ms moving average
    that removes the higher modes' ripple."""
    z = np.convolve(zs - zs.mean(), np.ones(15) / 15, mode="valid")
    up = np.nonzero((z[:-1] < 0) & (z[1:] >= 0))[0]
    frac = -z[up] / (z[up + 1] - z[up])
    times = (up + frac) * dt
    return float(np.mean(np.diff(times)))




@pytest.mark.parametrize("name, settings", [("mujoco_chain", {"n_links": 6}),
                                            ("mujoco_rod", {"n_elements": 8, "dt": 1e-3})])
def test_added_mass_lowers_the_frequency(name, settings):
    """Free vibration after a released moment: omega scales by sqrt(mu / (mu + m_a)) in a dense fluid."""
    light, dense = from_toml(ring_down(0.5)), from_toml(ring_down(1000.0))
    periods = [_period(run(name, sc, settings)[1][100:], 1e-3) for sc in (light, dense)]
    mu, m_a = dense.finger.mass_per_length, physics.added_mass_per_length(dense)
    assert m_a > mu  # the term is large: a missing added mass would fail by a factor ~1.8
    assert periods[0] / periods[1] == pytest.approx(math.sqrt(mu / (mu + m_a)), rel=0.05)


@pytest.mark.parametrize("name, settings", [("mujoco_chain", {"n_links": 10}),
                                            ("mujoco_rod", {"n_elements": 10, "dt": 1e-3})])
def test_first_mode_has_the_specified_damping_ratio(name, settings):
    """Ring-down in a light fluid: log decrement of the smoothed tip signal against damping_ratio."""
    sc = from_toml(ring_down(0.5, zeta=0.1))
    zs = run(name, sc, settings)[1][100:]
    z = np.convolve(zs - zs[-200:].mean(), np.ones(9) / 9, mode="valid")
    peaks = [i for i in range(1, len(z) - 1) if z[i] > max(z[i - 1], 0) and z[i] >= z[i + 1]]
    delta = math.log(z[peaks[0]] / z[peaks[1]])
    assert delta / math.hypot(2 * math.pi, delta) == pytest.approx(0.1, rel=0.2)




@pytest.mark.parametrize("name, settings", [("mujoco_chain", {"n_links": 6}), ("mujoco_rod", {"n_elements": 8})])
def test_buoyancy_shrinks_the_static_sag(name, settings):
    """A fluid of half the finger's density halves the (small, 10x stiffer finger) gravity sag."""
    sags = [run(name, from_toml(gravity_sag(rho)), settings)[0]["z_m"][-1] for rho in (0.5, 575.0)]
    assert sags[0] < 0
    assert sags[1] / sags[0] == pytest.approx(0.5, rel=0.03)


def test_chain_water_loads_of_a_straight_chain_spinning_about_its_first_joint():
    """Straight chain, only the first joint turning at w: every point at u from that joint moves
    normally at w u, so the drag totals -k w|w| U^3 / 3 on the normal and the added mass' m_a w v_n t
    totals m_a w^2 U^2 / 2 on the tangent, U = L - l/2 the length past the joint (Gauss exact)."""
    from trhbench import physics
    from trhbench.run.simulate import Session

    with Session("underwater_drag", "mujoco_chain", {"n_links": 8}) as run:
        run.build()
        b, mj = run.backend, run.backend.mj
        w = 3.0  # [rad/s]
        b.data.qpos[:], b.data.qvel[:] = 0.0, 0.0
        b.data.qvel[0] = w
        mj.mj_forward(b.model, b.data)
        b.data.sensordata[:] = 0.0  # no acceleration: the lagged correction is zero (t.g = 0 here)
        b.fluid_loads()
        sc = b.scenario
        u = sc.finger.length - sc.finger.length / 8 / 2
        k, m_a = physics.drag_factor(sc), physics.added_mass_per_length(sc)
        # normal n = (-sin, -cos) = -z and tangent t = +x at phi = 0
        assert b.data.xfrc_applied[:, 2].sum() == pytest.approx(k * w * abs(w) * u**3 / 3, rel=1e-12)
        assert b.data.xfrc_applied[:, 0].sum() == pytest.approx(m_a * w**2 * u**2 / 2, rel=1e-12)


KNIFE = toml_text("t-v1", finger={"length": "80 mm", "thickness": "5 mm", "damping_ratio": 1.0},
                  actuator=ramp("0.5 mN*m", 0.1, 1.0), environment=NO_GRAVITY, simulation={"duration": "1 s"},
                  obstacles=[box((2, 40, 10), (72.5, 0, -7.501), friction=0.3)])


def test_rod_frictional_contact_slides_at_mu_then_holds_steady():
    """The strip's face slides over a 2 mm edge while the moment ramps (|F_x| / |F_z| = mu, plus the
    normal's tilt of at most 0.018), and the held force is the same on consecutive steps (with the
    pyramidal cone the flex's edge twist chattered at period 2 steps, +29 % / -32 %)."""
    from trhbench.run.simulate import Session

    with Session(from_toml(KNIFE), "mujoco_rod", {"n_elements": 8}) as run:
        b = run.backend
        run.step_to(0.08)
        fx, _, fz = b.contact_force()
        assert abs(fx / fz) == pytest.approx(0.3, abs=0.02)
        run.step_to(1.0)
        forces = []
        for _ in range(4):
            run.step_to(b.data.time + b.step_s)
            forces.append(b.contact_force()[2])
        assert np.ptp(forces) < 1e-3 * abs(forces[0])
