"""The general contact reference (trhbench.contact) against closed forms and an independent solver."""
import math
import time

import numpy as np
import pytest
from scipy.integrate import solve_bvp

from conftest import moment_scenario
from trhbench import contact, model, spec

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
    mu = model.Actuation(scenario).moment(0.0, 0.0) * L / EI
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
    sc = spec.load("scenarios/grasp_cube.toml")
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
