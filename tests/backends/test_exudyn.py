"""ExudynBeam against independent values: the arc's curvature profile, the grasp_cube elastica
contact force, a small-deflection cantilever in water (buoyancy), and the presence of drag and added
mass. The arc's tip, the propped cantilever and an unshipped spec are in test_physics_contract.py.
No renderer is ever started."""
from __future__ import annotations

import tomllib

import numpy as np
import pytest

pytest.importorskip("exudyn")

from helpers import observed  # noqa: E402
from trhbench import spec
from trhbench.backends.base import Unsupported  # noqa: E402
from trhbench.reference import model  # noqa: E402
from trhbench.run.simulate import Session, simulate
from trhbench.spec import output_times  # noqa: E402
from trhbench.testing.contract import unshipped  # noqa: E402
from trhbench.testing.scenarios import NO_GRAVITY, from_toml, moment, ramped_arc, toml_text  # noqa: E402

NAME = "exudyn_beam"


def scenario(text: str):
    """A Scenario from TOML text."""
    return spec.from_dict(tomllib.loads(text))


def run(sc, **settings):
    """The case's trace and its last observation."""
    trace = simulate(sc, NAME, settings)
    return trace, observed(trace.final)


ARC = ramped_arc("50 ms")


@pytest.mark.parametrize("element", ["ancf", "beam2d"])
def test_arc_curvature_profile_is_m_over_ei(element):
    sc = scenario(ARC)
    with Session(sc, NAME, {"element": element, "solver": "static", "n_elements": 8}) as session:
        for t in output_times(sc):
            session.step_to(t, observe=False)
        angles, s_m = session.backend.node_angles_rad, session.backend.observe().s_m
    kappa = 12e-3 / sc.finger.bending_stiffness
    np.testing.assert_allclose(np.diff(angles) / np.diff(s_m), kappa, rtol=1e-4)


def test_grasp_cube_force_matches_the_elastica_contact():
    sc = spec.load(spec.resolve("grasp_cube"))
    _, obs = run(sc, solver="static", n_elements=16)
    ref = model.equilibrium(sc, sc.simulation.duration)
    assert obs.contact_force_n[2] == pytest.approx(ref.contact_force[2], rel=0.01)
    assert abs(obs.contact_force_n[0]) < 1e-6  # frictionless top face: no tangential force
    assert obs.tip_angle_rad == pytest.approx(ref.tip_angle, rel=0.005)


SAG = """
id = "sag-v1"
[actuator]
model = "constant_moment"
moment = "0 N*m"
[environment]
medium = "{medium}"
[simulation]
duration = "0.01 s"
output_interval = "10 ms"
"""


def test_sag_in_water_uses_weight_minus_buoyancy():
    """Small-deflection cantilever (2 % of L) under its net weight: tip deflection w L^4 / (8 EI)."""
    sc = scenario(SAG.format(medium="fresh_water"))
    _, obs = run(sc, solver="static", n_elements=16)
    f = sc.finger
    w = (f.density - sc.environment.fluid_density) * f.area * 9.81
    assert obs.z_m[-1] == pytest.approx(-w * f.length**4 / (8 * f.bending_stiffness), rel=0.01)


def test_large_sag_in_air_matches_the_elastica():
    """16 % of L sag in air: beyond the linear formula, against the elastica boundary-value solution."""
    sc = scenario(SAG.format(medium="air"))
    _, obs = run(sc, solver="static", n_elements=16)
    ref = model.equilibrium(sc, sc.simulation.duration)
    assert obs.z_m[-1] == pytest.approx(ref.z[-1], rel=1e-3)
    assert obs.tip_angle_rad == pytest.approx(ref.tip_angle, rel=1e-3)


def water(**fluid):
    """A 20 mN*m moment ramped on over 50 ms in fresh water, gravity off; `fluid` overrides [environment]."""
    env = {**NO_GRAVITY, "medium": "fresh_water", **fluid}
    return from_toml(toml_text("water-v1", actuator=moment(["0 mN*m", "20 mN*m"], (0.0, 0.05)), environment=env,
                               simulation={"duration": "0.1 s", "output_interval": "10 ms"}))


def early_tip_angle(**fluid) -> float:
    _, obs = run(water(**fluid), n_elements=8, dt=1e-3)
    return obs.tip_angle_rad


def test_drag_and_added_mass_slow_the_motion_in_water():
    free = early_tip_angle(drag_coefficient=0, added_mass_coefficient=0)
    with_drag = early_tip_angle(added_mass_coefficient=0)
    with_added_mass = early_tip_angle(drag_coefficient=0)
    both = early_tip_angle()
    assert with_drag < free * 0.98
    assert with_added_mass < free * 0.9
    assert both < min(with_drag, with_added_mass)


def test_water_notes_name_every_fluid_load():
    trace, _ = run(water(), n_elements=4, dt=2e-3)
    notes = " ".join(trace.notes)
    assert "drag" in notes and "added mass" in notes


def test_unsupported_physics_is_reported():
    sideways = ARC.replace("gravity = [0, 0, 0]", "gravity = [0, -9.81, 0]")
    with pytest.raises(Unsupported):
        run(scenario(sideways))
    with pytest.raises(Unsupported):
        run(unshipped(), solver="static")  # a box with friction 0.5: statics has no Coulomb friction


@pytest.mark.parametrize("settings", [{"contact_stiffness": 1.0},  # far too soft for the load
                                      {"contact_stiffness": 1e5, "contact_damping_ratio": 0.0}])  # undamped, too stiff for dt
def test_a_finger_pushed_through_a_box_is_an_error(settings):
    """A penalty that lets the tip pass the face is reported, not scored."""
    sc = spec.load(spec.resolve("grasp_cube"))
    with pytest.raises(RuntimeError, match="contact lost"):
        run(sc, n_elements=8, dt=1e-3, **settings)
