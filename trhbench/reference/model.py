"""Analytic reference model of the finger (seed §3): actuation, planar elastica, Lagrangian dynamics.

Planar conventions: the finger lies in the x–z plane. Internally the solvers use (u, v) = (x, -z)
so that the tangent angle phi(s) (from +x, positive toward -z, the way inflation curls the
finger) is an ordinary counter-clockwise angle. All quantities are SI.
"""
from __future__ import annotations


import numpy as np
from scipy.integrate import solve_bvp, solve_ivp

from trhbench import physics
from trhbench.physics import Shape, added_mass_per_length, net_weight_per_length
from trhbench.physics import schedule_knots as _schedule_knots
from trhbench.physics.actuation import Actuation, Ramp
from trhbench.physics.torque import ModelRangeError
from trhbench.reference import contact
from trhbench.spec import Scenario


# ----------------------------------------------------------------------------- statics

def uniform_moment_tip_angle(scenario: Scenario, t: float) -> float:
    """Free bending without gravity: smallest theta with theta = L M(t, theta) / EI [rad]."""
    act, f = Actuation(scenario), scenario.finger
    k = f.length / f.bending_stiffness
    residual = lambda th: th - k * act.moment(t, th)
    grid = np.linspace(0.0, 2 * np.pi * 0.999, 721) * (1 if residual(0.0) <= 0 else -1)
    values = []
    for th in grid:
        try:
            values.append(residual(th))
        except ModelRangeError:  # end of the torque model's range (the extensor's 2 atan(l / 2r))
            grid = grid[: len(values)]
            break
    for a, b, ra, rb in zip(grid, grid[1:], values, values[1:]):
        if ra == 0.0:
            return float(a)
        if ra * rb < 0:
            from scipy.optimize import brentq

            return float(brentq(residual, a, b, xtol=1e-13))
    raise ModelRangeError("no equilibrium below 360 deg: the actuator moment outgrows the bending stiffness")


