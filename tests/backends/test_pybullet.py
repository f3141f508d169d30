"""PyBullet backends against independent values: the friction of a propped tip, the small-deflection
sag w L^4 / (8 EI), the first cantilever frequency with and without added mass, the FEM arc under
refinement and Bullet's own mass matrix. The chain's arc, the frictionless propped cantilever (chain
and FEM strip) and an unshipped spec are in test_physics_contract.py."""
import math
import tomllib

import numpy as np
import pytest
from scipy.optimize import brentq

pytest.importorskip("pybullet")

from helpers import observed  # noqa: E402
from trhbench import physics
from trhbench import spec
from trhbench.backends.base import Unsupported  # noqa: E402
from trhbench.metrics import circle_fit  # noqa: E402
from trhbench.physics import actuation
from trhbench.reference import model  # noqa: E402
from trhbench.run.simulate import Session, simulate  # noqa: E402

FREE = """
id = "t-v1"
[finger]
damping_ratio = {zeta}
youngs_modulus = "{E} MPa"
[actuator]
model = "constant_moment"
moment = "{M} mN*m"
[environment]
gravity = {g}
medium = "{medium}"
drag_coefficient = {cd}
[simulation]
duration = "{T} s"
output_interval = "{dt_out} s"
"""


def scenario(extra: str = "", zeta=1.0, E=3.0, M=5.0, g="[0, 0, 0]", medium="air", cd=1.2, T=0.6, dt_out=0.05):
    text = FREE.format(zeta=zeta, E=E, M=M, g=g, medium=medium, cd=cd, T=T, dt_out=dt_out) + extra
    return spec.from_dict(tomllib.loads(text))


def history(name, sc, **settings):
    """Tip angle [rad] at every output time after t = 0, and the last observation."""
    trace = simulate(sc, name, settings)
    return np.array([f["tip_angle_rad"] for f in trace.frames[1:]]), observed(trace.final)


def test_chain_links_have_friction_one_so_that_bullets_product_is_the_boxes_mu():
    # pybullet 3.2.7: a changeDynamics call on a link that also sets maxJointVelocity applies its other
    # settings (lateralFriction among them) to the base; the links then kept Bullet's 0.5 (issue 29)
    sc = scenario(BOX_UNDER_TIP.format(mu=0.3), M=1.0, T=0.1)
    with Session(sc, "pybullet_chain", {"links": 6, "dt": 1e-3}) as session:
        b = session.backend
        links = [b.p.getDynamicsInfo(b.body, j, physicsClientId=b.cid) for j in range(-1, 6)]
        box = b.p.getDynamicsInfo(b.boxes[0], -1, physicsClientId=b.cid)
    assert [info[1] for info in links] == [1.0] * 7  # lateral friction
    assert [info[5] for info in links] == [0.0] * 7  # restitution
    assert box[1] == pytest.approx(0.3)


def test_chain_mass_matrix_matches_bullet():
    sc = scenario()
    with Session(sc, "pybullet_chain", {"links": 6, "dt": 1e-3}) as session:
        session.step_to(0.05, observe=False)
        b = session.backend
        b._refresh_inertia()
        ours = b.joint_mass
        bullet = np.array(b.p.calculateMassMatrix(b.body, b.q.tolist(), physicsClientId=b.cid))
    assert np.allclose(ours, bullet, rtol=1e-6, atol=1e-12 * np.abs(bullet).max())


def test_chain_implicit_prediction_matches_bullet_step_in_water():
    # from rest (no Coriolis terms) Bullet's step with the returned torques must land on the
    # predicted end-of-step rates, added mass included, or the implicit damper is not implicit
    sc = scenario(medium="fresh_water", g="[0, 0, -9.81]")
    dt = 1e-3
    with Session(sc, "pybullet_chain", {"links": 8, "dt": dt, "inertia_refresh": 0.0}) as session:
        b = session.backend  # built, not stepped: Bullet's own step is the one under test
        tau = b._torques(0.0)
        straight = np.ones(b.q.size, complex)  # link tangents at rest
        load = b.actuation.moment(0.0, 0.0) + b.kin.link_torques(straight, b.weight_lever)
        predicted = b.lhs_inv @ (dt * load)
        b.p.setJointMotorControlArray(b.body, b.joints, b.p.TORQUE_CONTROL, forces=tau.tolist(),
                                      physicsClientId=b.cid)
        b.p.stepSimulation(physicsClientId=b.cid)
        b._read_state()
    assert np.abs(predicted).max() > 0
    assert np.allclose(b.v, predicted, rtol=1e-6, atol=1e-9 * np.abs(predicted).max())


