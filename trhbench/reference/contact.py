"""Static reference for contact anywhere along the finger (issue 22), with Coulomb friction (issue 17).

The rounded finger (radius h/2) against fixed boxes, with unilateral contact on faces, edges and
corners, several at once, opening and closing along the load path.

Discretisation (midpoint rule, second order): N straight segments of length ds = L/N whose tangent
angles phi_i are the angles at the segment midpoints s_i = (i - 1/2) ds; the clamp phi_0 = 0 sits
half a segment before phi_1. Bending energy sum_k EI (phi_{k+1} - phi_k)^2 / (2 h_k) with h_0 = ds/2,
h_k = ds; the actuator's uniform internal moment M does the work M phi_N; gravity less buoyancy acts
at the segment midpoints. Non-penetration: every node stays h/2 away from every box, and every box
corner (a box edge along y) h/2 away from every segment (the distance between a polyline and a
convex polygon is attained at a vertex of one of them). A corner inside a segment is measured
against the curved centreline (the chord's bulge, xi (1 - xi) ds^2 kappa / 2) and the cell's
quadrature of the point force's moment kink is corrected, so that interior contacts converge at
second order like the rest. Contact forces are the Lagrange multipliers.

The flexor's M depends on the tip angle theta, so it is not a potential: the equations solved are
the equilibrium (KKT) equations with theta as an unknown, by Newton with the exact Jacobian, the set
of active contacts updated until the multipliers are >= 0 and nothing penetrates (active-set
method), warm-started along the load path.

Coulomb friction (issue 17), on node contacts with a box face (the tip, or the finger's side on a
face): a contact sticks where it lands (its anchor, interpolated along the step that closed it) and
slides when |T| would exceed mu N. Each load step is a return mapping: a trial in which every
frictional contact's centreline node is held at its anchor along the face (an equality constraint,
the tangential force T its multiplier, the node free to rotate); a contact whose trial |T| > mu N
slides instead, with T = mu N in the trial's direction (so opposing the slip), kept only while the
node's tangential displacement from its anchor opposes T; a sliding contact's anchor moves to where
the step leaves it. Friction acts at the centreline node: the rolling of the rounded tip's cap
(h/2 times its rotation) is not modelled. Friction of the finger's side on a box edge (issue 28):
the corner is sharp and does not roll, so a sticking contact keeps the finger's material under the
corner, the foot's arclength s_f (its anchor); the tangential multiplier is the force along the
segment's tangent, the slide measured on the surface, (1 - side r kappa) times the centreline's.
Friction of a node on a box corner, or of a square tip's corner, is not modelled:
such a contact with mu > 0 is outside the reference's range.

Internally lengths are scaled by L, moments by EI / L and forces by EI / L^2, in (u, v) = (x, -z).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_banded

from trhbench import physics
from trhbench.physics.actuation import Actuation, Ramp
from trhbench.physics.torque import ModelRangeError
from trhbench.spec import Scenario

FEASIBILITY = 1e-10  # allowed penetration (scaled by L): 0.01 um on a 100 mm finger
RESIDUAL = 1e-11  # Newton tolerance on the scaled equilibrium equations
MAX_ACTIVE_SET_PASSES = 20
MAX_SUBSTEP_DEPTH = 10
TOUCH = 1e-4  # the load path's touch tolerance (scaled by L): no point passes this far into an obstacle unseen
FOOT_SLACK = 0.05  # how far past its segment's end (in segment lengths) an edge contact's foot may go
MAX_SWEEP_DEPTH = 16  # halvings of one load step before a touch counts as unresolved
NORMALS = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])  # -u, +u, -v, +v faces


@dataclass(frozen=True)
class Grip:
    """Friction state of one face contact: the anchor (scaled u, v) and unit tangent of the face, and
    `coef` = None while sticking, else the friction force on the finger per unit normal force along
    the tangent (+-mu, sliding)."""

    anchor: np.ndarray
    tangent: np.ndarray
    mu: float
    coef: float | None = None


def _stick_key(c):
    """The active-set key of contact c's tangential (stick) constraint."""
    return ("stick",) + tuple(c)


def _parent(key):
    """The normal contact a stick key belongs to."""
    return tuple(key[1:])


class NotConverged(Exception):
    """A Newton solve or active-set search of one load step failed (the step is then split)."""


@dataclass
class State:
    """Converged discrete equilibrium: angles phi [rad], tip angle theta [rad], contacts -> multiplier."""

    phi: np.ndarray
    theta: float
    active: dict = field(default_factory=dict)  # constraint tuple -> scaled contact force
    grips: dict = field(default_factory=dict)  # frictional node contact -> Grip
    load: tuple = (0.0, 0.0)  # (time [s], fraction) it is the equilibrium of; (0, 0) the unloaded rod


# ----------------------------------------------------------------------------- geometry

def _point_box(p, box):
    """Signed distance (scaled), unit outward gradient and 2x2 Hessian of the distance from p to box."""
    lo, hi = np.array([box[0], box[2]]), np.array([box[1], box[3]])
    q = np.clip(p, lo, hi)
    d = p - q
    dist = float(np.hypot(*d))
    if dist > 0:
        n = d / dist
        corner = np.all(d != 0)  # outside along both axes: nearest feature is the box corner
        return dist, n, (np.eye(2) - np.outer(n, n)) / dist if corner else np.zeros((2, 2))
    gaps = np.array([p[0] - lo[0], hi[0] - p[0], p[1] - lo[1], hi[1] - p[1]])
    i = int(np.argmin(gaps))
    return -float(gaps[i]), NORMALS[i], np.zeros((2, 2))


def _points_box(points, box):
    """Signed distances of many points to a box (scaled)."""
    lo, hi = np.array([box[0], box[2]]), np.array([box[1], box[3]])
    dlo, dhi = lo - points, points - hi
    d = np.maximum(dlo, dhi)
    outside = np.hypot(*np.maximum(d, 0).T)
    return outside + np.minimum(np.max(d, axis=1), 0)


def _corners(box):
    return np.array([[box[0], box[2]], [box[1], box[2]], [box[0], box[3]], [box[1], box[3]]])


