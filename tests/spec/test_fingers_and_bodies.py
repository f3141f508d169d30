"""[[fingers]] and [[bodies]] in the spec (issue 30): placement, inheritance, overlap at t = 0, clear
errors, and the hashes of the single-finger scenarios they must not change."""
import numpy as np
import pytest

from trhbench import spec
from trhbench.physics import bodies as solids
from trhbench.testing.scenarios import make

# spec_hash of every shipped scenario, computed on main (e92a3e3) before [[fingers]] and [[bodies]]
# existed: published records and cached references are keyed by them.
HASHES_BEFORE = {
    "fold_inflation": "29b0c3105c460968", "friction_slide": "267a7e58fda3e5cc", "grasp_cube": "ada5bb310a900745",
    "grasp_cube_friction": "66ba06dc4f9db8e9", "grasp_cube_underwater": "f641314dc43643fe",
    "underwater_drag": "58a1da767881086d", "underwater_release": "b58b1452b9c8ea6f", "wrap_edge": "513bcd16a932e8ed",
}

PINCH = """
[actuator]
pressure = "40 kPa"
[[fingers]]
base = ["-35 mm", "0 mm", "0 mm"]
direction = [0, 0, -1]
curl = [1, 0, 0]
[[fingers]]
base = ["35 mm", "0 mm", "0 mm"]
direction = [0, 0, -1]
curl = [-1, 0, 0]
"""
BOX = """
[[bodies]]
shape = "box"
size = ["30 mm", "30 mm", "30 mm"]
mass = "20 g"
position = ["0 mm", "0 mm", "-90 mm"]
friction = 0.5
"""


@pytest.mark.parametrize("name", sorted(HASHES_BEFORE))
def test_single_finger_scenarios_keep_their_hash(name):
    assert spec.load(name).spec_hash == HASHES_BEFORE[name]


def test_a_spec_without_fingers_is_the_single_finger_at_the_origin():
    s = make("[actuator]\npressure = '40 kPa'\n")
    (only,) = s.all_fingers
    assert s.fingers == () and s.bodies == () and only.finger == s.finger and only.actuator == s.actuator
    assert np.array_equal(only.frame, np.eye(3))
    assert s.in_finger_frame(0).environment == s.environment


def test_fingers_inherit_finger_and_actuator_and_override_their_own():
    s = make(PINCH + "[fingers.finger]\nlength = '80 mm'\n[fingers.actuator]\npressure = '30 kPa'\n")
    first, second = s.fingers
    assert first.finger == s.finger and first.actuator == s.actuator
    assert second.finger.length == 0.08 and second.finger.width == s.finger.width
    assert second.actuator.pressure == ((0.0,), (30e3,)) and second.actuator.model == "flexor"


def test_a_finger_changing_its_model_drops_the_inherited_schedule():
    s = make(PINCH + "[fingers.actuator]\nmodel = 'constant_moment'\nmoment = '5 mN*m'\n")
    assert s.fingers[1].actuator.pressure is None and s.fingers[1].actuator.moment == ((0.0,), (5e-3,))


def test_finger_axes_are_normalised_and_its_frame_curls_toward_local_minus_z():
    s = make(PINCH.replace("direction = [0, 0, -1]\ncurl = [1, 0, 0]", "direction = [0, 0, -2]\ncurl = [3, 0, 0]", 1))
    f = s.fingers[0]
    assert f.direction == (0.0, 0.0, -1.0) and f.curl == (1.0, 0.0, 0.0)
    assert np.allclose(f.to_world([[0.1, 0, 0], [0, 0, -0.01]]), [[-0.035, 0, -0.1], [-0.025, 0, 0]])
    assert s.in_finger_frame(0).environment.gravity == (9.81, 0.0, 0.0)  # hanging: gravity along the finger


def test_a_spec_with_fingers_or_bodies_hashes_them():
    assert make(PINCH).spec_hash != make(PINCH + BOX).spec_hash != make(PINCH + BOX.replace("20 g", "21 g")).spec_hash


def test_a_body_takes_mass_or_density_and_its_shape_defaults():
    s = make(PINCH + BOX.replace('mass = "20 g"', 'density = "2 g/cm^3"'))
    (body,) = s.bodies
    assert body.mass == pytest.approx(2000 * 0.03**3) and body.density == pytest.approx(2000)
    assert body.drag_coefficient == solids.DRAG_COEFFICIENT["box"]
    assert body.added_mass_coefficient == solids.ADDED_MASS_COEFFICIENT["box"]


def test_the_support_carries_the_net_weight_until_removed_then_ramps_off():
    s = make(PINCH + BOX + "support_removed_at = '0.6 s'\nsupport_release_time = '0.2 s'\n")
    body = s.bodies[0]
    assert [body.support_share(t) for t in (0.0, 0.6, 0.7, 0.8, 1.0)] == pytest.approx([1, 1, 0.5, 0, 0])
    assert make(PINCH + BOX).bodies[0].support_share(0.0) == 0.0  # no support: the weight acts from t = 0


def test_net_weight_of_a_body_is_weight_less_buoyancy():
    s = make(PINCH + BOX + "[environment]\nmedium = 'sea_water'\ndepth = '10 m'\n")
    assert solids.net_weight(s.bodies[0], s)[2] == pytest.approx(-(0.02 - 1025 * 0.03**3) * 9.81)


