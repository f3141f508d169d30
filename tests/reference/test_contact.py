"""The general contact reference (trhbench.reference.contact) against closed forms and an independent solver."""
import math
import time
import tomllib

import numpy as np
import pytest
from scipy.integrate import solve_bvp

from trhbench import spec
from trhbench.physics import actuation
from trhbench.reference import contact, model
from trhbench.testing.scenarios import moment_scenario

# a box below and behind the finger's path whose top +x edge (x = 40 mm, z = -15 mm) the body meets
EDGE_BOX = "[[obstacles]]\nsize = [0.03, 0.04, 0.04]\nposition = [0.025, 0, -0.035]\n"
EDGE = (0.040, -0.015)


def support(x_edge, gap, width=1e-3):
    """A narrow support below the finger whose top +x edge is at x_edge [m], `gap` [m] below its surface."""
    top = -0.003 - gap
    return f"[[obstacles]]\nsize = [{width}, 0.04, 0.01]\nposition = [{x_edge - width / 2}, 0, {top - 0.005}]\n"


def segmentwise_bvp(scenario, corner):
    """Independent solution of a single frictionless body contact on a box edge (gravity off, constant M).

    solve_bvp on the clamped part [0, s_c] under a point force F = F_n (cos psi, sin psi) at s_c and
    the end moment M: phi' = kappa, EI kappa' = -(t x F); at s_c: EI kappa = M, the centreline h/2
    from the edge along F's direction, F normal to the finger. Beyond s_c the finger is a free arc of
    curvature M / EI. Returns (tip angle [rad], force of the finger on the box, world (x, z) [N])."""
    f = scenario.finger
    L, EI, r = f.length, f.bending_stiffness, f.thickness / 2 / f.length
    mu = actuation.Actuation(scenario).moment(0.0, 0.0) * L / EI
    cu, cv = corner[0] / L, -corner[1] / L

    def rhs(sig, y, p):
        sc, fn, psi = p
        fu, fv = fn * math.cos(psi), fn * math.sin(psi)
        return sc * np.vstack([y[1], -(np.cos(y[0]) * fv - np.sin(y[0]) * fu), np.cos(y[0]), np.sin(y[0])])

    def bc(ya, yb, p):
        sc, fn, psi = p
        return np.array([ya[0], ya[2], ya[3], yb[1] - mu, yb[2] - cu - r * math.cos(psi),
                         yb[3] - cv - r * math.sin(psi), math.cos(psi - yb[0])])

    sig = np.linspace(0, 1, 101)
    k0, s0 = 1.6, 0.45  # rough arc through the edge: curvature 1.6 / L, contact near mid-length
    y0 = np.vstack([k0 * s0 * sig, np.full_like(sig, k0), np.sin(k0 * s0 * sig) / k0, (1 - np.cos(k0 * s0 * sig)) / k0])
    sol = solve_bvp(rhs, bc, sig, y0, p=[s0, 0.5, k0 * s0 - math.pi / 2], tol=1e-10, max_nodes=100000)
    assert sol.success, sol.message
    sc, fn, psi = sol.p
    theta = sol.sol(1.0)[0] + mu * (1 - sc)
    on_box = -fn * np.array([math.cos(psi), -math.sin(psi)]) * EI / L**2
    return theta, on_box


def test_the_tip_on_face_cases_give_the_same_answer():
    sc = spec.load("grasp_cube")
    exact = model.equilibrium(sc, sc.simulation.duration)  # the solve_bvp tip-on-face reference
    general = contact.equilibrium(sc, sc.simulation.duration)
    assert exact.contact.startswith("tip on top face")
    assert general.tip_angle == pytest.approx(exact.tip_angle, rel=1e-3)
    assert np.linalg.norm(general.contact_force) == pytest.approx(np.linalg.norm(exact.contact_force), rel=1e-3)