# ----------------------------------------------------------------------------- the discrete rod

class DiscreteRod:
    """The finger of `scenario` as N midpoint segments, with its obstacles and loads (scaled)."""

    def __init__(self, scenario: Scenario, n_segments: int):
        f, env = scenario.finger, scenario.environment
        if abs(env.gravity[1]) > 1e-12:
            raise ModelRangeError("the planar reference needs gravity in the x–z plane")
        self.scenario, self.n, self.ds = scenario, n_segments, 1.0 / n_segments
        self.L, self.EI = f.length, f.bending_stiffness
        self.act = Actuation(scenario)
        w = physics.net_weight_per_length(scenario)
        self.q = np.array([w[0], -w[2]]) * self.L**3 / self.EI  # scaled (u, v) load per length
        self.lever = 1.0 - (np.arange(self.n) + 0.5) * self.ds  # length beyond each midpoint
        self.radius = f.collision_radius / self.L
        self.square = f.tip == "square"  # the end is a flat face with two corners, not a half-cylinder
        if self.square and n_segments < 2:
            raise ModelRangeError("a square tip needs at least 2 segments")
        boxes = physics.in_plane_boxes(scenario)
        self.boxes = [(b.x_lo / self.L, b.x_hi / self.L, -b.z_hi / self.L, -b.z_lo / self.L, b.index) for b in boxes]
        self.friction = [b.friction for b in boxes]
        self.K = self._stiffness()
        self.point_loads = [_PointLoad(ld, self) for ld in scenario.loads]

    def _stiffness(self):
        """Joint stiffnesses 1 / h_k: the bending energy is sum_k (phi_{k+1} - phi_k)^2 / (2 h_k)."""
        h = np.full(self.n, self.ds)
        h[0] = self.ds / 2  # the clamp is half a segment before the first midpoint
        return 1.0 / h

    def bending(self, phi):
        """Gradient of the bending energy and its tridiagonal Hessian (main, off diagonal)."""
        k = self.K
        dphi = np.diff(np.concatenate([[0.0], phi]))  # joint k: phi_{k+1} - phi_k, phi_0 = 0
        grad = k * dphi
        grad[:-1] -= k[1:] * dphi[1:]
        main = k.copy()
        main[:-1] += k[1:]
        return grad, main, -k[1:]

    def mu(self, load, theta):
        """Scaled actuator moment M L / EI at load = (time [s], fraction) and its derivative in theta."""
        clamp = lambda th: min(max(th, -2 * np.pi + 1e-6), 2 * np.pi - 1e-6)
        m = lambda th: self.act.moment(load[0], clamp(th)) * self.L / self.EI * load[1]
        eps = 1e-7
        return m(theta), (m(theta + eps) - m(theta - eps)) / (2 * eps)

    def frame(self, phi):
        """Tangents, normals (rotated +90 deg) of the segments, the N + 1 nodes (scaled) and the
        curvature at the segment midpoints (central differences; the clamp mirrors phi to -phi)."""
        t = np.column_stack([np.cos(phi), np.sin(phi)])
        nu = np.column_stack([-t[:, 1], t[:, 0]])
        nodes = np.vstack([np.zeros(2), np.cumsum(self.ds * t, axis=0)])
        ext = np.concatenate([[-phi[0]], phi, [2 * phi[-1] - phi[-2]]])
        return t, nu, nodes, (ext[2:] - ext[:-2]) / (2 * self.ds)

    # ------------------------------------------------------------------------- constraints

    def constraint(self, c, frame):
        """Gap g (>= 0 allowed) of constraint c = (kind, k, box, corner, side), its gradient in phi and
        its Hessian as a diagonal plus symmetric rank-one terms [(coefficient, vector)]."""
        if c[0] == "node":
            return self._node_gap(c, frame)
        if c[0] == "corner":
            return self._corner_gap(c, frame)
        return self._edge_gap(c, frame)

    def corner_point(self, side, frame):
        """The square tip's corner on `side` (+1: toward +nu) in (u, v), with the end face's tangent and
        normal and the weights w of its angle psi = 1.5 phi_N - 0.5 phi_(N-1) on phi: the tangent angle
        at s = L extrapolated from the last two midpoints (second order)."""
        t, nu, nodes, _ = frame
        half = 0.5 * np.arctan2(t[-2, 0] * t[-1, 1] - t[-2, 1] * t[-1, 0], t[-2] @ t[-1])  # (phi_N - phi_N-1) / 2
        c, s = np.cos(half), np.sin(half)
        t_psi = np.array([c * t[-1, 0] - s * t[-1, 1], s * t[-1, 0] + c * t[-1, 1]])
        nu_psi = np.array([-t_psi[1], t_psi[0]])
        w = np.zeros(self.n)
        w[-1], w[-2] = 1.5, -0.5
        return nodes[-1] + side * self.radius * nu_psi, t_psi, nu_psi, w

    def _corner_gap(self, c, frame):
        # corner p = node_N + side r nu(psi): node_N moves by ds nu_j per unit phi_j, psi by w
        t, nu, nodes, _ = frame
        side = c[4]
        p, t_psi, nu_psi, w = self.corner_point(side, frame)
        dist, n, Hd = _point_box(p, self.boxes[c[2]])
        arm = -side * self.radius * t_psi  # dp / dpsi
        grad = self.ds * (nu @ n) + (arm @ n) * w
        diag = -self.ds * (t @ n)
        terms = [(-side * self.radius * (nu_psi @ n), w)]  # d2p / dpsi2 = -side r nu(psi)
        if np.any(Hd):  # nearest feature a box corner: Hd = perp perp^T / dist
            perp = np.array([-n[1], n[0]])
            terms.append((1.0 / dist, self.ds * (nu @ perp) + (arm @ perp) * w))
        return dist, grad, diag, terms

    def tip_couple(self, state, frame) -> float:
        """Scaled couple about the tip node of the square tip's corner forces (0 for a rounded tip)."""
        return sum(lam * self.corner_couple(c, frame) for c, lam in state.active.items() if c[0] == "corner")

    def corner_couple(self, c, frame) -> float:
        """Scaled couple about the tip node per unit force of corner contact c: d(gap) / d(psi)."""
        p, t_psi, _, _ = self.corner_point(c[4], frame)
        return float((-c[4] * self.radius * t_psi) @ _point_box(p, self.boxes[c[2]])[1])

    def _node_gap(self, c, frame):
        # node k moves by ds nu_j per unit phi_j for j < k
        t, nu, nodes, kappa = frame
        k = c[1]
        dist, n, Hd = _point_box(nodes[k], self.boxes[c[2]])
        grad, diag = np.zeros(self.n), np.zeros(self.n)
        grad[:k] = self.ds * (nu[:k] @ n)
        diag[:k] = -self.ds * (t[:k] @ n)
        terms = []
        if np.any(Hd):  # nearest feature a corner: Hd = perp perp^T / dist
            perp = np.array([-n[1], n[0]])
            v = np.zeros(self.n)
            v[:k] = self.ds * (nu[:k] @ perp)
            terms.append((1.0 / dist, v))
        return dist - self.radius, grad, diag, terms

    def tangent_gap(self, c, grip, frame):
        """Tangential displacement of the finger's contact point from its anchor (scaled), its
        gradient in phi, the diagonal of its Hessian and its rank-one Hessian terms [(coef, v)].

        A node contact on a face: the node along the face (node k moves by ds nu_j per unit phi_j,
        j < k). An edge contact: the finger's material under the box corner, measured along the
        segment's tangent (`_edge_slide`)."""
        if c[0] == "edge":
            return self._edge_slide(c, grip, frame)
        t, nu, nodes, _ = frame
        k, tau = c[1], grip.tangent
        grad, diag = np.zeros(self.n), np.zeros(self.n)
        grad[:k] = self.ds * (nu[:k] @ tau)
        diag[:k] = -self.ds * (t[:k] @ tau)
        return float(tau @ (nodes[k] - grip.anchor)), grad, diag, []

    def foot_arclength(self, c, frame) -> float:
        """Scaled arclength s_f = (j + xi) ds of edge contact c's foot: which material of the finger
        lies under the box corner (a sharp corner does not roll: while it sticks, s_f stays)."""
        return (c[1] - 1 + self.foot(c, frame)) * self.ds

    def _edge_slide(self, c, grip, frame):
        """Edge contact c: the finger's surface under the corner has moved by -(1 - side r kappa_j)
        (s_f - s_anchor) along the segment's tangent t_j (the surface, r from the centreline on the
        corner's side, is (1 - side r kappa) times as long); the factor's own variation is left out
        (it multiplies s_f - s_anchor, zero while the contact sticks)."""
        t, nu, nodes, kappa = frame
        j, side = c[1] - 1, c[4]
        e = _corners(self.boxes[c[2]])[c[3]] - nodes[j]
        a, xi = float(nu[j] @ e), float(t[j] @ e) / self.ds
        scale = -(1.0 - side * self.radius * kappa[j])
        grad, diag, mixed = np.zeros(self.n), np.zeros(self.n), np.zeros(self.n)
        grad[:j] = -self.ds * (nu[:j] @ t[j])  # d s_f / d phi_i = ds d xi / d phi_i
        grad[j] = a
        diag[:j] = self.ds * (t[:j] @ t[j])
        diag[j] = -xi * self.ds
        mixed[:j] = -self.ds * (nu[:j] @ nu[j])  # d2 s_f / d phi_i d phi_j: mixed e_j^T + e_j mixed^T
        unit = np.zeros(self.n)
        unit[j] = 1.0
        terms = [(0.5 * scale, unit + mixed), (-0.5 * scale, unit - mixed)]
        return scale * ((j + xi) * self.ds - grip.anchor[0]), scale * grad, scale * diag, terms

    def _edge_gap(self, c, frame):
        # distance a = nu_k . (corner - node_{k-1}) of a box corner from the line of segment k
        t, nu, nodes, kappa = frame
        j, side = c[1] - 1, c[4]  # segment k spans nodes k-1..k; python index j = k - 1
        e = _corners(self.boxes[c[2]])[c[3]] - nodes[j]
        a = nu[j] @ e
        grad, diag, w = np.zeros(self.n), np.zeros(self.n), np.zeros(self.n)
        grad[:j] = -self.ds * (nu[:j] @ nu[j])
        grad[j] = -t[j] @ e
        diag[:j] = self.ds * (t[:j] @ nu[j])
        diag[j] = -a
        w[:j] = self.ds * (nu[:j] @ t[j])  # mixed second derivatives d2a / dphi_i dphi_k
        unit = np.zeros(self.n)
        unit[j] = 1.0
        terms = [(0.5 * side, unit + w), (-0.5 * side, unit - w)]  # e w^T + w e^T
        bulge, dbulge = self._bulge(j, t[j] @ e / self.ds, a, frame)
        return side * (a + bulge) - self.radius, side * (grad + dbulge), side * diag, terms

    def _bulge(self, j, xi, a, frame):
        """How far the curve lies beyond segment j's chord at foot xi, away from its centre of
        curvature (xi (1 - xi) ds^2 kappa / 2), and its gradient; its Hessian is O(ds^2), left out."""
        t, nu, _, kappa = frame
        ds, n = self.ds, self.n
        bulge = xi * (1 - xi) * ds**2 * kappa[j] / 2
        dxi, dkappa = np.zeros(n), np.zeros(n)
        dxi[:j] = -(nu[:j] @ t[j])
        dxi[j] = a / ds
        if j == 0:
            dkappa[:2] = 1 / (2 * ds)  # mirrored clamp: kappa_0 = (phi_1 + phi_0) / 2 ds
        elif j == n - 1:
            dkappa[j - 1:] = [-1 / ds, 1 / ds]
        else:
            dkappa[j - 1], dkappa[j + 1] = -1 / (2 * ds), 1 / (2 * ds)
        return bulge, (1 - 2 * xi) * ds**2 * kappa[j] / 2 * dxi + xi * (1 - xi) * ds**2 / 2 * dkappa

    def foot(self, c, frame):
        """Where along segment k the corner's foot lies (0..1 on the segment)."""
        t, _, nodes, _ = frame
        e = _corners(self.boxes[c[2]])[c[3]] - nodes[c[1] - 1]
        return float(t[c[1] - 1] @ e) / self.ds

    def violations(self, frame):
        """Penetrating constraints, the deepest of each contact zone first: [(gap, constraint)]."""
        t, nu, nodes, kappa = frame
        out = []
        for b, box in enumerate(self.boxes):
            gaps = _points_box(nodes[1:self.n if self.square else None], box) - self.radius
            out += [(gaps[k - 1], ("node", k, b, 0, 0.0)) for k in _zone_minima(gaps) if not self.beyond_end(k, b, frame)]
            if self.square:
                out += self._corner_violations(b, box, frame)
            for ci, corner in enumerate(_corners(box)):
                e = corner - nodes[:-1]
                a, xi = np.sum(nu * e, axis=1), np.sum(t * e, axis=1) / self.ds
                side = np.where(a >= 0, 1.0, -1.0)
                gap = side * (a + xi * (1 - xi) * self.ds**2 * kappa / 2) - self.radius
                gaps = np.where((xi > 0) & (xi < 1), gap, np.inf)
                out += [(gaps[k - 1], ("edge", k, b, ci, float(np.sign(a[k - 1])))) for k in _zone_minima(gaps)]
        return sorted(out, key=lambda o: o[0])

    def beyond_end(self, k, b, frame) -> bool:
        """True where node k's contact point with box b (the node's disk, radius r) lies past the
        square tip's end face: there the finger's surface is the end, and its corner holds the contact."""
        if not self.square or (self.n - k) * self.ds >= self.radius:
            return False
        nodes = frame[2]
        point = nodes[k] - self.radius * _point_box(nodes[k], self.boxes[b])[1]
        return float(self.corner_point(1.0, frame)[1] @ (point - nodes[-1])) > 0

    def _corner_violations(self, b, box, frame):
        """The square tip's corners inside box b; a box corner against the end face is out of range."""
        out = []
        for side in (1.0, -1.0):
            gap = _point_box(self.corner_point(side, frame)[0], box)[0]
            if gap < -FEASIBILITY:
                out.append((gap, ("corner", self.n, b, 0, side)))
        _, t_psi, nu_psi, _ = self.corner_point(1.0, frame)
        for q in _corners(box):
            along, across = t_psi @ (q - frame[2][-1]), nu_psi @ (q - frame[2][-1])
            if -self.radius + abs(across) < along < -FEASIBILITY:  # nearer the end face than the sides
                raise ModelRangeError("a box edge against the square tip's end face is not modelled by the reference")
        return out

    # ------------------------------------------------------------------------- equilibrium

    def newton_step(self, load, phi, theta, active, lam, grips=None):
        """Residual norm and Newton step (dphi, dtheta, dlambda) of the KKT equations.

        The tip-angle equation is eliminated; the phi block is tridiagonal plus low rank, solved
        with a banded LU and Woodbury, and the contacts by their Schur complement (no dense n x n
        algebra: O(n m) per step for m contacts)."""
        n, m = self.n, len(active)
        frame = self.frame(phi)
        tang, nu = frame[:2]
        mu, dmu = self.mu(load, theta)
        q = self.q * load[1]
        r_phi, main, off = self.bending(phi)
        r_phi -= self.ds * self.lever * (nu @ q)
        r_phi[-1] -= mu
        main += self.ds * self.lever * (tang @ q)
        point_terms = []
        for pl in self.point_loads:
            point_terms += pl.add(load, tang, nu, r_phi, main)
        r_theta = theta - phi[-1] - self.ds * mu / 2  # the tip half-segment has curvature M / EI
        c_theta = 1.0 - self.ds * dmu / 2
        main[-1] -= dmu / c_theta  # dtheta = (dphi_N - r_theta) / c_theta substituted
        rhs = -r_phi
        rhs[-1] -= dmu * r_theta / c_theta
        G, g, terms = np.zeros((m, n)), np.zeros(m), point_terms
        B = np.zeros((m, n))  # d(residual) / d(multiplier): G plus the cell correction of edge contacts
        for i, c in enumerate(active):
            g[i], G[i], diag, rank_one, B[i] = self._row(c, frame, grips or {})
            r_phi -= lam[i] * B[i]
            rhs += lam[i] * B[i]
            main -= lam[i] * diag
            terms += [(-lam[i] * coef, v) for coef, v in rank_one if coef * lam[i] != 0]
        norm = max(np.max(np.abs(r_phi)), abs(r_theta), np.max(np.abs(g), initial=0.0))
        y = _woodbury(main, off, terms, np.column_stack([rhs, B.T]))
        dlam = _small_solve(G @ y[:, 1:], -g - G @ y[:, 0]) if m else np.zeros(0)
        dphi = y[:, 0] + y[:, 1:] @ dlam
        return norm, dphi, (dphi[-1] - r_theta) / c_theta, dlam

    def _row(self, c, frame, grips):
        """One contact's gap, its gradient, Hessian (diagonal, rank-one terms) and the gradient its
        multiplier acts along (the gap's, plus a sliding contact's friction along the tangent)."""
        if c[0] == "stick":
            g, grad, diag, terms = self.tangent_gap(_parent(c), grips[_parent(c)], frame)
            return g, grad, diag, terms, grad
        g, grad, diag, rank_one = self.constraint(c, frame)
        acts = grad + self.cell_correction(c, frame)
        grip = grips.get(c)
        if grip is not None and grip.coef is not None:
            _, t_grad, t_diag, t_terms = self.tangent_gap(c, grip, frame)
            acts, diag = acts + grip.coef * t_grad, diag + grip.coef * t_diag
            rank_one = rank_one + [(grip.coef * k, v) for k, v in t_terms]
        return g, grad, diag, rank_one, acts

    def cell_correction(self, c, frame):
        """Generalised force per unit multiplier that makes a point force inside a joint's cell exact.

        A joint's rotation stands for the integral of the curvature over its cell (segment midpoint to
        midpoint), taken by the midpoint rule; a point force at s_c inside the cell kinks the moment
        there, and the rule misses J d^2 / 2 (J the jump of dm/ds, d the distance from s_c to the
        segment midpoint). Without it the error is O(ds^2) with a factor that jumps with where s_c falls
        in its cell, so that refinement does not converge smoothly."""
        out = np.zeros(self.n)
        if c[0] == "corner":
            return self._corner_couple_correction(c, frame)
        if c[0] != "edge":
            return out  # node contacts sit at the cell centre: a smooth O(ds^2), like the loads
        xi = self.foot(c, frame)
        joint = c[1] - 1 if xi < 0.5 else c[1]
        if joint >= self.n:
            return out  # the tip half-cell: the tip angle equation uses M / EI there
        extra = -c[4] * ((xi - 0.5) * self.ds) ** 2 / 2  # rotation per unit multiplier (J = -side lambda)
        out[joint] = -extra * self.K[joint]
        if joint >= 1:
            out[joint - 1] = extra * self.K[joint]
        return out

    def _corner_couple_correction(self, c, frame):
        """Moves a corner force's couple about the tip node from the end face's angle weights w onto
        phi_N alone: the couple acts beyond the last joint, like the actuator's moment, while w only
        places the corner (the geometry's second order)."""
        couple, w = self.corner_couple(c, frame), self.corner_point(c[4], frame)[3]
        out = -couple * w
        out[-1] += couple
        return out

    def newton(self, load, start: State, active, lam0, grips=None):
        """Equilibrium with `active` contacts closed, from `start`: (phi, theta, multipliers)."""
        phi, theta, lam = start.phi.copy(), start.theta, np.asarray(lam0, float).copy()
        for _ in range(25):
            norm, dphi, dtheta, dlam = self.newton_step(load, phi, theta, active, lam, grips)
            if norm < RESIDUAL:
                return phi, theta, lam
            if not np.all(np.isfinite(dphi)):
                raise NotConverged("singular Newton system")
            f = min(1.0, 0.5 / max(np.max(np.abs(dphi)), abs(dtheta), 1e-300))  # at most 0.5 rad a step
            phi, theta, lam = phi + f * dphi, theta + f * dtheta, lam + f * dlam
        raise NotConverged("Newton did not converge")

    def solve(self, load, start: State) -> State:
        """Equilibrium at load = (time [s], fraction of that load) from the converged `start`,
        with its contact set updated."""
        active, grips = _trial_stick(start)
        for _ in range(MAX_ACTIVE_SET_PASSES):
            cons = list(active)
            phi, theta, lam = self.newton(load, start, cons, np.array([active[c] for c in cons]), grips)
            active = dict(zip(cons, lam))
            frame = self.frame(phi)
            if self._stick_or_slip(active, grips, frame):  # first: a held contact may pull only while stuck
                continue
            if self._drop_one(active, grips, frame):
                _prune(active, grips)
                continue
            new = [c for g, c in self.violations(frame) if g < -FEASIBILITY and c not in active
                   and not _held_as_other_view(c, active, grips)]
            if not new:
                return State(phi, theta, active, _moved_anchors(self, grips, frame), load)
            for c in _one_per_zone(new):
                other = _other_view(c, active, grips)
                if other is not None:  # one contact: a second view of it would only be redundant
                    active[c] = active.pop(other)
                    continue
                self._grip(c, active, grips, start, (load, phi))
                active[c] = 0.0
        raise NotConverged("active set did not settle")

    def _grip(self, c, active, grips, start, trial):
        """Give a newly closed contact on a frictional box its anchor: where its node landed on a
        face, or which material of the finger met a box corner (edge contacts)."""
        mu = self.friction[c[2]]
        if mu <= 0:
            return
        if c[0] == "corner":
            raise ModelRangeError("friction on a square tip's corner is not modelled by the reference "
                                  "(it models Coulomb friction at the rounded finger's nodes on a box face and at box edges)")
        if c[0] == "edge":
            phi = self._landing(c, start, trial, active, grips)
            grips[c] = Grip(np.array([self.foot_arclength(c, self.frame(phi))]), None, mu)
            active[_stick_key(c)] = 0.0
            return
        node = self.frame(trial[1])[2][c[1]]
        if np.any(_point_box(node, self.boxes[c[2]])[2]):
            raise ModelRangeError("friction of a node on a box corner is not modelled by the reference "
                                  "(it models Coulomb friction on a box face and of the finger's side on a box edge)")
        n = _point_box(node, self.boxes[c[2]])[1]
        phi = self._landing(c, start, trial, active, grips)
        grips[c] = Grip(self.frame(phi)[2][c[1]].copy(), np.array([-n[1], n[0]]), mu)
        active[_stick_key(c)] = 0.0

    def _landing(self, c, start, trial, active, grips):
        """The angles at which contact c closes during the step: the load fraction at which its gap is
        zero (Illinois regula falsi between the step's start and the trial, with the trial's contacts)."""
        gap = lambda phi: self.constraint(c, self.frame(phi))[0]
        cons = list(active)
        lam = np.array([active[a] for a in cons])
        mix = lambda x: tuple(a + x * (b - a) for a, b in zip(start.load, trial[0]))
        (a, ga), (b, gb), phi = (0.0, gap(start.phi)), (1.0, gap(trial[1])), start.phi
        for _ in range(40):
            if ga <= FEASIBILITY or abs(b - a) < 1e-12:
                break
            x = b - gb * (b - a) / (gb - ga)
            phi = self.newton(mix(x), start, cons, lam, grips)[0]
            gx = gap(phi)
            if abs(gx) < FEASIBILITY:
                break
            (a, ga), (b, gb) = ((b, gb), (x, gx)) if gx * gb < 0 else ((a, ga / 2), (x, gx))
        return phi

    def _stick_or_slip(self, active, grips, frame) -> bool:
        """Coulomb's law on the trial: stuck contacts with |T| > mu N slide (T = mu N, same sign);
        sliding ones whose displacement does not oppose T stick again. True if any changed."""
        changed = False
        for c, grip in list(grips.items()):
            normal = active[c]
            if grip.coef is None:
                tangential = active[_stick_key(c)]
                if abs(tangential) > grip.mu * normal * (1 + 1e-9) + RESIDUAL:
                    grips[c] = Grip(grip.anchor, grip.tangent, grip.mu, grip.mu * np.sign(tangential))
                    del active[_stick_key(c)]
                    changed = True
            elif grip.coef * self.tangent_gap(c, grip, frame)[0] > FEASIBILITY:
                grips[c] = Grip(grip.anchor, grip.tangent, grip.mu)
                active[_stick_key(c)] = grip.coef * normal
                changed = True
        return changed

    def _drop_one(self, active, grips, frame) -> bool:
        """Open the contact pulling the most (multiplier < 0), or an edge whose foot left its segment
        (by more than FOOT_SLACK: at a node the edge and node views are one contact, and dropping the
        edge the moment its foot crosses the node made the two trade places without end); a
        frictional edge contact moves on to the next segment instead, with its friction state."""
        for c in active:
            if c[0] == "edge" and c in grips and not -FOOT_SLACK <= self.foot(c, frame) <= 1.0 + FOOT_SLACK:
                k = c[1] - 1 if self.foot(c, frame) < 0 else c[1] + 1
                if 1 <= k <= self.n:
                    moved = (c[0], k, *c[2:])
                    active[moved], grips[moved] = active.pop(c), grips.pop(c)
                    if _stick_key(c) in active:
                        active[_stick_key(moved)] = active.pop(_stick_key(c))
                    return True
            if (c[0] == "edge" and not -FOOT_SLACK <= self.foot(c, frame) <= 1.0 + FOOT_SLACK) or (c[0] == "node" and self.beyond_end(c[1], c[2], frame)):
                del active[c]
                return True
        worst = min((c for c in active if c[0] != "stick"), key=active.get, default=None)
        if worst is not None and active[worst] < 0:
            del active[worst]
            return True
        return False