class Elastica:
    """Planar Kirchhoff rod (elastica) of the scenario at the load of time t, solved with solve_bvp.

    Unknowns phi, u, v (scaled by L), moment m (scaled by L/EI) on sigma = s/L in [0, 1];
    parameter theta (tip angle, the actuator's input) and, with a tip contact, its force lambda.
    """

    def __init__(self, scenario: Scenario, t: float, tip_force=(0.0, 0.0), tip_couple: float = 0.0):
        """`tip_force` is a fixed external force on the tip, world (x, z) [N] (validation cases, the
        pinch's share of the body's weight); `tip_couple` a fixed external couple on the tip [N*m],
        positive curling like the actuator (toward -z)."""
        f, env = scenario.finger, scenario.environment
        if abs(env.gravity[1]) > 1e-12:
            raise ModelRangeError("the planar reference needs gravity in the x–z plane")
        self.scenario, self.t = scenario, t
        self.EI, self.L = f.bending_stiffness, f.length
        self.act = Actuation(scenario)
        w = net_weight_per_length(scenario)
        self.load = np.array([w[0], -w[2]]) * self.L**3 / self.EI  # scaled (u, v) load per length
        self.tip_force = np.array([tip_force[0], -tip_force[1]]) * self.L**2 / self.EI
        self.tip_couple = tip_couple * self.L / self.EI

    def _moment(self, theta: float) -> float:
        # Newton iterates may stray past the model's range; the converged theta is checked in solve()
        theta = min(max(theta, -2 * np.pi + 1e-6), 2 * np.pi - 1e-6)
        return self.act.moment(self.t, theta) * self.L / self.EI

    def _rhs(self, sigma, y, p, normal):
        phi, m = y[0], y[3]
        tip = self.tip_force + (normal * p[1] if normal is not None else 0.0)
        nu = tip[0] + self.load[0] * (1 - sigma)
        nv = tip[1] + self.load[1] * (1 - sigma)
        return np.vstack([m + self._moment(p[0]), np.cos(phi), np.sin(phi),
                          -(np.cos(phi) * nv - np.sin(phi) * nu)])

    def solve(self, guess=None, face=None, tol: float = 1e-8) -> "solve_bvp":
        """Solve to solve_bvp's `tol`; `face` = (unit outward normal (u, v), offset d) pins the tip to n.r = d."""
        normal = None if face is None else np.asarray(face[0], float)
        sigma = np.linspace(0, 1, 41) if guess is None else guess.x
        if guess is None:
            theta0 = self._initial_theta()
            phi = theta0 * sigma
            y0 = np.vstack([phi, _arc_u(theta0, sigma), _arc_v(theta0, sigma), np.zeros_like(sigma)])
            p0 = [theta0, 0.0]
        else:
            y0, p0 = guess.y, list(guess.p) + [0.0] * (2 - len(guess.p))

        def bc(ya, yb, p):
            pin = (normal @ yb[1:3] - face[1] / self.L) if normal is not None else p[1]
            return np.array([ya[0], ya[1], ya[2], yb[3] - self.tip_couple, yb[0] - p[0], pin])

        sol = solve_bvp(lambda s, y, p: self._rhs(s, y, p, normal), bc, sigma, y0, p=p0,
                        tol=tol, max_nodes=20000)
        if not sol.success:
            raise ModelRangeError(f"elastica did not converge: {sol.message}")
        self.act.moment(self.t, float(sol.p[0]))  # raises if the equilibrium is outside the model's range
        return sol

    def _initial_theta(self) -> float:
        try:
            return uniform_moment_tip_angle(self.scenario, self.t)
        except ModelRangeError:
            return 0.0

    def shape(self, sol, face=None, contact="none", n_points=201) -> Shape:
        sigma = np.linspace(0, 1, n_points)
        y = sol.sol(sigma)
        kappa = (y[3] + self._moment(sol.p[0])) / self.L
        force = np.zeros(3)
        if face is not None:
            on_finger = np.asarray(face[0]) * sol.p[1] * self.EI / self.L**2
            force = -np.array([on_finger[0], 0.0, -on_finger[1]])  # finger on obstacle, back to (x, z)
        return Shape(sigma * self.L, y[1] * self.L, -y[2] * self.L, kappa, float(sol.p[0]), force, contact)


def _arc_u(theta, sigma):
    return np.sin(theta * sigma) / theta if abs(theta) > 1e-9 else sigma


def _arc_v(theta, sigma):
    return (1 - np.cos(theta * sigma)) / theta if abs(theta) > 1e-9 else 0 * sigma


def equilibrium(scenario: Scenario, t: float, n_path: int = 40) -> Shape:
    """Static equilibrium at the load of time t, reached along the load path from t = 0.

    The path matters once the finger touches an obstacle: a static solve at the final load alone
    could place the finger beyond a cube it would have met on the way.
    """
    knots = [k for k in _schedule_knots(scenario) if k < t]
    return quasi_static(scenario, np.union1d(np.linspace(0.0, t, n_path + 1), knots))[-1]


def quasi_static(scenario: Scenario, times) -> list[Shape]:
    """Equilibria at increasing times [s], each continued from the previous one."""
    path = QuasiStatic(scenario)
    return [path.step(float(t)) for t in times]