BOX_UNDER_TIP = """
[[obstacles]]
size = ["20 mm", "40 mm", "20 mm"]
position = ["105 mm", "0 mm", "-13 mm"]
friction = {mu}
"""


@pytest.mark.parametrize("mu, dt", [(0.5, 1e-3)])  # frictionless: test_physics_contract
def test_chain_propped_cantilever_force_with_friction(mu, dt):
    # rest curvature M / EI on a clamped beam whose tip rests on a box: prop force 3 M / (2 L)
    sc = scenario(BOX_UNDER_TIP.format(mu=mu), M=1.0, T=0.5)
    _, obs = history("pybullet_chain", sc, links=10, dt=dt)
    # bending shortens the beam's span and turns the tip, so the tip slides toward the clamp: the
    # friction mu N on the finger points along +x at h / 2 under the centreline, a couple h mu N / 2
    # against M: N = 3 M / (2 L) / (1 + 3 mu h / (4 L)) (pymunk's chain reads the same within 0.2 %)
    length, h = sc.finger.length, sc.finger.thickness
    expected = 1.5 * 1e-3 / length / (1 + 0.75 * mu * h / length)
    assert obs.contact_force_n[2] == pytest.approx(-expected, rel=0.01)
    assert obs.contact_force_n[0] / obs.contact_force_n[2] == pytest.approx(mu, abs=1e-3)  # on the cone


def test_chain_frictional_contact_numpy_path_moves_like_the_kernel(monkeypatch):
    # the held frictional contact (_coulomb) in the compiled torques and in _held_contacts; test_kernels
    # covers the frictionless box only
    import importlib

    if importlib.util.find_spec("numba") is None:
        pytest.skip("numba not installed")
    import trhbench.backends.pybullet as module

    sc = scenario(BOX_UNDER_TIP.format(mu=0.5), M=1.0, T=0.2, dt_out=0.1)
    compiled = simulate(sc, "pybullet_chain", {"links": 10}).final
    monkeypatch.setattr(module, "compiled", lambda function: None)
    monkeypatch.setattr(module, "_coulomb_kernel", None)
    numpy_path = simulate(sc, "pybullet_chain", {"links": 10}).final
    assert numpy_path["tip_angle_rad"] == pytest.approx(compiled["tip_angle_rad"], rel=1e-9)
    assert np.allclose(numpy_path["contact_force_n"], compiled["contact_force_n"], rtol=1e-7, atol=1e-12)
    assert compiled["contact_force_n"][0] / compiled["contact_force_n"][2] == pytest.approx(0.5, abs=1e-3)


def test_chain_buoyant_sag_small_deflection():
    sc = scenario(E=30.0, M=0.0, g="[0, 0, -9.81]", medium="fresh_water", T=0.6)
    _, obs = history("pybullet_chain", sc, links=10, dt=1e-3)
    w = (sc.finger.density - 998.0) * sc.finger.area * 9.81
    sag = w * sc.finger.length**4 / (8 * sc.finger.bending_stiffness)
    assert -obs.z_m[-1] == pytest.approx(sag, rel=0.02)


def first_peak_time(medium: str, cd: float) -> tuple[float, float]:
    """Time of the first tip-angle maximum after a step moment [s], and its overshoot ratio."""
    sc = scenario(zeta=0.0, M=2.0, medium=medium, cd=cd, T=0.3, dt_out=0.001)
    theta, _ = history("pybullet_chain", sc, links=10, dt=5e-4)
    i = int(np.argmax(theta[:250]))
    return (i + 1) * 1e-3, theta[i] / (2e-3 * sc.finger.length / sc.finger.bending_stiffness)