class _PointLoad:
    """A [[loads]] force on the discrete rod: its weights w_j = d(position)/d(phi_j) along nu_j (the
    segments before its arclength, the one it lies in partly), its scaled direction and schedule."""

    def __init__(self, load, rod: "DiscreteRod"):
        sigma = load.arclength / rod.L
        k = min(int(np.floor(sigma / rod.ds + 1e-9)), rod.n)
        self.w = np.zeros(rod.n)
        self.w[:k] = rod.ds
        if k < rod.n:
            self.w[k] = sigma - k * rod.ds
        self.m = min(k, rod.n - 1)  # the segment whose tangent a follower turns with
        # the midpoint rule's cell correction (DiscreteRod.cell_correction): the force kinks the moment
        # inside the cell of one joint; it misses J d^2 / 2, J = -F.nu_m the jump of dm/ds, d the offset
        # from the segment's midpoint (none in the tip's half cell, which the tip-angle equation owns)
        xi = (sigma - self.m * rod.ds) / rod.ds
        joint = self.m if xi < 0.5 else self.m + 1
        self.joint = joint if joint < rod.n else None
        self.half_d2 = ((xi - 0.5) * rod.ds) ** 2 / 2
        self.k_joint = rod.K[joint] if self.joint is not None else 0.0
        self.direction = np.array([load.direction[0], -load.direction[2]])  # (u, v) = (x, -z)
        self.follower = load.kind == "follower"
        self.ramp, self.scale = Ramp(load.force), rod.L**2 / rod.EI

    def add(self, load, tang, nu, r_phi, main) -> list:
        """Subtract the generalised force from r_phi and add its Jacobian to main (in place); a
        follower's dependence on phi_m is returned as a Woodbury term (c, u, e_m)."""
        f = self.ramp(load[0]) * load[1] * self.scale
        if f == 0.0:
            return []
        d = self.direction
        if self.follower:  # the rest direction (d_u, d_v) in the frame (t_m, nu_m)
            force = f * (d[0] * tang[self.m] + d[1] * nu[self.m])
            turned = f * (d[0] * nu[self.m] - d[1] * tang[self.m])  # d force / d phi_m
        else:
            force = f * d
        r_phi -= self.w * (nu @ force)
        main += self.w * (tang @ force)
        if self.joint is not None:
            e = -(force @ nu[self.m]) * self.half_d2 * self.k_joint  # its Jacobian is O(ds^2): left out
            r_phi[self.joint] += e
            if self.joint >= 1:
                r_phi[self.joint - 1] -= e
        if not self.follower:
            return []
        unit = np.zeros_like(self.w)
        unit[self.m] = 1.0
        return [(-1.0, self.w * (nu @ turned), unit)]


