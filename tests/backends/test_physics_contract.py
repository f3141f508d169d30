"""One physics contract over the registry: every backend on three independent checks.

(a) arc: a uniform moment M with gravity off bends the finger into a circular arc, tip angle
    theta = M L / EI (`model.uniform_moment_tip_angle`);
(b) propped: a clamped finger whose tip rests on a frictionless box carries the small-deflection
    prop reaction R = 3 M / (2 a) under a tip moment, w (6 L^2 - 4 L a + a^2) / (8 a) under its net
    weight w per length (3 w L / 8 at a = L), a the contact's distance from the clamp;
(c) unshipped: an extensor in a custom fluid with tilted gravity and two boxes, unlike every shipped
    scenario, gives finite output (or the backend refuses it with `Unsupported` and a reason);
(d) propped_friction: (b) on a knife edge with friction 0.3 under a non-default finger, away from the
    tip: the reaction 3 M / (2 a) still, within the Coulomb cone about the finger's tilted normal.

TOLERANCES holds, per backend, the cases (scenario, coarse settings) and the bounds; the values are
those the engine's own test files asserted before this contract replaced their copies. A backend
added to the registry without an entry fails `test_every_backend_has_an_entry`.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from trhbench.testing.scenarios import make
from trhbench.backends import registry
from trhbench.backends.base import Unsupported
from trhbench.metrics import curvature_profile
from trhbench.reference import model
from trhbench.run.simulate import simulate
from trhbench.spec import output_times


def ramp(value: str, ramp_s: float, end_s: float) -> str:
    """A moment schedule: 0 at t = 0, `value` from ramp_s to end_s."""
    return f'{{ times = [0.0, {ramp_s}, {end_s}], values = ["0 N*m", "{value}", "{value}"] }}'


def arc_tip_moment(theta: float):
    """The moment [N*m] that bends the scenario's finger into an arc of tip angle theta [rad]."""
    return lambda f: f"{f.bending_stiffness * theta / f.length} N*m"


def sink_moment(depth_m: float):
    """The moment [N*m] whose free tip would sink depth_m = M L^2 / (2 EI) [m]: small deflection."""
    return lambda f: f"{2 * f.bending_stiffness * depth_m / f.length**2} N*m"


def _slope() -> float:
    """1.05 x the tip slope |w| L^3 / (48 EI) of the default finger in air [rad]: the contact
    normal at the box edge is tilted by at most that, which bounds |F_x| / |F_z|."""
    sc = scenario(load="weight")
    return 1.05 * abs(model.net_weight_per_length(sc)[2]) * sc.finger.length**3 / (48 * sc.finger.bending_stiffness)


def scenario(finger=None, moment="0 N*m", zeta=None, duration=0.3, interval=0.05, load="moment", box=None,
             friction=0.0):
    """A constant_moment case, gravity off unless load = "weight" (then the moment is 0).

    moment : a quantity string, a schedule table, or (function of the finger, ramp time [s]).
    friction : Coulomb coefficient of the box.
    """
    finger_lines = "".join(f"{k} = {v}\n" for k, v in (finger or {}).items())
    if zeta is not None:
        finger_lines += f"damping_ratio = {zeta}\n"
    if isinstance(moment, tuple):  # the finger decides the moment: probe it first
        value, ramp_s = moment
        probe = make(f"[finger]\n{finger_lines}[actuator]\nmodel = \"constant_moment\"\nmoment = \"0 N*m\"\n")
        moment = ramp(value(probe.finger), ramp_s, max(1.0, duration))
    elif not moment.startswith("{"):
        moment = f'"{moment}"'
    if load == "weight":
        moment, gravity = '"0 N*m"', "[0, 0, -9.81]"
    else:
        gravity = "[0, 0, 0]"
    body = f"[finger]\n{finger_lines}[actuator]\nmodel = \"constant_moment\"\nmoment = {moment}\n"
    body += f"[environment]\ngravity = {gravity}\n"
    if box:
        size, position = box
        body += f"[[obstacles]]\nsize = {list(size)}\nposition = {list(position)}\nfriction = {friction}\n".replace("'", '"')
    return make(body, duration=f"{duration} s", interval=f"{interval} s")


SLOPE = _slope()

