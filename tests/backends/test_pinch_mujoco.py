"""The two-finger pinch (issue 30) on MuJoCo's rod and chain: each finger the single finger's model at
its placement, the box a free joint. Against the pinch reference within measured bounds, the held or
dropped verdict the reference's, and the box's force balance closed frame by frame from the records."""
from __future__ import annotations

import tomllib

import numpy as np
import pytest

from trhbench import reference, spec
from trhbench.backends.base import Unsupported
from trhbench.metrics import registry
from trhbench.physics import bodies as solids
from trhbench.reference import Reference
from trhbench.run.simulate import simulate
from trhbench.testing.grasp import fingers_lift, force_balance_residual, turned_finger_mismatch
from trhbench.testing.scenarios import make

pytest.importorskip("mujoco")
pytestmark = pytest.mark.timeout(120)
ENGINES = ("mujoco_rod", "mujoco_chain")
SHIPPED = ("pinch_box", "pinch_sample_underwater")


def scored(scenario, backend: str):
    """The trace and its registry metrics against the scenario's own reference."""
    trace = simulate(scenario, backend)
    return trace, registry.compute(scenario, trace.frames, trace.timing(), Reference(reference.static(scenario)))


# hand_grasp: three fingers 120 deg apart on a sphere, cross-engine only (the rod's: tests/backends/test_hand_grasp.py)
CASES = [(name, b) for name in SHIPPED for b in ENGINES] + [("hand_grasp", "mujoco_chain")]


@pytest.fixture(scope="module")
def runs():
    return {(name, b): scored(spec.load(name), b) for name, b in CASES}


# measured at the defaults (pinch_box / pinch_sample_underwater): chain tip -0.045 / -0.12 %, N +0.17 / +0.25 %;
# rod tip +2.6 / +0.77 %, N +0.90 / -0.39 % (its tip_on_face claim is 7 %); T to 1e-6 % in both (half the net weight)
BOUNDS = {"mujoco_chain": dict(tip=0.5, normal=0.5), "mujoco_rod": dict(tip=4.0, normal=1.5)}


@pytest.mark.parametrize("backend", ENGINES)
@pytest.mark.parametrize("name", SHIPPED)
def test_mujoco_holds_the_box_with_the_references_forces(runs, name, backend):
    trace, m = runs[name, backend]
    assert m["held"] is m["held_ref"] is True and m["drop_time_s"] is None and m["not_settled"] is None
    assert abs(m["tip_angle_error_pct"]) < BOUNDS[backend]["tip"]
    assert abs(m["finger_normal_force_error_pct"]) < BOUNDS[backend]["normal"]
    assert abs(m["finger_tangential_force_error_pct"]) < 1e-3
    left, right = trace.final["fingers"]
    assert left["tip_angle_rad"] == pytest.approx(right["tip_angle_rad"], rel=1e-6)  # mirrored placements
    for key in ("normal_force_n", "tangential_force_n"):  # mirror images across x = 0
        assert np.allclose(left[key], np.asarray(right[key]) * [-1, 1, 1], atol=1e-6 * np.linalg.norm(left[key]))


@pytest.mark.parametrize("name,backend", CASES)
def test_mujoco_closes_the_bodys_force_balance_frame_by_frame(runs, name, backend):
    """(m + m_a) dv/dt = the fingers' forces + net weight (1 - support share) + drag over every output
    interval, from the frames alone. In air to the solver's tolerance: MuJoCo's Newton solve makes qacc
    primal, so M qacc - qfrc_smooth equals the contact forces only to opt.tolerance 1e-8 (measured worst
    1.9e-9 of the net weight for the rod, 7.2e-6 for the chain during the squeeze; at tolerance 1e-12,
    1.5e-13 and 1.2e-11; hand_grasp 7.9e-6). In water within 2 % of the net weight
    (drag read at the frames' velocities, the engine's every step)."""
    trace, _ = runs[name, backend]
    sc = spec.load(name)
    worst = force_balance_residual(trace.frames, sc)
    assert worst <= (0.02 if sc.fluid_loads_matter else 2e-5) * np.linalg.norm(solids.net_weight(sc.bodies[0], sc))