def _trial_stick(start: State):
    """A step's trial: every frictional contact held at its anchor (return mapping)."""
    active, grips = dict(start.active), {}
    for c, grip in start.grips.items():
        grips[c] = Grip(grip.anchor, grip.tangent, grip.mu)
        if grip.coef is not None:
            active[_stick_key(c)] = grip.coef * active[c]
    return active, grips


def _prune(active, grips):
    """Forget the friction of contacts that opened."""
    for c in [c for c in grips if c not in active]:
        del grips[c]
        active.pop(_stick_key(c), None)


def _moved_anchors(rod, grips, frame):
    """Grips after a converged step: a sliding contact is anchored where the step left it."""
    nodes = frame[2]
    def moved(c, g):
        if g.coef is None:
            return g
        anchor = np.array([rod.foot_arclength(c, frame)]) if c[0] == "edge" else nodes[c[1]].copy()
        return Grip(anchor, g.tangent, g.mu, g.coef)
    return {c: moved(c, g) for c, g in grips.items()}


def _woodbury(main, off, terms, rhs):
    """Solve (T + sum c u v^T) x = rhs, T symmetric tridiagonal (main, off), for the columns of rhs;
    each term is (c, v) (u = v, symmetric) or (c, u, v) (a follower load's column)."""
    ab = np.vstack([np.concatenate([[0.0], off]), main, np.concatenate([off, [0.0]])])
    try:
        solve = lambda b: solve_banded((1, 1), ab, b)
        x = solve(rhs)
        if not terms:
            return x
        U = np.column_stack([t[1] for t in terms])
        V = np.column_stack([t[-1] for t in terms])
        z = solve(U)
        cap = np.diag([1.0 / t[0] for t in terms]) + V.T @ z
        return x - z @ _small_solve(cap, V.T @ x)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise NotConverged(f"singular Newton system: {exc}") from exc