# The per-backend table. Keys of a case:
#   settings, quick (use the backend's quick settings first), scenario (finger, moment, duration [s],
#   interval [s], zeta (default the spec's 0.2), box, load) and the bounds:
# arc: tip (relative tip-angle error), tip_position (tip within this x L of the arc's tip),
#   shape (every point within this x L of the arc point at its arclength), radial (every point's
#   distance from the arc's centre within this relative error of the radius), curvature (relative
#   error of the centreline's discrete curvature against theta / L)
# propped: force (relative error of -F_z), contact (range of a [m from the clamp], default L),
#   tangential (|F_x|, |F_y| over |F_z|), tip_held (|z_tip| [m])
# propped_friction: the keys of propped on `knife` (tangential: the Coulomb cone); marks: pytest marks
# unshipped: unsupported (regex of the refusal) or note (text a note must contain)
BOX_13 = (("40 mm", "40 mm", "20 mm"), ("115 mm", "0 mm", "-13.001 mm"))  # top 1 um under the finger
BOX_8 = (("10 mm", "40 mm", "10 mm"), ("105 mm", "0 mm", "-8.001 mm"))  # edge where the tip rounds off


KNIFE_BOX = (("2 mm", "40 mm", "10 mm"), ("72.5 mm", "0 mm", "-7.501 mm"))  # top 1 um under a 5 mm finger


def knife(duration=0.6, zeta=1.0, finger=(), box=KNIFE_BOX, **kw) -> dict:
    """Scenario keywords of (d): a 2 mm edge at a = 72.5 mm, its top 1 um under an 80 mm x 5 mm finger.

    Not the default 100 mm x 6 mm finger, which every setting was chosen on; the edge lies between the
    nodes of the 16- and 8-element beams below (5 and 10 mm apart). The moment, ramped over 0.1 s,
    would sink the free tip M L^2 / (2 EI) = 2.6 mm: small deflection. Coulomb slip at the finger's
    face (h / 2 under its axis) adds the couple mu R h / 2, so R is 1 / (1 + 3 mu h / (4 a)), 1.5 %,
    under 3 M / (2 a) where the face slides; within the 3 % bound.
    """
    finger = {"length": '"80 mm"', "thickness": '"5 mm"', **dict(finger)}
    return dict(finger=finger, moment=ramp("0.5 mN*m", 0.1, 1.0), box=box, friction=0.3, duration=duration,
                zeta=zeta, **kw)


KNIFE_CONTACT = (0.0715, 0.0735)  # (m) the edge's extent from the clamp

