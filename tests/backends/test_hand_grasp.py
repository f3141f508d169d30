"""hand_grasp (issue 30) on MuJoCo's rod: three fingers 120 deg apart on a free sphere. The rod's box
section turns with each finger (its clamp body fixes the rod's first material frame), so a finger
in any orientation bends as the single finger; the grasp has no reference, so its checks are
physical: the hold, the fingers' 120 deg symmetry, the weight carried, the sphere's force balance."""
from __future__ import annotations

import numpy as np
import pytest

from trhbench import reference, spec
from trhbench.metrics import registry
from trhbench.physics import bodies as solids
from trhbench.reference import Reference
from trhbench.run.simulate import simulate
from trhbench.testing.grasp import fingers_lift, force_balance_residual, turned_finger_mismatch
from trhbench.testing.scenarios import make

pytest.importorskip("mujoco")
pytestmark = pytest.mark.timeout(120)

ACT = "[actuator]\npressure = { times = [0, 0.2], values = ['0 kPa', '30 kPa'] }\n"
C, S = float(np.cos(np.radians(120))), float(np.sin(np.radians(120)))


def tips(body: str, duration: str = "0.3 s", interval: str = "10 ms") -> list[float]:
    """mujoco_rod's tip angle [rad] at every frame of `body`."""
    sc = make(ACT + body, duration=duration, interval=interval)
    return [f["tip_angle_rad"] for f in simulate(sc, "mujoco_rod").frames]


@pytest.fixture(scope="module")
def single():
    return tips("")


def test_a_rod_turned_120_deg_about_z_comes_to_the_single_rods_rest_state():
    """Its width along (-sin 120, cos 120, 0), not y: with the section fixed in the world it bent about
    its stiff axis (11x stiffer). The same rest state to the Newton solve's tolerance (measured at 1 s:
    4.4e-8, 2.6e-9 with the clamp at the origin); on the way, the
    second step kicks the turned rod by 2.3e-4 rad (inside MuJoCo's rod solve: the same at
    opt.tolerance 1e-15; none at 45, 100 or 135 deg, nor at n = 8), which the damping takes out
    (measured 1.0e-4 of the tip angle at 50 ms, 6e-7 at 0.5 s)."""
    kw = dict(duration="1 s", interval="50 ms")
    single, turned = tips("", **kw), tips(f"[[fingers]]\nbase = [0.01, 0.02, 0.03]\ndirection = [{C!r}, {S!r}, 0]\n"
                                          "curl = [0, 0, -1]\n", **kw)
    assert single[-1] > 1.0 and turned[-1] == pytest.approx(single[-1], rel=2e-7)
    assert turned == pytest.approx(single, rel=3e-4, abs=1e-9)


def test_a_hanging_rod_curling_toward_minus_y_bends_as_the_single_rod(single):
    """Width along x (the orientation that bent 0.105 rad for 1.34 before), gravity along its curl as the
    single finger's: an exact turn, so equal to rounding."""
    hanging = tips("[[fingers]]\nbase = [0, 0, 0]\ndirection = [0, 0, -1]\ncurl = [0, -1, 0]\n"
                   "[environment]\ngravity = ['0 m/s^2', '-9.81 m/s^2', '0 m/s^2']\n")
    assert hanging == pytest.approx(single, rel=1e-12, abs=1e-12)


@pytest.fixture(scope="module")
def hand():
    return simulate(spec.load("hand_grasp"), "mujoco_rod")


def test_the_rod_holds_the_sphere_with_three_equal_fingers(hand):
    """Held to the end; each finger's forces the next one's turned by 120 deg about z (measured 1.9e-9 N,
    tip angles 2.2e-9); the fingers' vertical forces carry the sphere's weight once the support is gone."""
    fingers = hand.final["fingers"]
    sc = spec.load("hand_grasp")
    m = registry.compute(sc, hand.frames, hand.timing(), Reference(reference.static(sc)))
    assert m["held"] is True and m["held_ref"] is None and m["drop_time_s"] is None and m["not_settled"] is None
    assert all(f["tip_angle_rad"] > 0.5 for f in fingers)
    angle, force = turned_finger_mismatch(fingers)
    assert angle <= 1e-7 and force <= 1e-6
    up = fingers_lift(fingers)
    assert up == pytest.approx(-solids.net_weight(sc.bodies[0], sc)[2], rel=1e-4)


def test_the_rod_closes_the_spheres_force_balance(hand):
    """m dv/dt = the fingers' forces + net weight less the support, over every output interval, to the
    Newton solve's tolerance: measured worst 1.05e-4 of the net weight at opt.tolerance 1e-8 (three
    steps at 1.554-1.558 s where the solve stops after one iteration; none above 1e-7 N at 1e-12)."""
    sc = spec.load("hand_grasp")
    worst = force_balance_residual(hand.frames, sc)
    assert worst <= 2e-4 * np.linalg.norm(solids.net_weight(sc.bodies[0], sc))