def _small_solve(a, b):
    """Dense solve of a small system (a few contacts)."""
    try:
        return np.linalg.solve(a, b)
    except np.linalg.LinAlgError as exc:
        raise NotConverged(f"degenerate contact set: {exc}") from exc


def _zone_minima(gaps):
    """1-based indices k of the local minima of gaps along the finger that penetrate."""
    g = np.concatenate([[np.inf], gaps, [np.inf]])
    k = np.flatnonzero((g[1:-1] < -FEASIBILITY) & (g[1:-1] <= g[:-2]) & (g[1:-1] <= g[2:]))
    return (k + 1).tolist()


def _other_views(c, active):
    """The active contacts that are contact c seen the other way: a box corner at node k is both the
    node k contact and the end of segment k's or k + 1's edge contact."""
    if c[0] not in ("node", "edge"):
        return []
    nodes = (c[1] - 1, c[1]) if c[0] == "edge" else (c[1],)
    return [o for o in active if o[0] in ("node", "edge") and o[0] != c[0] and o[2] == c[2]
            and ((o[1] in nodes) if c[0] == "edge" else (c[1] in (o[1] - 1, o[1])))]


def _other_view(c, active, grips):
    """The active frictionless contact that is c seen the other way (a second view would only be
    redundant), else None."""
    return next((o for o in _other_views(c, active) if o not in grips), None)