@pytest.mark.parametrize("gap", [1e-4, 3e-4])
def test_propped_cantilever_reaction_is_three_halves_m_over_a(gap):
    # a cantilever of length a under its end moment M, propped at a: P = 3 EI / a^3 (M a^2 / 2EI - g)
    m, a = 2e-4, 0.09
    sc = moment_scenario(f"{m} N*m", obstacles=support(a, gap))
    shape = model.equilibrium(sc, 0.3)  # the tip-on-face model cannot: QuasiStatic falls back
    expected = 1.5 * m / a - 3 * sc.finger.bending_stiffness * gap / a**3
    assert "edge" in shape.contact
    assert -shape.contact_force[2] == pytest.approx(expected, rel=5e-3)


def test_large_deflection_body_contact_matches_segmentwise_bvp():
    sc = moment_scenario("20 mN*m", obstacles=EDGE_BOX)
    theta, force = segmentwise_bvp(sc, EDGE)
    shape = model.equilibrium(sc, 0.3)
    assert math.degrees(theta) > 90  # large deflection
    assert shape.tip_angle == pytest.approx(theta, rel=5e-3)
    assert shape.contact_force[[0, 2]] == pytest.approx(force, rel=5e-3)


def test_body_contact_converges_at_second_order():
    # errors against the independent solution at N, 2N, 4N: observed order of the force and tip angle
    sc = moment_scenario("20 mN*m", obstacles=EDGE_BOX)
    theta, force = segmentwise_bvp(sc, EDGE)
    shapes = [contact.equilibrium(sc, 0.3, n) for n in (25, 50, 100)]
    tip = [abs(s.tip_angle / theta - 1) for s in shapes]
    push = [abs(np.linalg.norm(s.contact_force) / np.linalg.norm(force) - 1) for s in shapes]
    for err in (tip, push):
        order = math.log2(err[0] / err[2]) / 2
        assert 1.7 < order < 2.5


def test_grasp_cube_converges_at_second_order_to_the_exact_tip_contact():
    sc = spec.load("grasp_cube")
    exact = model.equilibrium(sc, sc.simulation.duration).tip_angle
    err = [contact.equilibrium(sc, 1.0, n).tip_angle - exact for n in (50, 100)]
    assert math.log2(err[0] / err[1]) == pytest.approx(2.0, abs=0.1)


def test_discretisation_error_estimate_brackets_the_true_error():
    sc = moment_scenario("20 mN*m", obstacles=EDGE_BOX)
    theta, _ = segmentwise_bvp(sc, EDGE)
    est = contact.discretisation_error(sc, 0.3, n_segments=50)["tip_angle"]
    true_error = est["N"] - theta
    assert abs(est["error_N"] - true_error) < 0.3 * abs(true_error)


def test_contact_opens_when_the_load_is_taken_off():
    # the moment rises into contact, then falls back: the finger leaves the block and is a free arc again
    moment = "{ times = [0, 0.1, 0.2, 0.3], values = ['0 N*m', '20 mN*m', '20 mN*m', '2 mN*m'] }"
    sc = moment_scenario(moment, obstacles=EDGE_BOX)
    path = model.QuasiStatic(sc)
    shapes = [path.step(t) for t in np.linspace(0, 0.3, 31)]
    assert "edge" in shapes[15].contact and shapes[-1].contact == "none"
    assert shapes[-1].tip_angle == pytest.approx(2e-3 * sc.finger.length / sc.finger.bending_stiffness, rel=1e-9)
    assert np.all(shapes[-1].contact_force == 0)


def test_edge_and_tip_contacts_at_once():
    # a second block in front catches the tip while the body rests on the first block's edge
    front = "[[obstacles]]\nsize = [0.02, 0.04, 0.02]\nposition = [0.05, 0, -0.075]\n"
    sc = moment_scenario("30 mN*m", obstacles=EDGE_BOX + front)
    shape = model.equilibrium(sc, 0.3)
    assert "obstacle 0 edge" in shape.contact and "obstacle 1" in shape.contact
    assert np.all(contact_gaps(sc, shape) > -1e-9)


def contact_gaps(sc, shape):
    """Distance of the rounded finger's surface to each box, at the reported nodes [m]."""
    r = sc.finger.thickness / 2
    return np.array([np.min(model._box_distance(b, shape.x, shape.z)) - r for b in model._boxes(sc)])