def test_chain_added_mass_and_drag_present():
    # without damping, drag or gravity, a normal added mass m_a slows the whole step response by
    # sqrt(1 + m_a / mu) (exact for a continuum; the strip's rotary inertia is the only deviation)
    sc = scenario(medium="fresh_water")
    ratio = math.sqrt(1 + physics.added_mass_per_length(sc) / sc.finger.mass_per_length)
    t_air, _ = first_peak_time("air", 0.0)
    t_water, overshoot_still = first_peak_time("fresh_water", 0.0)
    _, overshoot_drag = first_peak_time("fresh_water", 1.2)
    assert t_water / t_air == pytest.approx(ratio, rel=0.03)
    assert overshoot_still > 1.5 and overshoot_drag < overshoot_still - 0.08


TWO_BOXES = """
[[obstacles]]
size = ["10 mm", "40 mm", "10 mm"]
position = ["150 mm", "0 mm", "50 mm"]
[[obstacles]]
size = ["10 mm", "10 mm", "10 mm"]
position = ["-50 mm", "0 mm", "0 mm"]
"""


def test_chain_extensor_custom_medium_spec():
    text = """
id = "extensor_custom-v1"
[actuator]
model = "extensor"
pressure = { times = [0.0, 0.3], values = ["0 kPa", "5 kPa"] }
[environment]
gravity = [0, 0, 0]
medium = "custom"
fluid_density = "500 kg/m^3"
fluid_viscosity = "1e-3 Pa*s"
[simulation]
duration = "0.8 s"
""" + TWO_BOXES
    sc = spec.from_dict(tomllib.loads(text))
    _, obs = history("pybullet_chain", sc, links=10, dt=1e-3)
    # theta = L M(theta) / EI on the extensor's range (model.uniform_moment_tip_angle scans past it)
    act, f = actuation.Actuation(sc), sc.finger
    limit = 2 * math.atan(sc.actuator.tube_length / (2 * sc.actuator.tube_radius))
    residual = lambda th: th - f.length * act.moment(0.8, th) / f.bending_stiffness
    grid = np.linspace(0.0, -0.999 * limit, 200)
    first = next(i for i in range(1, grid.size) if residual(grid[i]) < 0)  # the stable branch
    theta = brentq(residual, grid[first], grid[first - 1])
    assert obs.tip_angle_rad == pytest.approx(theta, rel=0.01)
    assert obs.tip_angle_rad < 0 and np.all(obs.contact_force_n == 0)


def test_chain_rejects_out_of_plane_gravity():
    sc = scenario(g="[0, -9.81, 0]")
    with pytest.raises(Unsupported):
        simulate(sc, "pybullet_chain")


# ----------------------------------------------------------------------------- FEM

def test_fem_mesh_volume_and_conformity():
    from trhbench.backends.pybullet import strip_tet_mesh

    points, tets = strip_tet_mesh(0.1, 0.02, 0.006, 4, 2, 3)
    p = points[tets]
    vol = np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0]) / 6
    assert np.all(vol > 0) and vol.sum() == pytest.approx(0.1 * 0.02 * 0.006, rel=1e-12)
    faces = np.sort(np.concatenate([tets[:, [0, 1, 2]], tets[:, [0, 1, 3]], tets[:, [0, 2, 3]], tets[:, [1, 2, 3]]]), axis=1)
    _, count = np.unique(faces, axis=0, return_counts=True)
    boundary = 2 * (4 * 2 + 4 * 3 + 2 * 3) * 2  # two triangles per boundary quad
    assert np.all(count <= 2) and np.sum(count == 1) == boundary


def test_fem_fluid_loads_unsupported():
    sc = scenario(M=0.0, medium="fresh_water")
    with pytest.raises(Unsupported, match="drag and added mass"):
        simulate(sc, "pybullet_fem")