def _held_as_other_view(c, active, grips) -> bool:
    """True where a frictional contact already holds c's zone from its other view: the friction
    state stays with the view that has it."""
    return any(o in grips for o in _other_views(c, active))


def _one_per_zone(new):
    """The deepest new constraint of each obstacle (a zone's node and edge views are one contact)."""
    seen, out = set(), []
    for c in new:
        if c[2] not in seen:
            seen.add(c[2])
            out.append(c)
    return out


# ----------------------------------------------------------------------------- load path and output

class SweptPath:
    """A load path that never steps past an obstacle unseen: `step(t)` takes the subclass's
    `_raw_step(t)` and, where `physics.missed_touch` says the step from the last accepted shape may
    have passed an obstacle, undoes it (`_save`/`_restore`) and goes to t through the midpoint first,
    until each step clears every obstacle or touches it to TOUCH * L."""

    def _start_sweep(self, scenario: Scenario):
        f = scenario.finger
        s = np.linspace(0.0, f.length, 201)
        self.scenario = scenario
        self.last = (0.0, physics.Shape(s, s, 0 * s, 0 * s, 0.0, np.zeros(3), "none"))  # straight, unloaded
        self.refinements = 0  # load steps split because they may have missed a touch

    def step(self, t: float) -> physics.Shape:
        """Equilibrium at the load of time t [s], continued from the previous step."""
        return self._swept_step(t, 0)

    def _swept_step(self, t: float, depth: int) -> physics.Shape:
        t0, before = self.last
        saved = self._save()
        shape = self._raw_step(t)
        why = physics.missed_touch(self.scenario, before, shape, TOUCH * self.scenario.finger.length)
        if why is not None and t > t0:
            if depth >= MAX_SWEEP_DEPTH:
                raise ModelRangeError(f"contact not resolved along the load path: {why} at t = {t:.6g} s "
                                      f"after {depth} step halvings")
            self._restore(saved)
            self.refinements += 1
            self._swept_step((t0 + t) / 2, depth + 1)
            return self._swept_step(t, depth + 1)
        self.last = (t, shape)
        self._accepted(t)
        return shape

    def _accepted(self, t: float) -> None:
        """Called with each accepted load time [s]."""