def test_bodies_that_touch_an_obstacle_are_accepted():
    resting = "[[obstacles]]\nsize = ['40 mm', '40 mm', '10 mm']\nposition = ['0 mm', '0 mm', '-110 mm']\n"
    assert len(make(PINCH + BOX + resting).bodies) == 1  # the box's bottom face at z = -105 mm lies on the table


def test_a_sphere_and_a_cylinder_are_placed_by_their_extents():
    round_ = "[[bodies]]\nshape = 'sphere'\nsize = ['20 mm']\nmass = '5 g'\nposition = [0, 0, -0.06]\n"
    rod = ("[[bodies]]\nshape = 'cylinder'\nsize = ['10 mm', '40 mm']\nmass = '5 g'\nposition = [0, 0, -0.03]\n"
           "rotation = ['0 deg', '90 deg', '0 deg']\n")  # its axis turned from z onto x: it spans x in [-20, 20] mm
    s = make(PINCH + round_ + rod)
    assert s.bodies[0].volume == pytest.approx(np.pi * 0.02**3 / 6)
    assert s.bodies[1].volume == pytest.approx(np.pi * 0.005**2 * 0.04)
    assert solids.projected_area(s.bodies[1], [0, 0, 1]) == pytest.approx(0.01 * 0.04)


BAD = {
    "zero direction": (PINCH.replace("direction = [0, 0, -1]", "direction = [0, 0, 0]", 1),
                       "fingers[0].direction", "nonzero"),
    "curl along the direction": (PINCH.replace("curl = [-1, 0, 0]", "curl = [-1, 0, -1]"),
                                 "fingers[1].curl", "perpendicular to fingers[1].direction"),
    "finger far away": (PINCH.replace('"35 mm", "0 mm"', '"2 m", "0 mm"'), "fingers[1].base", "within 10 finger lengths"),
    "fingers through each other": (PINCH.replace('"35 mm", "0 mm"', '"-34 mm", "0 mm"'), "fingers[1]",
                                   "intersects fingers[0]"),
    "override in a wrong unit": (PINCH + "[fingers.actuator]\npressure = '3 kg'\n", "fingers[1].actuator.pressure",
                                 "expected a pressure [Pa]"),
    "unknown override": (PINCH + "[fingers.finger]\ncolour = 'red'\n", "fingers[1].finger.colour", "unknown key"),
    "finger missing its placement": ("[actuator]\npressure = '1 kPa'\n[[fingers]]\nbase = [0, 0, 0]\ndirection = [1, 0, 0]\n",
                                     "fingers[0].curl", "missing"),
    "too many fingers": ("[actuator]\npressure = '1 kPa'\n" + "[[fingers]]\nbase = [0, 0, 0]\n" * 17,
                         "fingers", "at most 16"),
    "loads with fingers": (PINCH + "[[loads]]\narclength = '100 mm'\nforce = '1 N'\ndirection = [0, 0, -1]\n",
                           "loads", "with [[fingers]]"),
    "box of two sizes": (PINCH + BOX.replace('size = ["30 mm", "30 mm", "30 mm"]', 'size = ["30 mm", "30 mm"]'),
                         "bodies[0].size", "3 length(s) [m] for a box"),
    "mass and density": (PINCH + BOX + "density = 1000\n", "bodies[0].mass", "exactly one of mass"),
    "neither mass nor density": (PINCH + BOX.replace('mass = "20 g"\n', ""), "bodies[0].mass", "exactly one of mass"),
    "unknown shape": (PINCH + BOX.replace('"box"', '"cone"'), "bodies[0].shape", "one of 'box', 'sphere', 'cylinder'"),
    "body through a finger": (PINCH + BOX.replace('"0 mm", "0 mm", "-90 mm"', '"-25 mm", "0 mm", "-90 mm"'),
                              "bodies[0]", "overlaps fingers[0] at t = 0"),
    "body through the single finger": ("[actuator]\npressure = '1 kPa'\n" + BOX.replace('["0 mm", "0 mm", "-90 mm"]', '[0.05, 0, 0]'),
                                       "bodies[0]", "overlaps the finger at t = 0"),
    "body through a body": (PINCH + BOX + BOX.replace('"-90 mm"', '"-70 mm"'), "bodies[1]", "overlaps bodies[0]"),
    "body through an obstacle": (PINCH + BOX + "[[obstacles]]\nsize = [0.04, 0.04, 0.04]\nposition = [0, 0, -0.12]\n",
                                 "bodies[0]", "overlaps obstacles[0]"),
    "release without a support": (PINCH + BOX + "support_release_time = '1 s'\n", "bodies[0].support_release_time",
                                  "without support_removed_at"),
    "clamp above the water": (PINCH.replace('"35 mm", "0 mm", "0 mm"', '"35 mm", "0 mm", "10 mm"') +
                              "[environment]\nmedium = 'sea_water'\n", "fingers[1].base", "above the surface"),
    "body above the water": (PINCH + BOX.replace('"-90 mm"', '"60 mm"') + "[environment]\nmedium = 'fresh_water'\ndepth = '0.05 m'\n",
                             "bodies[0].position", "above the surface"),
}


@pytest.mark.parametrize("name", list(BAD))
def test_bad_fingers_and_bodies_name_file_field_and_expectation(name, scenario_file):
    path = scenario_file(BAD[name][0])
    with pytest.raises(spec.SpecError) as err:
        spec.load(path)
    field, expected = BAD[name][1:]
    lines = [line for line in err.value.lines if line.startswith(f"{path}: {field}")]
    assert lines and expected in lines[0] and "\n" not in lines[0], err.value.lines