class QuasiStatic(contact.SweptPath):
    """Load continuation of the elastica with contact: call `step(t)` with increasing t [s].

    Contact is first sought as a frictionless tip contact on one face of an obstacle, the obstacle
    inflated by half the finger thickness (a rounded rod against a box), solved exactly with
    solve_bvp. Once the finger meets an obstacle any other way (body, edge, several contacts), the
    path is replayed from its first step by the general contact reference (`trhbench.reference.contact`, a
    discretised elastica with unilateral contacts), which then carries it on. With friction on any
    obstacle, or a square tip, the general reference (Coulomb contact along the load path) is used from
    the start. A step that may have passed an obstacle unseen is split (`contact.SweptPath`), so no
    obstacle is tunnelled, however narrow, whatever the load step.
    """

    def __init__(self, scenario: Scenario):
        self.face = self.free = self.contact_sol = None
        self.solves = 0
        self.times: list[float] = []  # the accepted load times [s], refinements included
        self.general = None  # trhbench.reference.contact.ContactPath once the tip-on-face model no longer holds
        self._start_sweep(scenario)
        boxes = physics.in_plane_boxes(scenario)
        if any(b.friction > 0 for b in boxes) or (boxes and scenario.finger.tip == "square") or scenario.loads:
            # the tip-on-face model is frictionless and rounded, and has no point loads
            self.general = contact.ContactPath(scenario)

    def _raw_step(self, t: float) -> Shape:
        if self.general is None:
            try:
                shape = self._tip_on_face_step(t)
            except ContactNotResolved:
                self._switch_to_general()
        if self.general is not None:
            shape = self.general._raw_step(t)
            self.solves = self.general.solves
        return shape

    def _accepted(self, t: float) -> None:
        self.times.append(t)

    def _save(self):
        inner = None if self.general is None else self.general._save()
        return self.face, self.free, self.contact_sol, self.general, inner

    def _restore(self, saved) -> None:  # solves are not undone: they count the work done
        self.face, self.free, self.contact_sol, self.general, inner = saved
        if self.general is not None:
            self.general._restore(inner)

    def contacts(self) -> list[dict]:
        """The current contacts' forces on the obstacles (contact.ContactPath.contacts), world [N]."""
        if self.general is not None:
            return self.general.contacts()
        if self.face is None or self.contact_sol is None:
            return []
        (nu, nv), _, label = self.face
        force = self.contact_sol.p[1] * self.scenario.finger.bending_stiffness / self.scenario.finger.length**2
        return [{"obstacle": int(label.rsplit(" ", 1)[1]), "normal": [-nu, 0.0, nv], "normal_force_n": float(force),
                 "tangential_force": [0.0, 0.0, 0.0], "state": "frictionless"}]

    def _switch_to_general(self):
        self.general = contact.ContactPath(self.scenario)
        for t in self.times:  # same load path, so the same contacts are met on the way
            self.general.step(t)
        self.solves = self.general.solves

    def _tip_on_face_step(self, t: float) -> Shape:
        el = Elastica(self.scenario, t)
        self.free = el.solve(guess=self.free)
        self.solves += 1
        shape = el.shape(self.free)
        if self.face is not None:
            try:
                self.contact_sol = el.solve(guess=self.contact_sol, face=self.face[:2])
            except ModelRangeError as exc:
                raise ContactNotResolved(f"contact not resolved: {exc}") from exc
            self.solves += 1
            if self.contact_sol.p[1] >= 0:
                shape = _checked_contact(self.scenario, el, self.contact_sol, self.face)
            else:
                self.face = self.contact_sol = None
        if self.face is None and _penetration(self.scenario, shape) is not None:
            shape, self.face, self.contact_sol = _first_contact(self.scenario, el, self.free, shape)
        return shape


class ContactNotResolved(ModelRangeError):
    """The tip-on-face contact model cannot represent the configuration (the general one takes over)."""


def _first_contact(scenario: Scenario, el: Elastica, free, free_shape: Shape):
    for face in _candidate_faces(scenario, free_shape):
        try:
            sol = el.solve(guess=free, face=face[:2])
        except ModelRangeError:
            continue
        if sol.p[1] >= 0:
            try:
                return _checked_contact(scenario, el, sol, face), face, sol
            except ModelRangeError:
                continue
    raise ContactNotResolved("contact not resolved: the finger meets the obstacle other than with its tip on a face")


def _checked_contact(scenario: Scenario, el: Elastica, sol, face) -> Shape:
    shape = el.shape(sol, face=face[:2], contact=face[2])
    if _penetration(scenario, shape, skip_tip=True) is not None or not _on_face(scenario, shape, face[2]):
        raise ContactNotResolved("contact not resolved: the finger leaves the face or wraps around an edge "
                              "(the reference models a tip contact on one face only)")
    return shape