class ContactPath(SweptPath):
    """Load continuation of the discrete elastica with contact: call `step(t)` with increasing t [s]."""

    def __init__(self, scenario: Scenario, n_segments: int = 200):
        self.rod = DiscreteRod(scenario, n_segments)
        self.state = State(np.zeros(n_segments), 0.0)
        self.load, self.solves = None, 0
        self._start_sweep(scenario)

    def _save(self):
        return self.state, self.load

    def _restore(self, saved) -> None:
        self.state, self.load = saved

    def _raw_step(self, t: float) -> physics.Shape:
        """Equilibrium at the load of time t [s], continued from the previous step, unchecked."""
        start = self.load or (t, 0.0)  # the first step ramps its load up from the straight, unloaded rod
        self.state = self._advance(start, (t, 1.0), self.state, 0)
        self.load = (t, 1.0)
        return self.shape()

    def _advance(self, lo, hi, state, depth):
        # a failed step is split in two: contacts that open or close need smaller load increments
        try:
            self.solves += 1
            return self.rod.solve(hi, state)
        except NotConverged as exc:
            if depth >= MAX_SUBSTEP_DEPTH:
                raise ModelRangeError(f"contact not resolved: {exc} at t = {hi[0]:.6g} s") from exc
        mid = ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2)
        return self._advance(mid, hi, self._advance(lo, mid, state, depth + 1), depth + 1)

    def shape(self) -> physics.Shape:
        """The current equilibrium as a physics.Shape (nodes, node curvatures, net contact force)."""
        rod, st = self.rod, self.state
        frame = rod.frame(st.phi)
        _check_self_contact(rod, frame[2])
        couple = rod.tip_couple(st, frame)  # bends the tip half-segment with the actuator's moment
        mu = rod.mu(self.load, st.theta)[0] + couple
        return physics.Shape(np.linspace(0, rod.L, rod.n + 1), frame[2][:, 0] * rod.L, -frame[2][:, 1] * rod.L,
                           _node_curvature(rod, st.phi, mu) / rod.L, st.theta + rod.ds * couple / 2,
                           self.contact_force(frame), _describe(rod, st, frame))

    def contact_force(self, frame) -> np.ndarray:
        """Net force of the finger on the obstacles, world (x, y, z) [N]."""
        return sum((c["normal_force_n"] * np.asarray(c["normal"]) + np.asarray(c["tangential_force"])
                    for c in self.contacts(frame)), np.zeros(3))

    def contacts(self, frame=None) -> list[dict]:
        """Each closed contact's force on its obstacle, world frame [N]: obstacle index, unit normal
        into the obstacle, normal force (>= 0), tangential force vector and "stick"/"slip"/"frictionless"."""
        rod, st = self.rod, self.state
        frame = rod.frame(st.phi) if frame is None else frame
        world = lambda w: np.array([w[0], 0.0, -w[1]])
        scale = rod.EI / rod.L**2
        out = []
        for c, lam in st.active.items():
            if c[0] == "stick":
                continue
            grip = st.grips.get(c)
            on_finger = 0.0 if grip is None else (st.active[_stick_key(c)] if grip.coef is None else grip.coef * lam)
            tangent = None if grip is None else (grip.tangent if grip.tangent is not None else _foot_tangent(rod, c, frame))
            tangential = -on_finger * tangent if grip is not None else np.zeros(2)
            state = "frictionless" if grip is None else ("stick" if grip.coef is None else "slip")
            out.append({"obstacle": rod.boxes[c[2]][4], "normal": world(_direction(rod, c, frame)).tolist(),
                        "normal_force_n": float(lam * scale), "tangential_force": (world(tangential) * scale).tolist(),
                        "state": state})
        return out