TOLERANCES = {
    "analytic": {
        "arc": [dict(settings={}, scenario=dict(moment="5 mN*m", duration=0.3), tip=1e-6, shape=1e-6)],
        # measured 1.7e-4 under 3 M / (2 L): the elastica's own departure from small deflection
        "propped": [dict(settings={}, scenario=dict(moment="1 mN*m", box=BOX_13, duration=1.0, interval=0.5),
                         force=1e-3, tangential=1e-9)],
        # refused: "friction at a box edge or corner is not modelled by the reference"
        "propped_friction": [],
        "unshipped": dict(settings={}),  # the reference now resolves Coulomb friction
    },
    "lagrangian": {  # dynamic: settled after 2 s
        "arc": [dict(settings={}, scenario=dict(moment="5 mN*m", duration=2.0, interval=0.1), tip=1e-6, shape=1e-6)],
        "propped": [],  # no contact: refused in (c)
        "propped_friction": [],  # no contact
        "unshipped": dict(settings={}, unsupported="no contact"),
    },
    "mujoco_rod": {
        "arc": [dict(settings={"n_elements": 16, "dt": 4e-3}, scenario=dict(moment="20 mN*m", duration=2.0, interval=0.01),
                     tip=0.01, tip_position=0.02, curvature=0.03)],
        "propped": [dict(settings={"n_elements": 8}, scenario=dict(moment="1 mN*m", box=BOX_13, duration=2.0, interval=0.01),
                         force=0.02, tangential=6e-8)],  # 1e-9 N over the largest |F_z| the force bound admits
        # measured -F_z -0.8 % under R at the edge's far end (the finger rests there), |F_x| / |F_z| 0.016
        # (the tilted normal: the soft friction has crept to 0 by 1 s); +29 % every other step with the
        # pyramidal cone (docs/backends/mujoco.md)
        "propped_friction": [dict(settings={"n_elements": 8}, force=0.03, scenario=knife(duration=1.0))],
        "unshipped": dict(quick=True),
    },
    "mujoco_chain": {
        "arc": [dict(settings={"n_links": 8}, scenario=dict(moment="20 mN*m", duration=2.0, interval=0.01),
                     tip=1e-3, tip_position=0.02, curvature=0.01)],
        "propped": [dict(settings={"n_links": 10}, scenario=dict(moment="1 mN*m", box=BOX_13, duration=2.0, interval=0.01),
                         force=0.02, tangential=6e-8)],
        # measured +0.1 % over R at the edge's far end (the finger rests there), |F_x| / |F_z| 0.013
        "propped_friction": [dict(settings={"n_links": 10}, force=0.03, scenario=knife(duration=1.0))],
        "unshipped": dict(quick=True),
    },
    "exudyn_beam": {
        "arc": [dict(settings={"element": e, "solver": s, "n_elements": 16}, tip=tol, tip_position=max(tol, 1e-3),
                     scenario=dict(moment=ramp("12 mN*m", 0.3, 1.0), duration=1.0))
                for e, s, tol in (("ancf", "static", 1e-4), ("beam2d", "static", 1e-4), ("ancf", "dynamic", 5e-3))],
        # the finger rests on the box's edge at 97 mm, not on its tip (the analytic reference: -0.05339 N, and
        # F_x / F_z 0.024 from the tilted normal); measured -0.6 % of that, -5.1 % with node spheres alone
        "propped": [dict(settings={"solver": "static", "n_elements": 16}, force=0.01, tangential=SLOPE,
                         contact=(0.097, 0.1),
                         scenario=dict(load="weight", duration=0.02, interval=0.01,
                                       box=(("20 mm", "40 mm", "20 mm"), ("107 mm", "0 mm", "-13 mm"))))],
        # dynamic (statics has no friction); measured -1.4 % at the edge's far end, the friction couple
        # (frictionless +0.1 %), |F_x| / |F_z| 0.316 (slipping); with node spheres alone it was -25 %
        "propped_friction": [dict(settings={}, force=0.03, scenario=knife())],
        "unshipped": dict(quick=True),
    },
    "pybullet_chain": {
        "arc": [dict(settings={"links": 10, "dt": 1e-3}, scenario=dict(moment="5 mN*m", duration=0.6, zeta=1.0),
                     tip=2e-3, shape=2e-3)],
        "propped": [dict(settings={"links": 10, "dt": dt}, force=0.02, tangential=0.99e-3,  # 1.01e-3 R over 1.02 R
                         scenario=dict(moment="1 mN*m", duration=0.5, zeta=1.0,
                                       box=(("20 mm", "40 mm", "20 mm"), ("105 mm", "0 mm", "-13 mm"))))
                    for dt in (1e-3, 2e-3)],
        # measured +0.3 % at the edge's far end, |F_x| / |F_z| 0.16
        "propped_friction": [dict(settings={"links": 10, "dt": 1e-3}, force=0.03, scenario=knife())],
        "unshipped": dict(quick=True),
    },
    "pybullet_fem": {
        "arc": [],  # linear tets lock in bending: test_pybullet checks the arc and its refinement
        # the support's top one collision margin (h / 20) under the finger; measured -5 % under the tip
        # couple (FEM shear and locking), +5 % under the weight (Bullet's equal node masses)
        "propped": [dict(settings={"elements_length": 10, "elements_thickness": 1}, force=0.1, tangential=1e-3,
                         tip_held=1e-5, scenario=dict(load=load, moment="5 mN*m", duration=0.6, interval=0.1, zeta=1.0,
                                                      box=(("2.5 mm", "40 mm", "20 mm"), ("100 mm", "0 mm", "-13.3 mm"))))
                    for load in ("moment", "weight")],
        # unsupported: with friction the held box's reading never settled (0.85-1.49 x 3M/(2L), |F_y| up to
        # 0.12 |F_z|, measured), so the backend reports no force and its note says why
        "propped_friction": [dict(settings={"elements_length": 10, "elements_thickness": 1}, force=0.03,
                                  scenario=knife(),
                                  marks=[pytest.mark.xfail(strict=True, reason="contact force unsupported with friction")])],
        "unshipped": dict(quick=True, unsupported="drag and added mass"),
    },
    "drake_fem": {
        "arc": [],  # linear tets lock in bending (0.28-0.58 of M L / EI): test_drake checks the arc's refinement
        # the box's top 1 um under the finger, no collision margin; measured -2.2 % under the tip couple,
        # +7.0 % under the weight (FEM shear and locking), |F_t| / |F_z| 1.5e-5 and 2.5e-3, tip within 13 um
        "propped": [dict(settings={"elements_length": 10, "elements_thickness": 1}, force=0.1, tangential=5e-3,
                         tip_held=5e-5, scenario=dict(load=load, moment="5 mN*m", duration=0.6, interval=0.1, zeta=1.0,
                                                      box=BOX_13))
                    for load in ("moment", "weight")],
        # measured -2.1 % at the edge's far end (10 x 1 x 1 hexahedra: -6.4 %, locking; 40 x 1 x 4: -1.2 %),
        # |F_x| / |F_z| 0.30, |F_y| / |F_z| 0.026 (the Kuhn mesh is not symmetric in y)
        "propped_friction": [dict(settings={"elements_length": 20, "elements_thickness": 2}, force=0.03,
                                  scenario=knife())],
        "unshipped": dict(quick=True, unsupported="drag and added mass"),
    },
    "taichi_mpm": {
        # the grid clamp smears the root over half a cell dx = h / 4: shape within dx / 2 = L / 40
        "arc": [dict(settings={"cells_per_thickness": 4}, tip=0.025, shape=0.025,
                     scenario=dict(finger=dict(length=0.05, thickness=0.01), zeta=0.5, duration=0.12, interval=0.01,
                                   moment=(arc_tip_moment(math.pi / 2), 0.05)))],
        "propped": [dict(settings={"cells_per_thickness": 3}, force=0.05, tangential=0.05,
                         scenario=dict(finger=dict(length=0.06, thickness=0.006), zeta=0.5, duration=0.25,
                                       interval=0.01, moment=(sink_moment(0.003), 0.05),
                                       box=(("20 mm", "40 mm", "20 mm"), ("65 mm", "0 mm", "-13 mm"))))],
        # point contacts at the surface particles: the 2 mm edge (1.2 cells of dx = h / 3) measured -1.0 %
        # against its far end, |F_x| / |F_z| 0.26. The grid boundary refuses it (measured there: no force
        # frictionless, 0.61 R with friction)
        "propped_friction": [dict(settings={"cells_per_thickness": 3}, force=0.03, scenario=knife()),
                             dict(settings={"cells_per_thickness": 3, "contact": "grid"}, scenario=knife(),
                                  unsupported="under 2 grid cells")],
        "unshipped": dict(settings={"cells_per_thickness": 3}, note="drag"),
    },
    "pymunk": {
        "arc": [dict(settings={"n_links": 10}, scenario=dict(moment="5 mN*m", duration=0.4, interval=0.02, zeta=1.0),
                     tip=2e-3, radial=2e-3)],
        "propped": [dict(settings={"n_links": 20}, force=0.03, tangential=SLOPE,
                         scenario=dict(load="weight", box=BOX_8, duration=0.5, interval=0.02, zeta=1.0))],
        # measured -1.6 % at the edge's far end, |F_x| / |F_z| 0.315
        "propped_friction": [dict(settings={"n_links": 20}, force=0.03, scenario=knife())],
        "unshipped": dict(settings={"n_links": 8, "dt": 2e-3}, note="outside the finger's width"),
    },
    "pyelastica": {
        "arc": [dict(settings={"n_elements": 12}, scenario=dict(moment="5 mN*m", duration=0.4, zeta=0.5),
                     tip=3e-3, radial=3e-3)],
        "propped": [dict(settings={"n_elements": 16}, force=0.03, tangential=SLOPE,
                         scenario=dict(load="weight", box=BOX_8, duration=0.3, zeta=1.0))],
        # measured -0.4 % at the edge's far end, |F_x| / |F_z| 0.014
        "propped_friction": [dict(settings={"n_elements": 16}, force=0.03, scenario=knife())],
        "unshipped": dict(settings={"n_elements": 8}, note="outside the finger's width"),
    },
    "calculix": {
        "arc": [dict(settings={"elements_length": 20, "elements_width": 2, "elements_thickness": 2, "solve_times": 1},
                     scenario=dict(moment="15 mN*m", duration=1.0, finger=dict(poisson_ratio=0.0)),
                     tip=0.01, tip_position=0.01)],  # nu = 0: a solid in pure bending is the beam
        "propped": [dict(settings={"elements_length": 20, "elements_width": 2, "elements_thickness": 2,
                                   "solve_times": 1},
                         force=0.03, tangential=0.05, contact=(0.099, 0.1),  # on the last 1 mm
                         scenario=dict(load="weight", duration=1.0, finger=dict(poisson_ratio=0.0, tip=f'"{tip}"'),
                                       box=(("20 mm", "40 mm", "20 mm"), ("109 mm", "0 mm", "-13 mm"))))
                    for tip in ("square", "rounded")],
        # measured +0.3 % at the edge's far end, |F_x| / |F_z| 0.300
        "propped_friction": [dict(settings={"elements_length": 20, "elements_width": 2, "elements_thickness": 2,
                                            "solve_times": 1}, force=0.03,
                                  scenario=knife(duration=1.0, finger={"poisson_ratio": 0.0}))],
        "unshipped": dict(quick=True),
    },
    "genesis_fem": {
        "arc": [],  # linear tets lock in bending: test_genesis checks the muscle moment against C3D4 on the same mesh
        "propped": [],  # no contact force to read (Genesis keeps none): test_genesis checks that the box holds the tip
        "propped_friction": [],  # friction on the obstacles is refused: see (c)
        "unshipped": dict(quick=True, unsupported="fluid drag"),
    },
}