def _boxes(scenario: Scenario):
    """Obstacles that overlap the finger's width, as (x_lo, x_hi, z_lo, z_hi, index) (physics.in_plane_boxes)."""
    for b in physics.in_plane_boxes(scenario):
        yield b.x_lo, b.x_hi, b.z_lo, b.z_hi, b.index


def _box_distance(box, x, z):
    """Signed distance of points to a rectangle (x_lo, x_hi, z_lo, z_hi, ...), negative inside [m]."""
    cx, cz = (box[0] + box[1]) / 2, (box[2] + box[3]) / 2
    hx, hz = (box[1] - box[0]) / 2, (box[3] - box[2]) / 2
    return physics.box_signed_distance(x - cx, z - cz, hx, hz)[0]


def _penetration(scenario: Scenario, shape: Shape, skip_tip=False):
    """Index of the first obstacle the rounded finger penetrates (tolerance 1 um), else None."""
    radius = scenario.finger.collision_radius
    keep = slice(None, -5) if skip_tip else slice(None)
    for box in _boxes(scenario):
        if np.any(_box_distance(box, shape.x[keep], shape.z[keep]) < radius - 1e-6):
            return box[4]
    return None


def _candidate_faces(scenario: Scenario, free: Shape):
    """Faces (outward normal in (u, v), offset, label) behind which the free tip lies, nearest first."""
    radius = scenario.finger.collision_radius
    out = []
    for x0, x1, z0, z1, i in _boxes(scenario):
        faces = [((0.0, -1.0), z1 + radius, f"tip on top face of obstacle {i}", -free.z[-1] + (z1 + radius)),
                 ((0.0, 1.0), -(z0 - radius), f"tip on bottom face of obstacle {i}", free.z[-1] - (z0 - radius)),
                 ((-1.0, 0.0), -(x0 - radius), f"tip on -x face of obstacle {i}", free.x[-1] - (x0 - radius)),
                 ((1.0, 0.0), x1 + radius, f"tip on +x face of obstacle {i}", (x1 + radius) - free.x[-1])]
        out += [f for f in faces if f[3] > 0]
    return [f[:3] for f in sorted(out, key=lambda f: f[3])]


def _on_face(scenario: Scenario, shape: Shape, label: str) -> bool:
    i = int(label.rsplit(" ", 1)[1])
    box = next(b for b in _boxes(scenario) if b[4] == i)
    x, z = shape.x[-1], shape.z[-1]
    if "top" in label or "bottom" in label:
        return box[0] <= x <= box[1]
    return box[2] <= z <= box[3]


# ----------------------------------------------------------------------------- dynamics