@pytest.mark.parametrize("name", ["grasp_cube", "wrap_edge", "grasp_cube_friction", "grasp_cube_underwater"])
def test_shipped_contact_scenarios_in_under_ten_seconds(name):
    sc = spec.load(name)
    start = time.perf_counter()
    shape = model.equilibrium(sc, sc.simulation.duration)
    assert time.perf_counter() - start < 10
    assert shape.contact != "none" and np.linalg.norm(shape.contact_force) > 0  # the grasp is made


def test_wrap_edge_is_a_body_contact():
    sc = spec.load("wrap_edge")
    shape = model.equilibrium(sc, sc.simulation.duration)
    assert shape.contact.count("obstacle") == 1 and "edge" in shape.contact and "(tip)" not in shape.contact


# ----------------------------------------------------------------------------- Coulomb friction (issue 17)

LAND = 2.2  # tip angle [rad] of the free arc at which the tip meets the wall
RAMP = "{ times = [0, 0.3], values = ['0 N*m', '30 mN*m'] }"


def wall(mu, length=0.1, radius=0.003):
    """A wall behind the tip whose +x face the free arc's tip (uniform moment) meets at tip angle LAND."""
    u, v = length * math.sin(LAND) / LAND, length * (1 - math.cos(LAND)) / LAND
    return f"[[obstacles]]\nsize = [0.02, 0.04, 0.08]\nposition = [{u - radius - 0.01}, 0, {0.01 - v - 0.04}]\nfriction = {mu}\n"


def landing(scenario):
    """Where the free circular arc's tip meets the wall, scaled (u, v) = (x, -z) / L."""
    return np.array([math.sin(LAND) / LAND, (1 - math.cos(LAND)) / LAND])


def tip_bvp(scenario, tip_bc, n_params, guess_force=(0.0, 0.0)):
    """solve_bvp of the elastica under the final end moment and a tip force of the finger's tip
    (gravity off); `tip_bc(yb, p)` gives the tip conditions, `force(p)` the force on the finger.
    Returns the solution (sigma = s / L; phi, kappa, u, v scaled by L)."""
    f = scenario.finger
    mu = actuation.Actuation(scenario).moment(0.3, 0.0) * f.length / f.bending_stiffness

    def rhs(sig, y, p):
        fu, fv = tip_bc.force(p)
        return np.vstack([y[1], -(np.cos(y[0]) * fv - np.sin(y[0]) * fu), np.cos(y[0]), np.sin(y[0])])

    def bc(ya, yb, p):
        return np.concatenate([[ya[0], ya[2], ya[3], yb[1] - mu], tip_bc(yb, p)])

    sig = np.linspace(0, 1, 101)
    y0 = np.vstack([LAND * sig, np.full_like(sig, LAND), np.sin(LAND * sig) / LAND, (1 - np.cos(LAND * sig)) / LAND])
    sol = solve_bvp(rhs, bc, sig, y0, p=list(guess_force)[:n_params], tol=1e-10, max_nodes=100000)
    assert sol.success, sol.message
    return sol


class Pinned:
    """Tip held at the landing point, free to rotate: the force (Fu, Fv) on the finger is unknown."""

    def __init__(self, anchor):
        self.anchor = anchor

    def __call__(self, yb, p):
        return yb[2:4] - self.anchor

    def force(self, p):
        return p[0], p[1]


class Sliding:
    """Tip on the wall's face u = u_face, pushed by N (1, c) with c = +-mu (friction along +v)."""

    def __init__(self, u_face, c):
        self.u_face, self.c = u_face, c

    def __call__(self, yb, p):
        return np.array([yb[2] - self.u_face])

    def force(self, p):
        return p[0], self.c * p[0]


def on_obstacle(scenario, force_on_finger):
    """Force on the obstacle, world (x, z) [N], from a scaled force on the finger in (u, v)."""
    f = scenario.finger
    fu, fv = force_on_finger
    return -np.array([fu, -fv]) * f.bending_stiffness / f.length**2


