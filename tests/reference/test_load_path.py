"""The static reference's load path never steps past an obstacle (issue 28).

Cases from the seeded `narrow_support` family (edges 0.5-4 mm, gaps 0-1 mm, supports from 0.4 to
0.9 L, ramps from 0.25 % of the run to 90 %), each checked against an independent solve_bvp of the
propped finger on the support's corner and against the `analytic` backend's own run; plus the
issue's own case, which the fixed 40-step path used to tunnel through.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_bvp

from trhbench import physics, reference, spec
from trhbench.reference import contact, model
from trhbench.run.simulate import simulate
from trhbench.studies import families

SEED = 28
CASES = families.draw("narrow_support", SEED, 6)

PROPPED = {  # the issue's case: M = EI / L, a 4 mm support at 0.9 L, 0.2 mm below the finger
    "id": "propped-v1",
    "finger": {"length": 0.14, "width": 0.016, "thickness": 0.005, "youngs_modulus": 3.4e6,
               "poisson_ratio": 0.45, "density": 1150.0},
    "actuator": {"model": "constant_moment",
                 "moment": {"times": [0, 1.0, 4.0], "values": [0, 0.004047619047619048, 0.004047619047619048]}},
    "environment": {"gravity": [0, 0, 0], "medium": "air"},
    "simulation": {"duration": 4.0, "output_interval": 0.005},
    "obstacles": [{"shape": "box", "size": [0.004, 0.048, 0.01], "position": [0.126, 0.0, -0.0077], "friction": 0.0}],
}


def propped_bvp(scenario, slide=0.0):
    """Independent solution of the finger propped on the support's far top corner (gravity off).

    solve_bvp on the clamped part [0, s_c] under the end moment M and a point force on the finger's
    surface at s_c: N normal to the finger, the centreline h/2 from the corner along it, and
    T = slide N along the finger's tangent t(s_c) (sliding friction), whose offset h/2 from the
    centreline adds the couple -h/2 T to the moment there; beyond s_c a free arc of curvature M / EI.
    Guessed from the small-deflection propped cantilever, EI kappa = M - P (a - s), P = 1.5 M / a;
    the tangent in T is iterated to a fixed point. Returns (tip angle [rad], |N n + T t| [N])."""
    f = scenario.finger
    L, EI, r = f.length, f.bending_stiffness, f.collision_radius / f.length
    mu = scenario.actuator.moment[1][-1] * L / EI
    box = physics.in_plane_boxes(scenario)[0]
    cu, cv = box.x_hi / L, -box.z_hi / L
    force = lambda p, phic: (p[1] * (math.cos(p[2]) + slide * math.cos(phic)), p[1] * (math.sin(p[2]) + slide * math.sin(phic)))

    a = cu
    sig = np.linspace(0, 1, 201)
    p0 = 1.5 * mu / a
    kappa = mu - p0 * a * (1 - sig)
    phi = a * (mu * sig - p0 * a * (sig - sig**2 / 2))
    v = a**2 * (mu * sig**2 / 2 - p0 * a * (sig**2 / 2 - sig**3 / 6))
    y0, params, phic = np.vstack([phi, kappa, a * sig, v]), [a, p0, phi[-1] - math.pi / 2], phi[-1]
    for _ in range(40):
        def rhs(s, y, p, phic=phic):
            fu, fv = force(p, phic)
            return p[0] * np.vstack([y[1], -(np.cos(y[0]) * fv - np.sin(y[0]) * fu), np.cos(y[0]), np.sin(y[0])])

        def bc(ya, yb, p):
            couple = -r * slide * p[1] * math.sin(yb[0] - p[2])  # (-r n) x (T t), n x t = sin(phi_c - psi)
            return np.array([ya[0], ya[2], ya[3], yb[1] - mu - couple, yb[2] - cu - r * math.cos(p[2]),
                             yb[3] - cv - r * math.sin(p[2]), math.cos(p[2] - yb[0])])

        sol = solve_bvp(rhs, bc, sig, y0, p=params, tol=1e-10, max_nodes=200000)
        assert sol.success, sol.message
        y0, params, before, phic = sol.sol(sig), sol.p, phic, sol.sol(1.0)[0]
        if abs(phic - before) < 1e-13:
            break
    sc = sol.p[0]
    return sol.sol(1.0)[0] + mu * (1 - sc), math.hypot(*force(sol.p, phic)) * EI / L**2


@pytest.mark.parametrize("sc", CASES, ids=[c.id for c in CASES])
def test_the_reference_meets_every_drawn_support(sc):
    ref = reference.static(sc)
    assert "problem" not in ref, ref.get("problem")
    assert "obstacle 0 edge" in ref["contact"]
    theta, force = propped_bvp(sc)
    err = ref["error"]
    # the reference's own error estimate, plus the corner's position between two segments (O(ds^2))
    assert ref["contact_force_n"] == pytest.approx(force, rel=2e-3, abs=err["contact_force_n"])
    assert ref["tip_angle_deg"] == pytest.approx(math.degrees(theta), abs=0.02 + err["tip_angle_deg"])


@pytest.mark.parametrize("sc", CASES[:3], ids=[c.id for c in CASES[:3]])
def test_the_reference_agrees_with_the_analytic_backends_run(sc):
    ref = reference.static(sc)
    final = simulate(sc, "analytic").frames[-1]
    assert math.degrees(final["tip_angle_rad"]) == pytest.approx(ref["tip_angle_deg"], abs=1e-3)
    assert np.linalg.norm(final["contact_force_n"]) == pytest.approx(ref["contact_force_n"], rel=1e-4)


def test_the_issues_propped_case_sees_the_support():
    sc = spec.from_dict(PROPPED)
    ref = reference.static(sc)
    f = sc.finger
    m, a, gap = f.bending_stiffness / f.length, 0.126, 0.0002
    closed = 1.5 * m / a - 3 * f.bending_stiffness * gap / a**3  # propped cantilever, support at its centre
    assert "edge" in ref["contact"]
    assert ref["contact_force_n"] == pytest.approx(closed, rel=0.016)  # the support's half width over a
    assert ref["contact_force_n"] == pytest.approx(propped_bvp(sc)[1], rel=1e-3)


@pytest.mark.parametrize("width", [0.0005, 0.02])
def test_a_single_load_step_cannot_tunnel_a_support(width):
    # the whole load in one step: the straight finger and the free arc both clear the support
    sc = spec.from_dict(PROPPED)
    ob = dataclasses.replace(sc.obstacles[0], size=(width, 0.048, 0.01), position=(0.128 - width / 2, 0.0, -0.0077))
    sc = dataclasses.replace(sc, obstacles=(ob,))
    for path in (model.QuasiStatic(sc), contact.ContactPath(sc)):
        shape = path.step(4.0)
        assert "edge" in shape.contact
        assert path.refinements > 0
        assert -shape.contact_force[2] > 0.04


def test_a_step_that_clears_the_obstacles_is_not_split():
    sc = spec.load("fold_inflation")
    path = model.QuasiStatic(sc)
    for t in np.linspace(0, sc.simulation.duration, 41):
        path.step(float(t))
    assert path.refinements == 0


def test_missed_touch_sees_a_chord_through_a_box():
    sc = spec.from_dict(PROPPED)
    s = np.linspace(0, 0.14, 201)
    flat = physics.Shape(s, s, 0 * s, 0 * s, 0.0, np.zeros(3), "none")
    below = physics.Shape(s, s, -0.03 * (s / 0.14) ** 2, 0 * s, 0.0, np.zeros(3), "none")  # past the box
    assert "through obstacle 0" in physics.missed_touch(sc, flat, below, 1e-5)
    assert physics.missed_touch(sc, flat, flat, 1e-5) is None


@pytest.mark.parametrize("mu", [0.3, 1.0])
def test_a_frictional_support_holds_the_finger_at_the_coulomb_limit(mu):
    # as the finger bends, its length foreshortens and its material slides over the corner toward the
    # clamp; friction on it points toward the tip, T = +mu N along t. The slope at the support (about
    # 0.2 rad) is the lever of T about the clamp, so the reaction moves by about mu times it, and |F|
    # grows by sqrt(1 + mu^2) on top: +10 % at mu 0.3, not the couple's 3 mu h / (4 a) alone
    sc = spec.from_dict(PROPPED)
    sc = dataclasses.replace(sc, obstacles=(dataclasses.replace(sc.obstacles[0], friction=mu),))
    ref = reference.static(sc)
    assert "edge" in ref["contact"]
    assert ref["contact_tangential_force_n"] == pytest.approx(mu * ref["contact_normal_force_n"], rel=1e-6)
    assert ref["contact_force_n"] == pytest.approx(propped_bvp(sc, slide=mu)[1], rel=3e-3)
    assert ref["contact_force_n"] > propped_bvp(sc)[1] * (1 + 0.2 * mu)


def test_vanishing_edge_friction_gives_the_frictionless_support():
    sc = spec.from_dict(PROPPED)
    rough = dataclasses.replace(sc, obstacles=(dataclasses.replace(sc.obstacles[0], friction=1e-4),))
    assert reference.static(rough)["contact_force_n"] == pytest.approx(reference.static(sc)["contact_force_n"], rel=1e-4)