class Lagrangian:
    """The seed's §3.2 model: one constant-curvature coordinate kappa(t) with added mass, buoyancy,
    gravity, elastic energy, Kelvin–Voigt damping and the quadratic drag dissipation.

    T = 1/2 M(kappa) kappa_dot^2 with M = int (mu |dr/dkappa|^2 + m_a (n . dr/dkappa)^2) ds;
    the Euler–Lagrange equation is M kappa_dd + 1/2 M' kappa_d^2 = Q_gravity - EI L kappa
    + L M_act - c L kappa_d + Q_drag. Solved with scipy's DOP853.
    """

    def __init__(self, scenario: Scenario, n_quad: int = 48):
        f = scenario.finger
        if abs(scenario.environment.gravity[1]) > 1e-12:
            raise ModelRangeError("the planar model needs gravity in the x–z plane")
        self.scenario, self.act = scenario, Actuation(scenario)
        self.L, self.EI, self.c = f.length, f.bending_stiffness, f.bending_viscosity
        self.mu, self.ma = f.mass_per_length, added_mass_per_length(scenario)
        xs, ws = np.polynomial.legendre.leggauss(n_quad)
        self.s, self.ws = (xs + 1) * self.L / 2, ws * self.L / 2
        tau, wt = np.polynomial.legendre.leggauss(16)
        self.tau, self.wt = (tau + 1) / 2, wt / 2
        w = net_weight_per_length(scenario)
        self.load = complex(w[0], -w[2])  # net weight per length in (u, v) as u + i v
        self.drag = 0.5 * scenario.environment.drag_coefficient * scenario.environment.fluid_density * f.width
        # [[loads]]: (arclength [m], schedule, direction u + i v, follower)
        self.point_loads = [(ld.arclength, Ramp(ld.force), complex(ld.direction[0], -ld.direction[2]),
                             ld.kind == "follower") for ld in scenario.loads]

    def _kinematics(self, kappa):
        """r, dr/dk, d2r/dk2 as complex u + i v at the quadrature points, and the normal n."""
        s = self.s[:, None]
        e = np.exp(1j * kappa * s * self.tau[None, :])
        r = (s[:, 0] * (e @ self.wt))
        r_k = 1j * s[:, 0] ** 2 * (e @ (self.wt * self.tau))
        r_kk = -s[:, 0] ** 3 * (e @ (self.wt * self.tau**2))
        n = 1j * np.exp(1j * kappa * self.s)
        return r, r_k, r_kk, n

    def mass(self, kappa) -> tuple[float, float]:
        """Generalised mass M(kappa) [kg*m^2] and dM/dkappa."""
        _, r_k, r_kk, n = self._kinematics(kappa)
        rn = (np.conj(n) * r_k).real
        dn = (-self.s * np.exp(1j * kappa * self.s))
        rn_k = (np.conj(dn) * r_k).real + (np.conj(n) * r_kk).real
        m = np.sum(self.ws * (self.mu * np.abs(r_k) ** 2 + self.ma * rn**2))
        dm = np.sum(self.ws * (2 * self.mu * (np.conj(r_k) * r_kk).real + 2 * self.ma * rn * rn_k))
        return m, dm

    def potential(self, kappa) -> float:
        """Elastic plus gravity/buoyancy potential [J] (actuator work not included)."""
        r = self._kinematics(kappa)[0]
        return 0.5 * self.EI * self.L * kappa**2 - np.sum(self.ws * (np.conj(self.load) * r).real)

    def rhs(self, t, y):
        kappa, rate = y
        _, r_k, r_kk, n = self._kinematics(kappa)
        m, dm = self.mass(kappa)
        rn = (np.conj(n) * r_k).real
        q_grav = np.sum(self.ws * (np.conj(self.load) * r_k).real)
        q_drag = -np.sum(self.ws * self.drag * np.abs(rn * rate) * (rn * rate) * rn)
        q = (q_grav - self.EI * self.L * kappa + self.L * self.act.moment(t, kappa * self.L)
             - self.c * self.L * rate + q_drag + self._point_forces(t, kappa))
        return [rate, (q - 0.5 * dm * rate**2) / m]

    def _point_forces(self, t, kappa) -> float:
        """Generalised force of the point loads: Re(conj(F) dr(s_p)/dkappa) on the arc, a follower's F
        turned by the arc's angle kappa s_p there."""
        q = 0.0
        for s, ramp, direction, follower in self.point_loads:
            f = ramp(t)
            if f:
                r_k = 1j * s**2 * np.sum(self.wt * self.tau * np.exp(1j * kappa * s * self.tau))
                force = f * direction * (np.exp(1j * kappa * s) if follower else 1.0)
                q += float((np.conj(force) * r_k).real)
        return q

    def simulate(self, t_eval, rtol=1e-9, atol=1e-12):
        """kappa(t) [1/m] and its rate at t_eval [s], from rest and straight."""
        sol = solve_ivp(self.rhs, (0.0, float(t_eval[-1])), [0.0, 0.0], method="DOP853",
                        t_eval=t_eval, rtol=rtol, atol=atol)
        if not sol.success:
            raise ModelRangeError(f"Lagrangian model integration failed: {sol.message}")
        return sol.y

    def centreline(self, kappa, n_points=41):
        """Arc of curvature kappa: (s, x, z) [m]."""
        s = np.linspace(0, self.L, n_points)
        u = _arc_u(kappa * self.L, s / self.L) * self.L
        v = _arc_v(kappa * self.L, s / self.L) * self.L
        return s, u, -v
