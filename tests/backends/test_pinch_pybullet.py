"""The two-finger pinch and the three-finger hand (issue 30) on pybullet_chain: each finger the single
finger's chain at its placement, the body a Bullet body, one coupled Signorini–Coulomb solve. Against
the pinch reference within measured bounds, the held or dropped verdict the reference's, the body's
force balance closed frame by frame from the records, and the hand's 120 deg symmetry."""
from __future__ import annotations

import tomllib

import numpy as np
import pytest

from trhbench import reference, spec
from trhbench.backends.base import Unsupported
from trhbench.metrics import grasp, registry
from trhbench.physics import bodies as solids
from trhbench.reference import Reference
from trhbench.run.simulate import simulate
from trhbench.testing.grasp import fingers_lift, force_balance_residual, turned_finger_mismatch
from trhbench.testing.scenarios import make

pytest.importorskip("pybullet")
pytestmark = pytest.mark.timeout(120)
BACKEND = "pybullet_chain"
SHIPPED = ("pinch_box", "pinch_sample_underwater")


def scored(scenario):
    """The trace and its registry metrics against the scenario's own reference."""
    trace = simulate(scenario, BACKEND)
    return trace, registry.compute(scenario, trace.frames, trace.timing(), Reference(reference.static(scenario)))


@pytest.fixture(scope="module")
def runs():
    return {name: scored(spec.load(name)) for name in SHIPPED}


# measured at the defaults (20 links, dt 1 ms), air / water: tip -0.079 / -0.057 %, N +0.071 / +0.072 %,
# T -2.5e-12 / -8.3e-10 % (the friction carries half the net weight, to the solve's tolerance); at 40 links,
# dt 0.5 ms (air) tip -0.020 %, N +0.02 %: the chain's second-order discretisation error
@pytest.mark.parametrize("name", SHIPPED)
def test_the_chain_holds_the_box_with_the_references_forces(runs, name):
    trace, m = runs[name]
    assert m["held"] is m["held_ref"] is True and m["drop_time_s"] is None and m["not_settled"] is None
    assert abs(m["tip_angle_error_pct"]) < 0.2
    assert abs(m["finger_normal_force_error_pct"]) < 0.2
    assert abs(m["finger_tangential_force_error_pct"]) < 1e-6
    left, right = trace.final["fingers"]
    assert left["tip_angle_rad"] == pytest.approx(right["tip_angle_rad"], rel=1e-9)  # mirrored placements
    for key in ("normal_force_n", "tangential_force_n"):  # mirror images across x = 0
        assert np.allclose(left[key], np.asarray(right[key]) * [-1, 1, 1], atol=1e-9 * np.linalg.norm(left[key]))


@pytest.mark.parametrize("name", SHIPPED)
def test_the_chain_drops_the_box_as_far_as_the_reference(runs, name):
    """The drop is the fingers' sag once the weight is on: measured +0.73 % (air) and +0.71 % (water) of
    the reference's at 20 links, +0.2 % (air) at 40 links and dt 0.5 ms."""
    trace, _ = runs[name]
    sc = spec.load(name)
    drop, ref = grasp.drop_series(trace.frames, sc)[-1], reference.static(sc)["pinch"]["drop_m"]
    assert drop == pytest.approx(ref, rel=0.02)


@pytest.mark.parametrize("name", SHIPPED)
def test_the_chain_closes_the_boxs_force_balance_frame_by_frame(runs, name):
    """(m + m_a) dv/dt = the fingers' forces + net weight (1 - support share) + drag over every output
    interval, from the frames alone. The body's only forces are the adapter's (Bullet integrates it), so
    in air to rounding (measured 1.3e-16 N); in water within 2 % of the net weight (measured 0.25 %: drag
    read at the frames' velocities, the engine's every step)."""
    trace, _ = runs[name]
    sc = spec.load(name)
    worst = force_balance_residual(trace.frames, sc)
    assert worst <= (0.02 if sc.fluid_loads_matter else 1e-12) * np.linalg.norm(solids.net_weight(sc.bodies[0], sc))


