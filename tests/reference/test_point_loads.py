"""[[loads]]: the spec, both references against Mattiasson's elliptic-integral cantilever, and the
engines that apply point forces (issue 28)."""
from __future__ import annotations

import math

import pytest

from trhbench import reference, spec
from trhbench.backends import registry
from trhbench.backends.base import unsupported_reason
from trhbench.reference import closed_forms, contact
from trhbench.run.simulate import simulate

L, E, B, H = 0.1, 3e6, 0.02, 0.006
EI = E * B * H**3 / 12


def loaded(k: float, kind="dead", arclength=L, ramp=0.5, duration=1.0, interval=0.05) -> spec.Scenario:
    """The default-sized finger, no actuator, under a force P = k EI / L^2 along -z ramped over `ramp` s."""
    return spec.from_dict({
        "id": "loaded-v1",
        "finger": {"length": L, "width": B, "thickness": H, "youngs_modulus": E, "damping_ratio": 1.0},
        "actuator": {"model": "constant_moment", "moment": 0.0}, "environment": {"gravity": [0, 0, 0]},
        "simulation": {"duration": duration, "output_interval": interval},
        "loads": [{"arclength": arclength, "force": {"times": [0, ramp], "values": [0, k * EI / L**2]},
                   "direction": [0, 0, -1], "kind": kind}]})


@pytest.mark.parametrize("k", sorted(closed_forms.MATTIASSON_QUOTED))
def test_the_closed_form_gives_mattiassons_table(k):
    assert closed_forms.tip_loaded_cantilever(k) == pytest.approx(closed_forms.MATTIASSON_QUOTED[k], abs=6e-6)


def test_the_closed_form_is_the_small_deflection_beam_for_small_loads():
    u, v, theta = closed_forms.tip_loaded_cantilever(1e-3)
    assert v == pytest.approx(1e-3 / 3, rel=1e-3) and theta == pytest.approx(1e-3 / 2, rel=1e-3)


@pytest.mark.parametrize("k", [1, 4, 10])
def test_the_static_reference_meets_the_closed_form(k):
    ref = reference.static(loaded(k))
    u, v, theta = closed_forms.tip_loaded_cantilever(k)
    x, z = ref["shape"]["x_m"][-1], ref["shape"]["z_m"][-1]
    assert math.radians(ref["tip_angle_deg"]) == pytest.approx(theta, abs=1e-4)
    assert abs(math.radians(ref["tip_angle_deg"]) - theta) <= 3 * math.radians(ref["error"]["tip_angle_deg"]) + 1e-7
    assert 1 - x / L == pytest.approx(u, abs=2e-5) and -z / L == pytest.approx(v, abs=2e-5)


def test_the_discrete_reference_converges_at_second_order_under_a_point_load():
    sc = loaded(3, arclength=0.0637)  # between two nodes of every resolution
    errors = [contact.equilibrium(sc, 1.0, n).tip_angle for n in (50, 100, 200, 400)]
    d = [abs(a - b) for a, b in zip(errors, errors[1:])]
    assert d[1] / d[2] == pytest.approx(4.0, rel=0.25) and d[0] / d[1] == pytest.approx(4.0, rel=0.25)


@pytest.mark.parametrize("kind", ["dead", "follower"])
def test_the_dynamic_reference_comes_to_rest_at_the_static_one(kind):
    sc = loaded(3, kind=kind, arclength=0.07)
    static, dynamic = reference.static(sc), reference.dynamic(sc)
    assert dynamic["tip_angle_deg"][-1] == pytest.approx(static["tip_angle_deg"], abs=3e-3)


def test_a_follower_load_turns_with_the_finger():
    dead, follower = (reference.static(loaded(3, kind=k))["tip_angle_deg"] for k in ("dead", "follower"))
    assert follower > dead + 5  # a force that stays normal to the tip bends it further


def test_a_spec_without_loads_keeps_its_hash():
    assert spec.load("fold_inflation").spec_hash == "29b0c3105c460968"  # as published before [[loads]] existed


@pytest.mark.parametrize("load, field", [({"arclength": 0.2, "force": 1.0, "direction": [0, 0, -1]}, "loads[0].arclength"),
                                         ({"arclength": 0.05, "force": 1.0, "direction": [0, 1, 0]}, "loads[0].direction"),
                                         ({"arclength": 0.05, "force": "1 m", "direction": [0, 0, -1]}, "loads[0].force")])
def test_a_bad_load_names_its_field(load, field):
    with pytest.raises(spec.SpecError) as err:
        spec.from_dict({"id": "bad-v1", "simulation": {"duration": 1.0}, "loads": [load]})
    assert field in str(err.value)


def test_backends_that_cannot_apply_point_loads_say_unsupported():
    sc = loaded(1)
    for name in registry.BACKENDS:
        cls = registry.load_class(name)
        reason = unsupported_reason(cls, sc)
        assert (reason is None) == bool(cls.models_point_loads), name
        if reason:
            assert "point loads" in reason


# taichi_mpm at its defaults (dx = h / 4) measured +0.23 % dead, -0.29 % follower (+2.2 %, +2.9 % at dx = h / 2)
@pytest.mark.parametrize("backend, tol", [("mujoco_chain", 0.01), ("pymunk", 0.005), ("pybullet_chain", 0.005), ("pyelastica", 0.005), ("mujoco_rod", 0.02), ("exudyn_beam", 0.005),
                                          ("taichi_mpm", 0.005)])
@pytest.mark.parametrize("kind", ["dead", "follower"])
def test_engines_apply_point_loads(backend, tol, kind):
    sc = loaded(3, kind=kind, arclength=0.07)
    ref = reference.static(sc)["tip_angle_deg"]
    tip = math.degrees(simulate(sc, backend).frames[-1]["tip_angle_rad"])
    assert tip == pytest.approx(ref, rel=tol)


def test_the_seeds_constant_curvature_model_takes_a_tip_load_by_its_virtual_work():
    # one arc coordinate: EI L kappa = P d(tip deflection)/d kappa, small deflection kappa = P L / (2 EI)
    k = 0.01
    tip = simulate(loaded(k), "lagrangian").frames[-1]["tip_angle_rad"]
    assert tip == pytest.approx(k / 2, rel=2e-3)