def path_contacts(scenario, n_steps=40):
    """ContactPath along the ramp: the final shape and the tip contact at every step with contact."""
    path = contact.ContactPath(scenario)
    seen = []
    for t in np.linspace(0.0, 0.3, n_steps + 1):
        shape = path.step(float(t))
        seen += path.contacts()
    return shape, seen


def test_vanishing_friction_gives_the_frictionless_result():
    text = spec.resolve("grasp_cube").read_text(encoding="utf-8").replace("friction = 0.0", "friction = 1e-9")
    sc = spec.from_dict(tomllib.loads(text))
    frictionless = spec.load("grasp_cube")
    exact = model.equilibrium(frictionless, 1.0)  # solve_bvp, frictionless tip on face
    discrete = contact.equilibrium(frictionless, 1.0)
    rough = model.equilibrium(sc, 1.0)  # QuasiStatic takes the Coulomb path
    assert rough.contact.startswith("Coulomb contact")
    assert rough.tip_angle == pytest.approx(discrete.tip_angle, rel=1e-8)
    assert rough.contact_force == pytest.approx(discrete.contact_force, rel=1e-7, abs=1e-9)
    assert rough.tip_angle == pytest.approx(exact.tip_angle, rel=1e-3)


def test_a_tip_that_must_stick_gives_the_pinned_elastica():
    sc = moment_scenario(RAMP, obstacles=wall(2.0))
    shape, seen = path_contacts(sc)
    assert seen and all(c["state"] == "stick" for c in seen)
    assert all(np.linalg.norm(c["tangential_force"]) < 2.0 * c["normal_force_n"] for c in seen)
    sol = tip_bvp(sc, Pinned(landing(sc)), 2)
    assert shape.tip_angle == pytest.approx(sol.sol(1.0)[0], rel=1e-3)
    assert shape.contact_force[[0, 2]] == pytest.approx(on_obstacle(sc, sol.p), rel=1e-3)


def test_a_tip_that_must_slide_has_the_coulomb_force_throughout():
    mu = 0.3
    sc = moment_scenario(RAMP, obstacles=wall(mu))
    shape, seen = path_contacts(sc)
    sliding = [c for c in seen if c["state"] == "slip"]
    assert len(sliding) == len(seen) > 5
    for c in sliding:
        assert np.linalg.norm(c["tangential_force"]) == pytest.approx(mu * c["normal_force_n"], rel=1e-9)
    u_face = landing(sc)[0]
    # friction opposes the slide: of the two directions, keep the one the tip's displacement opposes
    sols = {c: tip_bvp(sc, Sliding(u_face, c), 1, (0.5,)) for c in (mu, -mu)}
    c, sol = next((c, s) for c, s in sols.items() if c * (s.sol(1.0)[3] - landing(sc)[1]) < 0)
    assert shape.tip_angle == pytest.approx(sol.sol(1.0)[0], rel=1e-3)
    assert shape.contact_force[[0, 2]] == pytest.approx(on_obstacle(sc, (sol.p[0], c * sol.p[0])), rel=1e-3)


# ----------------------------------------------------------------------------- contact geometry (finger.tip, contact_thickness)

def geometry_scenario(tip="rounded", contact_thickness=None, moment="25 mN*m"):
    """A moment ramped over 1 s curls the finger past 90 deg onto a box's top face (gravity off)."""
    finger = {"tip": tip} | ({"contact_thickness": contact_thickness} if contact_thickness else {})
    return spec.from_dict({"id": "geometry-v1", "finger": finger,
                           "actuator": {"model": "constant_moment", "moment": {"times": [0.0, 1.0], "values": ["0 N*m", moment]}},
                           "environment": {"gravity": [0, 0, 0]},
                           "obstacles": [{"size": ["85 mm", "40 mm", "40 mm"], "position": ["22.5 mm", "0 mm", "-88 mm"]}],
                           "simulation": {"duration": "1 s", "output_interval": "0.5 s"}})