def test_the_chain_holds_the_sphere_of_hand_grasp_with_three_equal_fingers(runs):
    """No reference: the physical checks are the hold, the fingers' 120 deg symmetry (each finger's forces
    the next one's turned by 120 deg about z) and that the fingers' vertical forces carry the weight."""
    trace, m = runs["hand_grasp", "mujoco_chain"]
    assert m["held"] is True and m["held_ref"] is None and m["not_settled"] is None
    fingers = trace.final["fingers"]
    angle, force = turned_finger_mismatch(fingers)
    # each finger the next one turned by 120 deg, to the contact solve's tolerance: measured 2.6e-9
    assert angle <= 1e-7 and force <= 1e-6
    up = fingers_lift(fingers)
    sc = spec.load("hand_grasp")
    assert up == pytest.approx(-solids.net_weight(sc.bodies[0], sc)[2], rel=1e-4)


def slippery() -> spec.Scenario:
    """pinch_box at mu = 0.4: 2 mu N falls below the net weight as it comes on (the reference drops it at 1.490 s)."""
    text = (spec.SCENARIO_DIR / "pinch_box.toml").read_text().replace("friction = 0.5", "friction = 0.4")
    return spec.from_dict(tomllib.loads(text))


@pytest.mark.parametrize("backend", ENGINES)
def test_a_box_the_reference_drops_is_dropped(backend):
    """The reference slips at 1.490 s; a box sliding out under kinetic friction has fallen a tenth of its size
    after the slip, within the free-fall time of 3 mm plus the ramp's last 10 ms."""
    sc = slippery()
    ref = reference.static(sc)["pinch"]
    _, m = scored(sc, backend)
    assert ref["held"] is m["held"] is False
    assert ref["dropped_at_s"] < m["drop_time_s"] < 1.7


def crossing() -> spec.Scenario:
    """One finger hanging from z = 0 along +x that curls toward +y: gravity (-z) crosses its bending plane."""
    return make("[actuator]\npressure = '10 kPa'\n[[fingers]]\nbase = [0, 0, 0]\ndirection = [1, 0, 0]\n"
                "curl = [0, 1, 0]\n", duration="0.02 s", interval="10 ms")


def test_the_chain_refuses_a_finger_whose_plane_gravity_crosses():
    with pytest.raises(Unsupported, match=r"across fingers\[0\]'s bending plane \(the chain's hinges turn about y only\)"):
        simulate(crossing(), "mujoco_chain")


ACT = "[actuator]\npressure = { times = [0, 0.2], values = ['0 kPa', '30 kPa'] }\n"


def hanging(curl: str) -> spec.Scenario:
    """One finger hanging from the origin (direction -z) that curls toward `curl`, for 0.3 s."""
    return make(ACT + f"[[fingers]]\nbase = [0, 0, 0]\ndirection = [0, 0, -1]\ncurl = {curl}\n", duration="0.3 s", interval="10 ms")


@pytest.mark.parametrize("backend,curl", [("mujoco_rod", "[1, 0, 0]"), ("mujoco_chain", "[1, 0, 0]"),
                                          ("mujoco_chain", "[0.8660254037844386, 0.5, 0]")])
def test_a_placed_finger_bends_as_the_single_finger_in_its_frame(backend, curl):
    """A finger hanging down (direction -z) and the single finger under the gravity its frame sees (+x,
    along it): one model, turned; tip angles equal to rounding."""
    placed = hanging(curl)
    single = make(ACT + "[environment]\ngravity = [9.81, 0, 0]\n", duration="0.3 s", interval="10 ms")
    a, b = simulate(placed, backend), simulate(single, backend)
    got = [f["tip_angle_rad"] for f in a.frames]
    assert got[-1] > 0.3 and got == pytest.approx([f["tip_angle_rad"] for f in b.frames], rel=1e-9, abs=1e-12)
    if curl == "[1, 0, 0]":
        tip = np.array([a.final["x_m"][-1], a.final["z_m"][-1]])
        assert tip == pytest.approx([-b.final["z_m"][-1], -b.final["x_m"][-1]], abs=1e-9)  # local (x, z) -> world (-z, -x)
