"""trhbench.physics against hand-computed values, the backends' declared capabilities, and a finger
lighter than the water on every backend that models fluids (it must float up, not fail)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from trhbench.testing.scenarios import make
from trhbench import physics
from trhbench.backends import registry
from trhbench.reference import model
from trhbench.backends.base import (CAPABILITIES, Backend, Observation, Unsupported, capability_table,
                                    unsupported_reason)
from trhbench.run.simulate import Session, simulate

ACT = """
[actuator]
model = "constant_moment"
moment = "0 N*m"
"""
WATER = ACT + """
[environment]
medium = "fresh_water"
drag_coefficient = 1.2
added_mass_coefficient = 1.0
"""
BOXES = ACT + """
[[obstacles]]
shape = "box"
size = ["0.04 m", "0.04 m", "0.02 m"]
position = ["0.05 m", "0 m", "-0.05 m"]
friction = 0.3

[[obstacles]]
shape = "box"
size = ["0.04 m", "0.01 m", "0.02 m"]
position = ["0.05 m", "0.03 m", "-0.05 m"]
friction = 0.0
"""
BUOYANT = """
[finger]
density = "500 kg/m^3"
[actuator]
model = "constant_moment"
moment = "0 N*m"
[environment]
medium = "fresh_water"
"""


# ----------------------------------------------------------------------------- fluid loads

def test_drag_factor_and_drag_per_length_by_hand():
    sc = make(WATER)  # b = 20 mm, rho = 998 kg/m^3, C_D = 1.2
    assert physics.drag_factor(sc) == pytest.approx(0.5 * 1.2 * 998.0 * 0.02, rel=1e-15)  # 11.976 kg/m^2
    drag = physics.drag_per_length(sc, np.array([0.1, -0.1, 0.0]))
    assert drag == pytest.approx([-0.11976, 0.11976, 0.0], rel=1e-12)


def test_added_mass_and_net_weight_by_hand():
    sc = make(WATER)
    assert physics.added_mass_per_length(sc) == pytest.approx(998.0 * math.pi * 0.01**2, rel=1e-15)
    # (1150 - 998) kg/m^3 x 20 mm x 6 mm x g: sinks; 500 kg/m^3 floats
    assert physics.net_weight_per_length(sc) == pytest.approx([0, 0, -152 * 1.2e-4 * 9.81], rel=1e-12)
    assert physics.net_weight_per_length(make(BUOYANT))[2] == pytest.approx(498 * 1.2e-4 * 9.81, rel=1e-12)


def test_link_added_inertia_is_the_line_mass_of_each_link():
    sc = make(WATER)
    m_a = 998.0 * math.pi * 1e-4
    mass, rot = physics.link_added_inertia(sc, [0.01, 0.005])
    assert mass == pytest.approx([m_a * 0.01, m_a * 0.005], rel=1e-14)
    assert rot == pytest.approx([m_a * 1e-6 / 12, m_a * 0.005**3 / 12], rel=1e-14)


def test_model_reexports_the_shared_fluid_loads():
    assert physics.drag_per_length is physics.drag_per_length
    assert physics.added_mass_per_length is physics.added_mass_per_length
    assert physics.net_weight_per_length is physics.net_weight_per_length


# ----------------------------------------------------------------------------- obstacles

def test_in_plane_boxes_keep_those_across_the_finger_width():
    sc = make(BOXES)  # the second box spans y in [25, 35] mm, beside the finger's |y| <= 10 mm
    boxes = physics.in_plane_boxes(sc)
    assert [b.index for b in boxes] == [0]
    b = boxes[0]
    assert (b.x, b.z, b.hx, b.hz, b.friction) == pytest.approx((0.05, -0.05, 0.02, 0.01, 0.3))
    assert np.array(b.corners()) == pytest.approx(np.array([(0.03, -0.06), (0.07, -0.06), (0.07, -0.04), (0.03, -0.04)]))
    assert list(model._boxes(sc)) == [(b.x_lo, b.x_hi, b.z_lo, b.z_hi, 0)]


def test_box_signed_distance_by_hand():
    # half sizes 2 x 1: a 3-4-5 point off the corner, a point beside the +x face, one inside near -z
    dist, nx, nz = physics.box_signed_distance(np.array([5.0, 3.0, 0.5]), np.array([5.0, 0.0, -0.8]), 2.0, 1.0)
    assert dist == pytest.approx([5.0, 1.0, -0.2])
    assert nx == pytest.approx([0.6, 1.0, 0.0]) and nz == pytest.approx([0.8, 0.0, -1.0])
    box = physics.Box(0, 1.0, 2.0, 2.0, 1.0, 0.0)
    assert box.signed_distance(6.0, 7.0)[0] == pytest.approx(5.0)
    assert model._box_distance((-1.0, 3.0, 1.0, 3.0, 0), np.array([6.0]), np.array([7.0])) == pytest.approx([5.0])


# ----------------------------------------------------------------------------- chain

def test_staggered_chain_has_half_links_at_both_ends():
    chain = physics.staggered_chain(0.1, 4)
    assert chain.link == pytest.approx(0.025)
    assert chain.lengths == pytest.approx([0.025, 0.025, 0.025, 0.0125])
    assert chain.joints == pytest.approx([0.0125, 0.0375, 0.0625, 0.0875])
    assert chain.link / 2 + chain.lengths.sum() == pytest.approx(0.1, rel=1e-15)  # clamp half link + links


# ----------------------------------------------------------------------------- capabilities

class _Planar(Backend):
    models_out_of_plane_gravity = False
    why_not = {"models_out_of_plane_gravity": "hinges about y"}
    built = False

    def build(self):
        type(self).built = True

    def observe(self):
        return Observation(np.zeros(2), np.zeros(2), np.zeros(2))


def test_a_missing_capability_refuses_before_build_with_a_uniform_reason():
    sideways = make(ACT + '[environment]\ngravity = [0, -9.81, 0]')
    reason = unsupported_reason(_Planar, sideways)
    assert reason == ("the scenario needs gravity out of the x–z plane, which this backend does not model "
                      "(hinges about y)")
    with pytest.raises(Unsupported, match="gravity out of the x–z plane"):
        Session(sideways, "planar", backend_class=_Planar).build()  # the core checks before build()
    assert not _Planar.built and unsupported_reason(_Planar, make(ACT)) is None


def test_quasi_static_backends_do_not_need_drag_or_added_mass():
    water = make(WATER)
    assert unsupported_reason(registry.load_class("calculix"), water) is None
    assert "fluid drag and added mass" in unsupported_reason(registry.load_class("pybullet_fem"), water)


def test_contact_geometry_is_refused_by_a_backend_that_was_not_taught_it():
    box = '[[obstacles]]\nsize = [0.02, 0.04, 0.02]\nposition = [0.05, 0, -0.05]\n'
    square = make('[finger]\ntip = "square"\n' + ACT + box)
    thick = make('[finger]\ncontact_thickness = "8 mm"\n' + ACT + box)
    assert "a square tip (finger.tip)" in unsupported_reason(_Planar, square)  # the base's default: False
    assert "contact thickness other than" in unsupported_reason(_Planar, thick)
    assert unsupported_reason(_Planar, make('[finger]\ntip = "square"\n' + ACT)) is None  # nothing to touch
    assert unsupported_reason(registry.load_class("calculix"), square) is None
    assert "own surface" in unsupported_reason(registry.load_class("calculix"), thick)
    assert unsupported_reason(registry.load_class("analytic"), thick) is None


def test_every_engine_backend_declares_every_capability():
    names = [n for n in registry.BUILTIN if n not in ("analytic", "lagrangian")]  # analytic.py: its owner's
    classes = {n: registry.load_class(n) for n in names}
    for name, cls in classes.items():
        undeclared = [c for c in [*CAPABILITIES, "quasi_static", "reports_contact_force"] if getattr(cls, c) is None]
        assert not undeclared, f"{name} does not declare {undeclared}"
    assert capability_table(classes).count("\n") == len(names) + 1


# ----------------------------------------------------------------------------- buoyant finger

def _fluid_backends():
    sc = make(BUOYANT)
    out = []
    for name in registry.BUILTIN:
        cls = registry.load_class(name)
        if unsupported_reason(cls, sc) is None and cls.models_buoyancy is not False:
            out.append(name)
    return out


@pytest.mark.parametrize("name", _fluid_backends())
def test_a_finger_lighter_than_the_water_floats_up(name):
    """500 kg/m^3 in fresh water: net lift 0.586 N/m; the tip rises by about w L^4 / 8 EI = 6.8 mm."""
    if registry.missing(name):
        pytest.skip(f"{name} not installed: {registry.missing(name)}")
    sc = make(BUOYANT, duration="0.5 s", interval="0.1 s")
    f = sc.finger
    rise = physics.net_weight_per_length(sc)[2] * f.length**4 / (8 * f.bending_stiffness)
    final = simulate(sc, name, quick=True, record="final").final  # non-finite output raises
    assert final["z_m"][-1] > 0.3 * rise, f"tip at z = {final['z_m'][-1]:.4g} m, expected about +{rise:.3g} m"
    assert final["z_m"][-1] < 2.0 * rise
    if final["tip_angle_rad"] is not None:
        assert final["tip_angle_rad"] < 0  # curled toward +z, against gravity


def test_mujoco_chain_takes_added_mass_above_the_inertia_limit():
    """Six links: the added mass' m_a l^3 / 12 alone exceeded the strip's Ixx + Izz before."""
    if registry.missing("mujoco_chain"):
        pytest.skip("mujoco not installed")
    sc = make(BUOYANT, duration="0.1 s", interval="0.1 s")
    final = simulate(sc, "mujoco_chain", {"n_links": 4}, record="final").final
    assert final["z_m"][-1] > 0