def square_tip_bvp(scenario):
    """Independent solution of a square tip pressed on a box's top face by its corner (frictionless,
    gravity off, constant M), by solve_bvp: EI theta' = M - P (x_c - x), x' = cos theta, z' = -sin theta,
    the lower corner (x, z)(L) + r (sin theta_L, cos theta_L) on the face, P (up, on the finger) and
    x_c unknown. Returns (tip angle [rad], P [N])."""
    f, top = scenario.finger, scenario.obstacles[0].position[2] + scenario.obstacles[0].size[2] / 2
    L, EI, r = f.length, f.bending_stiffness, f.collision_radius
    M = actuation.Actuation(scenario).moment(scenario.simulation.duration, 0.0)

    def rhs(s, y, p):
        force, xc = p
        return np.vstack([(M - force * (xc - y[1])) / EI, np.cos(y[0]), -np.sin(y[0])])

    def bc(ya, yb, p):
        force, xc = p
        return np.array([ya[0], ya[1], ya[2], yb[2] + r * math.cos(yb[0]) - top, xc - yb[1] - r * math.sin(yb[0])])

    s = np.linspace(0, L, 201)
    k = 2.0 / L  # rough arc of tip angle 2 rad
    y0 = np.vstack([k * s, np.sin(k * s) / k, -(1 - np.cos(k * s)) / k])
    sol = solve_bvp(rhs, bc, s, y0, p=[0.1, np.sin(2.0) / k], tol=1e-10, max_nodes=100000)
    assert sol.success, sol.message
    return sol.sol(L)[0], sol.p[0]


def test_square_tip_matches_its_corner_contact_bvp():
    sc = geometry_scenario(tip="square")
    shape = contact.equilibrium(sc, 1.0)
    theta, force = square_tip_bvp(sc)
    assert "corner of the square tip on top face" in shape.contact
    assert shape.tip_angle == pytest.approx(theta, abs=1e-4)  # rad
    assert shape.contact_force[2] == pytest.approx(-force, rel=1e-3)  # the finger pushes the box down
    assert abs(shape.contact_force[0]) < 1e-9 * force  # frictionless face: no tangential part


def test_square_and_rounded_tips_differ_by_the_end_cap():
    # the same finger lands with its corner instead of its cap: the two are different physics
    rounded, square = (contact.equilibrium(geometry_scenario(tip=t), 1.0) for t in ("rounded", "square"))
    assert abs(math.degrees(square.tip_angle - rounded.tip_angle)) > 0.5
    assert not math.isclose(np.linalg.norm(square.contact_force), np.linalg.norm(rounded.contact_force), rel_tol=0.05)


def test_contact_thickness_sets_the_contact_radius():
    # the general solver and the solve_bvp tip-on-face model are independent; both must take h_c / 2
    sc = geometry_scenario(contact_thickness="10 mm")
    exact, general = model.equilibrium(sc, 1.0), contact.equilibrium(sc, 1.0)
    assert exact.contact.startswith("tip on top face")
    assert general.tip_angle == pytest.approx(exact.tip_angle, rel=1e-3)
    assert np.linalg.norm(general.contact_force) == pytest.approx(np.linalg.norm(exact.contact_force), rel=1e-3)
    top = sc.obstacles[0].position[2] + sc.obstacles[0].size[2] / 2
    assert exact.z[-1] == pytest.approx(top + 0.005, abs=1e-6)  # the tip's centre h_c / 2 above the face


def test_square_tip_with_friction_is_out_of_the_references_range():
    raw = tomllib.loads("""id = "sq-v1"\n[finger]\ntip = "square"\n[actuator]\nmodel = "constant_moment"\nmoment = { times = [0, 1], values = ["0 N*m", "25 mN*m"] }
[environment]\ngravity = [0, 0, 0]\n[[obstacles]]\nsize = ["85 mm", "40 mm", "40 mm"]\nposition = ["22.5 mm", "0 mm", "-88 mm"]
friction = 0.5\n[simulation]\nduration = "1 s"\noutput_interval = "0.5 s"\n""")
    with pytest.raises(model.ModelRangeError, match="square tip's corner"):
        contact.equilibrium(spec.from_dict(raw), 1.0)