def _direction(rod, c, frame):
    """Unit direction of the force of the finger on the obstacle at contact c, in (u, v)."""
    t, nu, nodes, kappa = frame
    if c[0] == "node":
        return -_point_box(nodes[c[1]], rod.boxes[c[2]])[1]
    if c[0] == "corner":
        return -_point_box(rod.corner_point(c[4], frame)[0], rod.boxes[c[2]])[1]
    j, xi = c[1] - 1, rod.foot(c, frame)
    angle = np.arctan2(nu[j][1], nu[j][0]) + (xi - 0.5) * rod.ds * kappa[j]  # the curve's normal at the foot
    return c[4] * np.array([np.cos(angle), np.sin(angle)])


def _foot_tangent(rod, c, frame):
    """Unit tangent of the curve at edge contact c's foot, in (u, v) (as `_direction`'s normal)."""
    t, _, _, kappa = frame
    j = c[1] - 1
    angle = np.arctan2(t[j][1], t[j][0]) + (rod.foot(c, frame) - 0.5) * rod.ds * kappa[j]
    return np.array([np.cos(angle), np.sin(angle)])


def _node_curvature(rod, phi, mu):
    """Scaled curvature at the nodes: central differences inside, M / EI at the free tip."""
    inner = np.diff(phi) / rod.ds
    quarter = phi[0] / (rod.ds / 2)  # the clamp half-segment's curvature, at s = ds / 4
    root = quarter - (inner[0] - quarter) / 3  # linear extrapolation to s = 0
    return np.concatenate([[root], inner, [mu]])


def _check_self_contact(rod, nodes):
    """Raise where the finger would touch itself, which this reference does not model."""
    skip = int(np.ceil(2 * rod.radius / rod.ds)) + 2
    d = np.hypot(*(nodes[:, None, :] - nodes[None, :, :]).transpose(2, 0, 1))
    far = np.abs(np.subtract.outer(np.arange(rod.n + 1), np.arange(rod.n + 1))) > skip
    if np.any(d[far] < 2 * rod.radius):
        raise ModelRangeError("self-contact: the finger touches itself, which the reference does not model")


def _feature(rod, c, frame):
    if c[0] == "edge":
        return "edge"
    point = rod.corner_point(c[4], frame)[0] if c[0] == "corner" else frame[2][c[1]]
    dist, n, Hd = _point_box(point, rod.boxes[c[2]])
    if c[0] == "corner":
        return "corner of the square tip on " + ("an edge" if np.any(Hd) else _FACES[tuple(n.astype(int))])
    if np.any(Hd):
        return "edge"
    return _FACES[tuple(n.astype(int))]


_FACES = {(0, -1): "top face", (0, 1): "bottom face", (-1, 0): "-x face", (1, 0): "+x face"}


def _describe(rod, state, frame) -> str:
    """Human-readable list of the closed contacts, e.g. 'obstacle 0 edge at s = 71.5 mm'."""
    normal = [c for c in state.active if c[0] != "stick"]
    if not normal:
        return "none"
    slip = lambda c: "" if c not in state.grips else (" sticking" if state.grips[c].coef is None else " sliding")
    items = sorted((rod.boxes[c[2]][4], _feature(rod, c, frame), c[1] - (0.5 if c[0] == "edge" else 0), slip(c))
                   for c in normal)
    text = [f"obstacle {b} {feat} at s = {k * rod.ds * rod.L * 1e3:.1f} mm" + (" (tip)" if k == rod.n else "") + how
            for b, feat, k, how in items]
    kind = "Coulomb contact" if state.grips else "frictionless contact"
    return f"{kind} (discrete elastica, N = {rod.n}): " + "; ".join(text)


def equilibrium(scenario: Scenario, t: float, n_segments: int = 200, n_path: int = 40) -> physics.Shape:
    """Static equilibrium at the load of time t [s] along the same load path as model.equilibrium."""
    knots = [k for k in physics.schedule_knots(scenario) if k < t]
    path = ContactPath(scenario, n_segments)
    for ti in np.union1d(np.linspace(0.0, t, n_path + 1), knots):
        shape = path.step(float(ti))
    return shape


def discretisation_error(scenario: Scenario, t: float, n_segments: int = 200) -> dict:
    """Tip angle [rad] and contact force magnitude [N] at N and 2N segments, their Richardson
    extrapolation (second order) and the estimated error of the N-segment values."""
    coarse, fine = (equilibrium(scenario, t, n) for n in (n_segments, 2 * n_segments))
    out = {}
    for name, get in (("tip_angle", lambda s: s.tip_angle), ("force", lambda s: float(np.linalg.norm(s.contact_force)))):
        a, b = get(coarse), get(fine)
        extrapolated = b + (b - a) / 3
        out[name] = {"N": a, "2N": b, "extrapolated": extrapolated, "error_N": a - extrapolated}
    return out