def test_fem_tip_couple_bends_a_circular_arc_locked_stiff():
    # the cap's couple is a uniform moment: the centreline is an arc of curvature theta / L; linear
    # tets lock, so theta stays below M L / EI and grows under refinement
    sc = scenario(M=5.0, zeta=1.0, T=0.4, dt_out=0.1)
    f = sc.finger
    arc = 5e-3 * f.length / f.bending_stiffness
    angles = []
    for nx in (5, 10):
        tips, obs = history("pybullet_fem", sc, elements_length=nx, elements_thickness=1)
        assert abs(tips[-1] - tips[-2]) < 0.1 * tips[-1], "settled (the locked mode is lightly damped)"
        r, residual = circle_fit(obs.x_m, obs.z_m)
        assert residual < 1e-3 * f.length
        assert f.length / r == pytest.approx(tips[-1], rel=0.05)
        angles.append(tips[-1])
    assert 0 < angles[0] < angles[1] < arc


def test_fem_sag_stiffens_less_when_refined():
    # linear tets lock in bending: the sag grows toward the elastica's under refinement, from below
    sc = scenario(M=0.0, g="[0, 0, -9.81]", T=0.3, dt_out=0.1)
    ref = model.equilibrium(sc, 0.3).z[-1]
    sags = []
    for shape in ((5, 1, 1), (10, 1, 2)):
        _, obs = history("pybullet_fem", sc, elements_length=shape[0], elements_width=shape[1],
                         elements_thickness=shape[2])
        assert obs.s_m[-1] == pytest.approx(sc.finger.length) and obs.contact_force_n is None
        sags.append(obs.z_m[-1])
    assert ref < sags[1] < sags[0] < 0


def test_circle_fit_of_an_arc():
    phi = np.linspace(0.1, 2.0, 9)
    r, residual = circle_fit(0.3 + 0.05 * np.cos(phi), -0.2 + 0.05 * np.sin(phi))
    assert r == pytest.approx(0.05, rel=1e-12) and residual < 1e-12
    _, bent = circle_fit([0, 1, 2, 3], [0, 0, 0, 1])  # not an arc: a visible residual
    assert bent > 0.05


def test_fem_reports_no_force_with_friction():
    # the held box's reading broke Coulomb's bound with friction (measured), so none is reported
    box = """
[[obstacles]]
shape = "box"
size = ["20 mm", "40 mm", "20 mm"]
position = ["50 mm", "0 mm", "-40 mm"]
friction = 0.5
"""
    trace = simulate(scenario(box, M=0.0, T=0.1, dt_out=0.1), "pybullet_fem",
                     {"elements_length": 5, "elements_thickness": 1}, times=[0.01])
    assert trace.final["contact_force_n"] is None
    assert any("contact force not reported with friction" in n for n in trace.notes)


KNIFE_EDGE = """
[[obstacles]]
size = ["2 mm", "40 mm", "10 mm"]
position = ["{x} mm", "0 mm", "-8.001 mm"]
friction = 0.3
"""


def test_chain_knife_edge_prop_with_friction_within_3_percent():
    # a 2 mm wide box 1 um under the straight finger, its far edge at a = L - 2 mm: R = 3 M / (2 a) in
    # small deflection; friction 0.3 on the sliding face shifts it by at most 3 mu h / (4 a) = 1.7 %
    length = 0.1
    sc = scenario(KNIFE_EDGE.format(x=length * 1e3 - 3), M=1.0, T=0.5)
    _, obs = history("pybullet_chain", sc, links=20)
    expected = 1.5 * 1e-3 / (length - 0.002)
    assert -obs.contact_force_n[2] == pytest.approx(expected, rel=0.03)
    # the face slides over the edge at mu along the finger's normal there, which the bend tilts by less
    # than the tip angle (as pymunk's test_knife_edge_prop_carries_the_reaction_less_the_friction_couple)
    tilt = abs(obs.tip_angle_rad)
    assert abs(obs.contact_force_n[0] / obs.contact_force_n[2] - 0.3) <= tilt + 1e-3