def test_the_chain_holds_the_sphere_of_hand_grasp_with_three_equal_fingers():
    """No reference: the physical checks are the hold, the fingers' 120 deg symmetry (each finger's forces
    the next one's turned by 120 deg about z), that the fingers' vertical forces carry the weight and the
    force balance. Measured: tip 43.270 deg, |N| 0.2564 N and |T| 0.0199 N per finger (mujoco_chain 43.253 deg,
    0.2565 N, 0.0219 N: the stuck friction's share depends on the contact's path), balance 1e-16 N."""
    sc = spec.load("hand_grasp")
    trace = simulate(sc, BACKEND)
    m = registry.compute(sc, trace.frames, trace.timing(), Reference(reference.static(sc)))
    assert m["held"] is True and m["held_ref"] is None and m["not_settled"] is None
    fingers = trace.final["fingers"]
    angle, force = turned_finger_mismatch(fingers)
    # each finger the next one turned by 120 deg, to rounding (measured 3e-9 in the tip angle, 1e-10 N)
    assert angle <= 1e-7 and force <= 1e-6
    up = fingers_lift(fingers)
    weight = np.linalg.norm(solids.net_weight(sc.bodies[0], sc))
    assert up == pytest.approx(weight, rel=1e-6)
    assert force_balance_residual(trace.frames, sc) <= 1e-12 * weight


def test_a_box_the_reference_drops_is_dropped():
    """pinch_box at mu = 0.4: the reference slips at 1.490 s; the box sliding out under kinetic friction has
    fallen a tenth of its size after that, before 1.7 s (measured 1.622 s; pymunk 1.623 s)."""
    text = (spec.SCENARIO_DIR / "pinch_box.toml").read_text().replace("friction = 0.5", "friction = 0.4")
    sc = spec.from_dict(tomllib.loads(text))
    ref = reference.static(sc)["pinch"]
    _, m = scored(sc)
    assert ref["held"] is m["held"] is False
    assert ref["dropped_at_s"] < m["drop_time_s"] < 1.7


ACT = "[actuator]\npressure = { times = [0, 0.2], values = ['0 kPa', '30 kPa'] }\n"


@pytest.mark.parametrize("curl", ["[1, 0, 0]", "[0.8660254037844386, 0.5, 0]"])
def test_a_placed_finger_bends_as_the_single_finger_in_its_frame(curl):
    """A finger hanging down (direction -z) and the single finger under the gravity its frame sees (+x,
    along it): one model, turned; tip angles equal to rounding, the tip where the frame puts it."""
    placed = make(ACT + f"[[fingers]]\nbase = [0, 0, 0]\ndirection = [0, 0, -1]\ncurl = {curl}\n",
                  duration="0.3 s", interval="10 ms")
    single = make(ACT + "[environment]\ngravity = [9.81, 0, 0]\n", duration="0.3 s", interval="10 ms")
    a, b = simulate(placed, BACKEND), simulate(single, BACKEND)
    got = [f["tip_angle_rad"] for f in a.frames]
    assert got[-1] > 0.3 and got == pytest.approx([f["tip_angle_rad"] for f in b.frames], rel=1e-9, abs=1e-12)
    along = np.array([float(c) for c in curl.strip("[]").split(",")])  # the local x, z of a point: world -z, x * curl
    tip = np.array([a.final["x_m"][-1], a.final["z_m"][-1]])
    assert tip == pytest.approx([-b.final["z_m"][-1] * along[0], -b.final["x_m"][-1]], abs=1e-9)


def test_the_chain_refuses_a_finger_whose_plane_gravity_crosses():
    crossing = make("[actuator]\npressure = '10 kPa'\n[[fingers]]\nbase = [0, 0, 0]\ndirection = [1, 0, 0]\n"
                    "curl = [0, 1, 0]\n", duration="0.02 s", interval="10 ms")
    with pytest.raises(Unsupported, match=r"across fingers\[0\]'s bending plane \(the chain's hinges turn about its own y"):
        simulate(crossing, BACKEND)