UNSHIPPED = """
[finger]
length = "80 mm"
[actuator]
model = "extensor"
pressure = { times = [0, 0.05], values = ["0 kPa", "5 kPa"] }
[environment]
gravity = ["2 m/s^2", "0 m/s^2", "-9 m/s^2"]
medium = "custom"
fluid_density = "1100 kg/m^3"
fluid_viscosity = "0.01 Pa*s"
[[obstacles]]
size = ["20 mm", "40 mm", "20 mm"]
position = ["60 mm", "0 mm", "30 mm"]
friction = 0.5
[[obstacles]]
size = ["10 mm", "10 mm", "10 mm"]
position = ["50 mm", "80 mm", "-20 mm"]
"""


def cases(check: str):
    """pytest params (backend, case) for one check, skipping backends that are not installed."""
    out = []
    for name in registry.BACKENDS:
        entries = TOLERANCES.get(name, {}).get(check, [])
        for i, case in enumerate(entries if isinstance(entries, list) else [entries]):
            lacking = registry.missing(name)
            marks = [pytest.mark.skip(reason=f"not installed: {', '.join(lacking)}")] if lacking else []
            marks += case.get("marks", []) if isinstance(case, dict) else []
            out.append(pytest.param(name, case, id=f"{name}-{i}", marks=marks))
    return out


def run(name: str, case: dict, sc):
    """The case's trace (quick settings first where the case asks for them)."""
    return simulate(sc, name, case.get("settings", {}), quick=case.get("quick", False))


def arrays(frame: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return tuple(np.asarray(frame[k], float) for k in ("s_m", "x_m", "z_m"))


def test_every_backend_has_an_entry():
    assert set(registry.BUILTIN) <= set(TOLERANCES), "add the new backend's cases to TOLERANCES"
    for name, entry in TOLERANCES.items():  # a check without a key would pass by having no case
        assert {"arc", "propped", "propped_friction", "unshipped"} <= set(entry), name


@pytest.mark.parametrize("name, case", cases("arc"))
def test_uniform_moment_gives_the_circular_arc(name, case):
    sc = scenario(**case["scenario"])
    last = run(name, case, sc).final
    L = sc.finger.length
    theta = model.uniform_moment_tip_angle(sc, sc.simulation.duration)
    s, x, z = arrays(last)
    radius = L / theta
    assert last["tip_angle_rad"] == pytest.approx(theta, rel=case["tip"])
    if "tip_position" in case:
        tip = (radius * math.sin(theta), -radius * (1 - math.cos(theta)))
        assert math.hypot(x[-1] - tip[0], z[-1] - tip[1]) < case["tip_position"] * L
    if "shape" in case:
        arc = radius * np.sin(s / radius), -radius * (1 - np.cos(s / radius))
        assert np.max(np.hypot(x - arc[0], z - arc[1])) < case["shape"] * L
    if "radial" in case:
        assert np.max(np.abs(np.hypot(x, z + radius) / radius - 1)) < case["radial"]
    if "curvature" in case:
        _, kappa = curvature_profile(x, z)
        assert np.allclose(kappa, theta / L, rtol=case["curvature"])


def prop_reaction(sc, a: float) -> float:
    """Small-deflection prop reaction [N] at distance a [m] from the clamp."""
    L = sc.finger.length
    if np.any(sc.environment.gravity):
        w = -model.net_weight_per_length(sc)[2]
        return w * (6 * L**2 - 4 * L * a + a**2) / (8 * a)
    return 1.5 * model.Actuation(sc).moment(sc.simulation.duration, 0.0) / a


@pytest.mark.parametrize("name, case", cases("propped"))
def test_propped_cantilever_reaction(name, case):
    sc = scenario(**case["scenario"])
    last = run(name, case, sc).final
    near, far = case.get("contact", (sc.finger.length, sc.finger.length))
    force = np.asarray(last["contact_force_n"], float)
    # R decreases with a: the nearest possible contact bounds it from above, the farthest from below
    assert (1 - case["force"]) * prop_reaction(sc, far) < -force[2] < (1 + case["force"]) * prop_reaction(sc, near)
    assert max(abs(force[0]), abs(force[1])) <= case["tangential"] * abs(force[2])
    if "tip_held" in case:
        assert abs(last["z_m"][-1]) < case["tip_held"], "the support holds the tip"


def friction_cone(sc, mu: float, a: float) -> float:
    """Largest |F_t| / |F_n| [1] of a Coulomb contact whose normal is tilted by 1.1 x the propped
    finger's slope M a / (4 EI) at a [m]."""
    slope = math.tan(1.1 * model.Actuation(sc).moment(sc.simulation.duration, 0.0) * a
                     / (4 * sc.finger.bending_stiffness))
    return (mu + slope) / (1 - mu * slope)


@pytest.mark.parametrize("name, case", cases("propped_friction"))
def test_propped_reaction_on_a_frictional_knife_edge(name, case):
    sc = scenario(**case["scenario"])
    if "unsupported" in case:
        with pytest.raises(Unsupported, match=case["unsupported"]):
            run(name, case, sc)
        return
    last = run(name, case, sc).final
    near, far = case.get("contact", KNIFE_CONTACT)
    assert last["contact_force_n"] is not None, "the backend reports the contact force"
    force = np.asarray(last["contact_force_n"], float)
    assert (1 - case["force"]) * prop_reaction(sc, far) < -force[2] < (1 + case["force"]) * prop_reaction(sc, near)
    bound = case.get("tangential", friction_cone(sc, sc.obstacles[0].friction, far))
    assert max(abs(force[0]), abs(force[1])) <= bound * abs(force[2])


@pytest.mark.parametrize("name, case", cases("unshipped"))
def test_unshipped_spec_gives_finite_output(name, case):
    sc = make(UNSHIPPED, duration="0.1 s", interval="0.05 s")
    if "unsupported" in case:
        with pytest.raises(Unsupported, match=case["unsupported"]):
            run(name, case, sc)
        return
    trace = run(name, case, sc)
    assert len(trace.frames) == len(output_times(sc)) + 1  # t = 0 and every output time
    for f in trace.frames:  # simulate refuses non-finite states; this says what is recorded
        assert all(np.all(np.isfinite(v)) for v in arrays(f))
        assert f["contact_force_n"] is None or len(f["contact_force_n"]) == 3
    s, x, z = arrays(trace.final)
    tip = trace.final["tip_angle_rad"]
    tip = math.atan2(z[-2] - z[-1], x[-1] - x[-2]) if tip is None else tip
    assert tip < 0, "the extensor curls toward +z"
    if trace.final["contact_force_n"] is None:
        assert any("contact force" in n for n in trace.notes), "a missing contact force is explained"
    if "note" in case:
        assert any(case["note"] in n for n in trace.notes)
