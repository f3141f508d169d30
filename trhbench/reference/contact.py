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

Code: `RodGeometry` is the rod's shape and its contacts' geometry (gaps, their derivatives, the
candidates that penetrate); `RodEquilibrium` is the solve (bending, loads and actuator, KKT Newton,
the active set with friction); `ContactPath` follows the load path. A contact is a `Contact`, its
tangential constraint a `Stick`: the keys of the active set's multipliers.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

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


class Box(NamedTuple):
    """An obstacle's section in the finger's plane, scaled by L, in (u, v) = (x, -z)."""

    u_lo: float
    u_hi: float
    v_lo: float
    v_hi: float
    index: int  # the obstacle's index in the scenario


class Contact(NamedTuple):
    """One unilateral contact constraint, the active set's key of its normal multiplier.

    kind "node": centreline node `index` (0..N) stays h/2 from box `box`; "edge": corner `corner`
    (0..3, as `_corners`) of box `box` stays h/2 from segment `index` (1..N, nodes index - 1 and
    index), on `side` of it (+1: toward the segment's normal nu, -1: against); "corner": the square
    tip's corner on `side` (+1 toward nu) stays out of box `box` (index N)."""

    kind: str
    index: int
    box: int
    corner: int = 0
    side: float = 0.0


class Stick(NamedTuple):
    """The tangential (stick) constraint of frictional contact `contact`, the active set's key of its
    tangential multiplier."""

    contact: Contact


class Candidate(NamedTuple):
    """A contact the active set may close: its gap (scaled by L; negative: it penetrates)."""

    gap: float
    contact: Contact


class Frame(NamedTuple):
    """The rod's shape at angles phi (scaled by L, in (u, v)): unit tangents and normals (rotated
    +90 deg) of the N segments, shape (N, 2); the N + 1 nodes, shape (N + 1, 2); the curvature at
    the segment midpoints, shape (N,) (central differences; the clamp mirrors phi to -phi)."""

    tangent: np.ndarray
    normal: np.ndarray
    nodes: np.ndarray
    curvature: np.ndarray


class PointBox(NamedTuple):
    """Signed distance (scaled) of a point to a box, its unit outward gradient (2,) and 2x2 Hessian
    (nonzero only where the nearest feature is a box corner)."""

    distance: float
    normal: np.ndarray
    hessian: np.ndarray


class TipCorner(NamedTuple):
    """The square tip's corner on one side: its position (u, v), the end face's unit tangent and
    normal, and the weights (N,) of the end face's angle psi on phi."""

    point: np.ndarray
    tangent: np.ndarray
    normal: np.ndarray
    weights: np.ndarray


class Gap(NamedTuple):
    """A constraint's value g (scaled), its gradient in phi (N,), the diagonal of its Hessian (N,)
    and its symmetric rank-one Hessian terms [(coefficient, vector (N,))]."""

    value: float
    grad: np.ndarray
    diag: np.ndarray
    terms: list


@dataclass(frozen=True)
class Grip:
    """Friction state of one face contact: the anchor (scaled u, v) and unit tangent of the face, and
    `coef` = None while sticking, else the friction force on the finger per unit normal force along
    the tangent (+-mu, sliding)."""

    anchor: np.ndarray
    tangent: np.ndarray
    mu: float
    coef: float | None = None


class NotConverged(Exception):
    """A Newton solve or active-set search of one load step failed (the step is then split)."""


@dataclass
class State:
    """Converged discrete equilibrium: angles phi [rad], tip angle theta [rad], contacts -> multiplier."""

    phi: np.ndarray
    theta: float
    active: dict = field(default_factory=dict)  # Contact or Stick -> scaled contact force
    grips: dict = field(default_factory=dict)  # frictional Contact -> Grip
    load: tuple = (0.0, 0.0)  # (time [s], fraction) it is the equilibrium of; (0, 0) the unloaded rod


# ----------------------------------------------------------------------------- geometry

def _point_box(p, box: Box) -> PointBox:
    """Signed distance (scaled), unit outward gradient and 2x2 Hessian of the distance from p to box."""
    lo, hi = np.array([box.u_lo, box.v_lo]), np.array([box.u_hi, box.v_hi])
    q = np.clip(p, lo, hi)
    d = p - q
    dist = float(np.hypot(*d))
    if dist > 0:
        n = d / dist
        corner = np.all(d != 0)  # outside along both axes: nearest feature is the box corner
        return PointBox(dist, n, (np.eye(2) - np.outer(n, n)) / dist if corner else np.zeros((2, 2)))
    gaps = np.array([p[0] - lo[0], hi[0] - p[0], p[1] - lo[1], hi[1] - p[1]])
    i = int(np.argmin(gaps))
    return PointBox(-float(gaps[i]), NORMALS[i], np.zeros((2, 2)))


def _points_box(points, box: Box):
    """Signed distances of many points (M, 2) to a box (scaled), shape (M,)."""
    lo, hi = np.array([box.u_lo, box.v_lo]), np.array([box.u_hi, box.v_hi])
    dlo, dhi = lo - points, points - hi
    d = np.maximum(dlo, dhi)
    outside = np.hypot(*np.maximum(d, 0).T)
    return outside + np.minimum(np.max(d, axis=1), 0)


def _corners(box: Box):
    """The box's four corners (u, v), shape (4, 2): (lo, lo), (hi, lo), (lo, hi), (hi, hi)."""
    return np.array([[box.u_lo, box.v_lo], [box.u_hi, box.v_lo], [box.u_lo, box.v_hi], [box.u_hi, box.v_hi]])


def _zone_minima(gaps):
    """1-based indices k of the local minima of gaps along the finger that penetrate."""
    g = np.concatenate([[np.inf], gaps, [np.inf]])
    k = np.flatnonzero((g[1:-1] < -FEASIBILITY) & (g[1:-1] <= g[:-2]) & (g[1:-1] <= g[2:]))
    return (k + 1).tolist()


class RodGeometry:
    """The finger of `scenario` as N midpoint segments against its obstacles (scaled by L): the shape
    at given angles, the gaps of contacts and their derivatives, and the contacts that penetrate."""

    def __init__(self, scenario: Scenario, n_segments: int):
        f = scenario.finger
        self.n, self.ds, self.L = n_segments, 1.0 / n_segments, f.length
        self.radius = f.collision_radius / self.L
        self.square = f.tip == "square"  # the end is a flat face with two corners, not a half-cylinder
        if self.square and n_segments < 2:
            raise ModelRangeError("a square tip needs at least 2 segments")
        boxes = physics.in_plane_boxes(scenario)
        self.boxes = [Box(b.x_lo / self.L, b.x_hi / self.L, -b.z_hi / self.L, -b.z_lo / self.L, b.index) for b in boxes]
        self.friction = [b.friction for b in boxes]

    def frame(self, phi) -> Frame:
        """The shape at segment angles phi (N,) [rad]."""
        t = np.column_stack([np.cos(phi), np.sin(phi)])
        nu = np.column_stack([-t[:, 1], t[:, 0]])
        nodes = np.vstack([np.zeros(2), np.cumsum(self.ds * t, axis=0)])
        ext = np.concatenate([[-phi[0]], phi, [2 * phi[-1] - phi[-2]]])
        return Frame(t, nu, nodes, (ext[2:] - ext[:-2]) / (2 * self.ds))

    # ------------------------------------------------------------------------- gaps

    def constraint(self, c: Contact, frame: Frame) -> Gap:
        """Gap g (>= 0 allowed) of contact c, its gradient in phi and its Hessian."""
        if c.kind == "node":
            return self._node_gap(c, frame)
        if c.kind == "corner":
            return self._corner_gap(c, frame)
        return self._edge_gap(c, frame)

    def corner_point(self, side, frame: Frame) -> TipCorner:
        """The square tip's corner on `side` (+1: toward +nu), with the end face's tangent and normal
        and the weights w of its angle psi = 1.5 phi_N - 0.5 phi_(N-1) on phi: the tangent angle at
        s = L extrapolated from the last two midpoints (second order)."""
        t, nu, nodes, _ = frame
        half = 0.5 * np.arctan2(t[-2, 0] * t[-1, 1] - t[-2, 1] * t[-1, 0], t[-2] @ t[-1])  # (phi_N - phi_N-1) / 2
        c, s = np.cos(half), np.sin(half)
        t_psi = np.array([c * t[-1, 0] - s * t[-1, 1], s * t[-1, 0] + c * t[-1, 1]])
        nu_psi = np.array([-t_psi[1], t_psi[0]])
        w = np.zeros(self.n)
        w[-1], w[-2] = 1.5, -0.5
        return TipCorner(nodes[-1] + side * self.radius * nu_psi, t_psi, nu_psi, w)

    def _corner_gap(self, c: Contact, frame: Frame) -> Gap:
        # corner p = node_N + side r nu(psi): node_N moves by ds nu_j per unit phi_j, psi by w
        t, nu, nodes, _ = frame
        side = c.side
        corner = self.corner_point(side, frame)
        dist, n, Hd = _point_box(corner.point, self.boxes[c.box])
        w = corner.weights
        arm = -side * self.radius * corner.tangent  # dp / dpsi
        grad = self.ds * (nu @ n) + (arm @ n) * w
        diag = -self.ds * (t @ n)
        terms = [(-side * self.radius * (corner.normal @ n), w)]  # d2p / dpsi2 = -side r nu(psi)
        if np.any(Hd):  # nearest feature a box corner: Hd = perp perp^T / dist
            perp = np.array([-n[1], n[0]])
            terms.append((1.0 / dist, self.ds * (nu @ perp) + (arm @ perp) * w))
        return Gap(dist, grad, diag, terms)

    def corner_couple(self, c: Contact, frame: Frame) -> float:
        """Scaled couple about the tip node per unit force of corner contact c: d(gap) / d(psi)."""
        corner = self.corner_point(c.side, frame)
        return float((-c.side * self.radius * corner.tangent) @ _point_box(corner.point, self.boxes[c.box]).normal)

    def _node_gap(self, c: Contact, frame: Frame) -> Gap:
        # node k moves by ds nu_j per unit phi_j for j < k
        t, nu, nodes, kappa = frame
        k = c.index
        dist, n, Hd = _point_box(nodes[k], self.boxes[c.box])
        grad, diag = np.zeros(self.n), np.zeros(self.n)
        grad[:k] = self.ds * (nu[:k] @ n)
        diag[:k] = -self.ds * (t[:k] @ n)
        terms = []
        if np.any(Hd):  # nearest feature a corner: Hd = perp perp^T / dist
            perp = np.array([-n[1], n[0]])
            v = np.zeros(self.n)
            v[:k] = self.ds * (nu[:k] @ perp)
            terms.append((1.0 / dist, v))
        return Gap(dist - self.radius, grad, diag, terms)

    def tangent_gap(self, c: Contact, grip: Grip, frame: Frame) -> Gap:
        """Tangential displacement of the finger's contact point from its anchor (scaled), its
        gradient in phi and its Hessian.

        A node contact on a face: the node along the face (node k moves by ds nu_j per unit phi_j,
        j < k). An edge contact: the finger's material under the box corner, measured along the
        segment's tangent (`_edge_slide`)."""
        if c.kind == "edge":
            return self._edge_slide(c, grip, frame)
        t, nu, nodes, _ = frame
        k, tau = c.index, grip.tangent
        grad, diag = np.zeros(self.n), np.zeros(self.n)
        grad[:k] = self.ds * (nu[:k] @ tau)
        diag[:k] = -self.ds * (t[:k] @ tau)
        return Gap(float(tau @ (nodes[k] - grip.anchor)), grad, diag, [])

    def foot_arclength(self, c: Contact, frame: Frame) -> float:
        """Scaled arclength s_f = (j + xi) ds of edge contact c's foot: which material of the finger
        lies under the box corner (a sharp corner does not roll: while it sticks, s_f stays)."""
        return (c.index - 1 + self.foot(c, frame)) * self.ds

    def _edge_slide(self, c: Contact, grip: Grip, frame: Frame) -> Gap:
        """Edge contact c: the finger's surface under the corner has moved by -(1 - side r kappa_j)
        (s_f - s_anchor) along the segment's tangent t_j (the surface, r from the centreline on the
        corner's side, is (1 - side r kappa) times as long); the factor's own variation is left out
        (it multiplies s_f - s_anchor, zero while the contact sticks)."""
        t, nu, nodes, kappa = frame
        j, side = c.index - 1, c.side
        e = _corners(self.boxes[c.box])[c.corner] - nodes[j]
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
        return Gap(scale * ((j + xi) * self.ds - grip.anchor[0]), scale * grad, scale * diag, terms)

    def _edge_gap(self, c: Contact, frame: Frame) -> Gap:
        # distance a = nu_k . (corner - node_{k-1}) of a box corner from the line of segment k
        t, nu, nodes, kappa = frame
        j, side = c.index - 1, c.side  # segment k spans nodes k-1..k; python index j = k - 1
        e = _corners(self.boxes[c.box])[c.corner] - nodes[j]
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
        return Gap(side * (a + bulge) - self.radius, side * (grad + dbulge), side * diag, terms)

    def _bulge(self, j, xi, a, frame: Frame):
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

    def foot(self, c: Contact, frame: Frame) -> float:
        """Where along segment k the corner's foot lies (0..1 on the segment)."""
        j = c.index - 1
        e = _corners(self.boxes[c.box])[c.corner] - frame.nodes[j]
        return float(frame.tangent[j] @ e) / self.ds

    # ------------------------------------------------------------------------- candidates

    def candidates(self, frame: Frame) -> list[Candidate]:
        """Penetrating contacts, the deepest of each contact zone first."""
        t, nu, nodes, kappa = frame
        out = []
        for b, box in enumerate(self.boxes):
            gaps = _points_box(nodes[1:self.n if self.square else None], box) - self.radius
            out += [Candidate(gaps[k - 1], Contact("node", k, b, 0, 0.0)) for k in _zone_minima(gaps)
                    if not self.beyond_end(k, b, frame)]
            if self.square:
                out += self._corner_candidates(b, box, frame)
            for ci, corner in enumerate(_corners(box)):
                e = corner - nodes[:-1]
                a, xi = np.sum(nu * e, axis=1), np.sum(t * e, axis=1) / self.ds
                side = np.where(a >= 0, 1.0, -1.0)
                gap = side * (a + xi * (1 - xi) * self.ds**2 * kappa / 2) - self.radius
                gaps = np.where((xi > 0) & (xi < 1), gap, np.inf)
                out += [Candidate(gaps[k - 1], Contact("edge", k, b, ci, float(np.sign(a[k - 1]))))
                        for k in _zone_minima(gaps)]
        return sorted(out, key=lambda cand: cand.gap)

    def beyond_end(self, k, b, frame: Frame) -> bool:
        """True where node k's contact point with box b (the node's disk, radius r) lies past the
        square tip's end face: there the finger's surface is the end, and its corner holds the contact."""
        if not self.square or (self.n - k) * self.ds >= self.radius:
            return False
        nodes = frame.nodes
        point = nodes[k] - self.radius * _point_box(nodes[k], self.boxes[b]).normal
        return float(self.corner_point(1.0, frame).tangent @ (point - nodes[-1])) > 0

    def _corner_candidates(self, b, box: Box, frame: Frame) -> list[Candidate]:
        """The square tip's corners inside box b; a box corner against the end face is out of range."""
        out = []
        for side in (1.0, -1.0):
            gap = _point_box(self.corner_point(side, frame).point, box).distance
            if gap < -FEASIBILITY:
                out.append(Candidate(gap, Contact("corner", self.n, b, 0, side)))
        end = self.corner_point(1.0, frame)
        for q in _corners(box):
            along, across = end.tangent @ (q - frame.nodes[-1]), end.normal @ (q - frame.nodes[-1])
            if -self.radius + abs(across) < along < -FEASIBILITY:  # nearer the end face than the sides
                raise ModelRangeError("a box edge against the square tip's end face is not modelled by the reference")
        return out

    # ------------------------------------------------------------------------- output

    def force_direction(self, c: Contact, frame: Frame):
        """Unit direction of the force of the finger on the obstacle at contact c, in (u, v)."""
        t, nu, nodes, kappa = frame
        if c.kind == "node":
            return -_point_box(nodes[c.index], self.boxes[c.box]).normal
        if c.kind == "corner":
            return -_point_box(self.corner_point(c.side, frame).point, self.boxes[c.box]).normal
        j, xi = c.index - 1, self.foot(c, frame)
        angle = np.arctan2(nu[j][1], nu[j][0]) + (xi - 0.5) * self.ds * kappa[j]  # the curve's normal at the foot
        return c.side * np.array([np.cos(angle), np.sin(angle)])

    def foot_tangent(self, c: Contact, frame: Frame):
        """Unit tangent of the curve at edge contact c's foot, in (u, v) (as `force_direction`'s normal)."""
        t, _, _, kappa = frame
        j = c.index - 1
        angle = np.arctan2(t[j][1], t[j][0]) + (self.foot(c, frame) - 0.5) * self.ds * kappa[j]
        return np.array([np.cos(angle), np.sin(angle)])

    def feature(self, c: Contact, frame: Frame) -> str:
        """What of the obstacle contact c touches: "edge", a face, or the square tip's corner on one."""
        if c.kind == "edge":
            return "edge"
        point = self.corner_point(c.side, frame).point if c.kind == "corner" else frame.nodes[c.index]
        dist, n, Hd = _point_box(point, self.boxes[c.box])
        if c.kind == "corner":
            return "corner of the square tip on " + ("an edge" if np.any(Hd) else _FACES[tuple(n.astype(int))])
        if np.any(Hd):
            return "edge"
        return _FACES[tuple(n.astype(int))]

    def node_curvature(self, phi, moment):
        """Scaled curvature at the nodes: central differences inside, the scaled moment M L / EI at
        the free tip."""
        inner = np.diff(phi) / self.ds
        quarter = phi[0] / (self.ds / 2)  # the clamp half-segment's curvature, at s = ds / 4
        root = quarter - (inner[0] - quarter) / 3  # linear extrapolation to s = 0
        return np.concatenate([[root], inner, [moment]])

    def check_self_contact(self, nodes) -> None:
        """Raise where the finger would touch itself, which this reference does not model."""
        skip = int(np.ceil(2 * self.radius / self.ds)) + 2
        d = np.hypot(*(nodes[:, None, :] - nodes[None, :, :]).transpose(2, 0, 1))
        far = np.abs(np.subtract.outer(np.arange(self.n + 1), np.arange(self.n + 1))) > skip
        if np.any(d[far] < 2 * self.radius):
            raise ModelRangeError("self-contact: the finger touches itself, which the reference does not model")


_FACES = {(0, -1): "top face", (0, 1): "bottom face", (-1, 0): "-x face", (1, 0): "+x face"}


# ----------------------------------------------------------------------------- the equilibrium

class RodEquilibrium:
    """The equilibrium of the discrete rod of `scenario` (scaled): bending, loads and the actuator's
    moment, with unilateral contacts and Coulomb friction on its `geometry`; `solve` is one load step
    (KKT Newton inside an active-set search)."""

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
        self.geometry = RodGeometry(scenario, n_segments)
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

    def moment(self, load, theta):
        """Scaled actuator moment M L / EI at load = (time [s], fraction) and its derivative in theta."""
        clamp = lambda th: min(max(th, -2 * np.pi + 1e-6), 2 * np.pi - 1e-6)
        m = lambda th: self.act.moment(load[0], clamp(th)) * self.L / self.EI * load[1]
        eps = 1e-7
        return m(theta), (m(theta + eps) - m(theta - eps)) / (2 * eps)

    def tip_couple(self, state: State, frame: Frame) -> float:
        """Scaled couple about the tip node of the square tip's corner forces (0 for a rounded tip)."""
        return sum(lam * self.geometry.corner_couple(c, frame) for c, lam in state.active.items()
                   if isinstance(c, Contact) and c.kind == "corner")

    # ------------------------------------------------------------------------- KKT Newton

    def newton_step(self, load, phi, theta, active, lam, grips=None):
        """Residual norm and Newton step (dphi, dtheta, dlambda) of the KKT equations.

        The tip-angle equation is eliminated; the phi block is tridiagonal plus low rank, solved
        with a banded LU and Woodbury, and the contacts by their Schur complement (no dense n x n
        algebra: O(n m) per step for m contacts)."""
        n, m = self.n, len(active)
        frame = self.geometry.frame(phi)
        tang, nu = frame.tangent, frame.normal
        mu, dmu = self.moment(load, theta)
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

    def _row(self, c, frame: Frame, grips):
        """One constraint's gap, its gradient, Hessian (diagonal, rank-one terms) and the gradient its
        multiplier acts along (the gap's, plus a sliding contact's friction along the tangent)."""
        geo = self.geometry
        if isinstance(c, Stick):
            g, grad, diag, terms = geo.tangent_gap(c.contact, grips[c.contact], frame)
            return g, grad, diag, terms, grad
        g, grad, diag, rank_one = geo.constraint(c, frame)
        acts = grad + self.cell_correction(c, frame)
        grip = grips.get(c)
        if grip is not None and grip.coef is not None:
            _, t_grad, t_diag, t_terms = geo.tangent_gap(c, grip, frame)
            acts, diag = acts + grip.coef * t_grad, diag + grip.coef * t_diag
            rank_one = rank_one + [(grip.coef * k, v) for k, v in t_terms]
        return g, grad, diag, rank_one, acts

    def cell_correction(self, c: Contact, frame: Frame):
        """Generalised force per unit multiplier that makes a point force inside a joint's cell exact.

        A joint's rotation stands for the integral of the curvature over its cell (segment midpoint to
        midpoint), taken by the midpoint rule; a point force at s_c inside the cell kinks the moment
        there, and the rule misses J d^2 / 2 (J the jump of dm/ds, d the distance from s_c to the
        segment midpoint). Without it the error is O(ds^2) with a factor that jumps with where s_c falls
        in its cell, so that refinement does not converge smoothly."""
        out = np.zeros(self.n)
        if c.kind == "corner":
            return self._corner_couple_correction(c, frame)
        if c.kind != "edge":
            return out  # node contacts sit at the cell centre: a smooth O(ds^2), like the loads
        xi = self.geometry.foot(c, frame)
        joint = c.index - 1 if xi < 0.5 else c.index
        if joint >= self.n:
            return out  # the tip half-cell: the tip angle equation uses M / EI there
        extra = -c.side * ((xi - 0.5) * self.ds) ** 2 / 2  # rotation per unit multiplier (J = -side lambda)
        out[joint] = -extra * self.K[joint]
        if joint >= 1:
            out[joint - 1] = extra * self.K[joint]
        return out

    def _corner_couple_correction(self, c: Contact, frame: Frame):
        """Moves a corner force's couple about the tip node from the end face's angle weights w onto
        phi_N alone: the couple acts beyond the last joint, like the actuator's moment, while w only
        places the corner (the geometry's second order)."""
        couple, w = self.geometry.corner_couple(c, frame), self.geometry.corner_point(c.side, frame).weights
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

    # ------------------------------------------------------------------------- active set and friction

    def solve(self, load, start: State) -> State:
        """Equilibrium at load = (time [s], fraction of that load) from the converged `start`,
        with its contact set updated."""
        geo = self.geometry
        active, grips = _trial_stick(start)
        for _ in range(MAX_ACTIVE_SET_PASSES):
            cons = list(active)
            phi, theta, lam = self.newton(load, start, cons, np.array([active[c] for c in cons]), grips)
            active = dict(zip(cons, lam))
            frame = geo.frame(phi)
            if self._stick_or_slip(active, grips, frame):  # first: a held contact may pull only while stuck
                continue
            if self._drop_one(active, grips, frame):
                _prune(active, grips)
                continue
            new = [cand.contact for cand in geo.candidates(frame) if cand.gap < -FEASIBILITY
                   and cand.contact not in active and not _held_as_other_view(cand.contact, active, grips)]
            if not new:
                return State(phi, theta, active, _moved_anchors(geo, grips, frame), load)
            for c in _one_per_zone(new):
                other = _other_view(c, active, grips)
                if other is not None:  # one contact: a second view of it would only be redundant
                    active[c] = active.pop(other)
                    continue
                self._grip(c, active, grips, start, load, phi)
                active[c] = 0.0
        raise NotConverged("active set did not settle")

    def _grip(self, c: Contact, active, grips, start: State, load, phi):
        """Give a newly closed contact on a frictional box its anchor: where its node landed on a
        face, or which material of the finger met a box corner (edge contacts); `phi` is the step's
        trial at `load`."""
        geo = self.geometry
        mu = geo.friction[c.box]
        if mu <= 0:
            return
        if c.kind == "corner":
            raise ModelRangeError("friction on a square tip's corner is not modelled by the reference "
                                  "(it models Coulomb friction at the rounded finger's nodes on a box face and at box edges)")
        if c.kind == "edge":
            landed = self._landing(c, start, load, phi, active, grips)
            grips[c] = Grip(np.array([geo.foot_arclength(c, geo.frame(landed))]), None, mu)
            active[Stick(c)] = 0.0
            return
        node = geo.frame(phi).nodes[c.index]
        if np.any(_point_box(node, geo.boxes[c.box]).hessian):
            raise ModelRangeError("friction of a node on a box corner is not modelled by the reference "
                                  "(it models Coulomb friction on a box face and of the finger's side on a box edge)")
        n = _point_box(node, geo.boxes[c.box]).normal
        landed = self._landing(c, start, load, phi, active, grips)
        grips[c] = Grip(geo.frame(landed).nodes[c.index].copy(), np.array([-n[1], n[0]]), mu)
        active[Stick(c)] = 0.0

    def _landing(self, c: Contact, start: State, load, phi, active, grips):
        """The angles at which contact c closes during the step to the trial `phi` at `load`: the load
        fraction at which its gap is zero (Illinois regula falsi between the step's start and the
        trial, with the trial's contacts)."""
        gap = lambda angles: self.geometry.constraint(c, self.geometry.frame(angles)).value
        cons = list(active)
        lam = np.array([active[a] for a in cons])
        mix = lambda x: tuple(a + x * (b - a) for a, b in zip(start.load, load))
        (a, ga), (b, gb), landed = (0.0, gap(start.phi)), (1.0, gap(phi)), start.phi
        for _ in range(40):
            if ga <= FEASIBILITY or abs(b - a) < 1e-12:
                break
            x = b - gb * (b - a) / (gb - ga)
            landed = self.newton(mix(x), start, cons, lam, grips)[0]
            gx = gap(landed)
            if abs(gx) < FEASIBILITY:
                break
            (a, ga), (b, gb) = ((b, gb), (x, gx)) if gx * gb < 0 else ((a, ga / 2), (x, gx))
        return landed

    def _stick_or_slip(self, active, grips, frame: Frame) -> bool:
        """Coulomb's law on the trial: stuck contacts with |T| > mu N slide (T = mu N, same sign);
        sliding ones whose displacement does not oppose T stick again. True if any changed."""
        changed = False
        for c, grip in list(grips.items()):
            normal = active[c]
            if grip.coef is None:
                tangential = active[Stick(c)]
                if abs(tangential) > grip.mu * normal * (1 + 1e-9) + RESIDUAL:
                    grips[c] = Grip(grip.anchor, grip.tangent, grip.mu, grip.mu * np.sign(tangential))
                    del active[Stick(c)]
                    changed = True
            elif grip.coef * self.geometry.tangent_gap(c, grip, frame).value > FEASIBILITY:
                grips[c] = Grip(grip.anchor, grip.tangent, grip.mu)
                active[Stick(c)] = grip.coef * normal
                changed = True
        return changed

    def _drop_one(self, active, grips, frame: Frame) -> bool:
        """Open the contact pulling the most (multiplier < 0), or an edge whose foot left its segment
        (by more than FOOT_SLACK: at a node the edge and node views are one contact, and dropping the
        edge the moment its foot crosses the node made the two trade places without end); a
        frictional edge contact moves on to the next segment instead, with its friction state."""
        geo = self.geometry
        for c in active:
            if isinstance(c, Stick):
                continue
            off_segment = c.kind == "edge" and not -FOOT_SLACK <= geo.foot(c, frame) <= 1.0 + FOOT_SLACK
            if off_segment and c in grips:
                k = c.index - 1 if geo.foot(c, frame) < 0 else c.index + 1
                if 1 <= k <= self.n:
                    moved = c._replace(index=k)
                    active[moved], grips[moved] = active.pop(c), grips.pop(c)
                    if Stick(c) in active:
                        active[Stick(moved)] = active.pop(Stick(c))
                    return True
            if off_segment or (c.kind == "node" and geo.beyond_end(c.index, c.box, frame)):
                del active[c]
                return True
        worst = min((c for c in active if isinstance(c, Contact)), key=active.get, default=None)
        if worst is not None and active[worst] < 0:
            del active[worst]
            return True
        return False


class _PointLoad:
    """A [[loads]] force on the discrete rod: its weights w_j = d(position)/d(phi_j) along nu_j (the
    segments before its arclength, the one it lies in partly), its scaled direction and schedule."""

    def __init__(self, load, rod: RodEquilibrium):
        sigma = load.arclength / rod.L
        k = min(int(np.floor(sigma / rod.ds + 1e-9)), rod.n)
        self.w = np.zeros(rod.n)
        self.w[:k] = rod.ds
        if k < rod.n:
            self.w[k] = sigma - k * rod.ds
        self.m = min(k, rod.n - 1)  # the segment whose tangent a follower turns with
        # the midpoint rule's cell correction (RodEquilibrium.cell_correction): the force kinks the moment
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
            active[Stick(c)] = grip.coef * active[c]
    return active, grips


def _prune(active, grips):
    """Forget the friction of contacts that opened."""
    for c in [c for c in grips if c not in active]:
        del grips[c]
        active.pop(Stick(c), None)


def _moved_anchors(geometry: RodGeometry, grips, frame: Frame):
    """Grips after a converged step: a sliding contact is anchored where the step left it."""
    def moved(c, g):
        if g.coef is None:
            return g
        anchor = np.array([geometry.foot_arclength(c, frame)]) if c.kind == "edge" else frame.nodes[c.index].copy()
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


def _other_views(c: Contact, active) -> list[Contact]:
    """The active contacts that are contact c seen the other way: a box corner at node k is both the
    node k contact and the end of segment k's or k + 1's edge contact."""
    if c.kind not in ("node", "edge"):
        return []
    nodes = (c.index - 1, c.index) if c.kind == "edge" else (c.index,)
    return [o for o in active if isinstance(o, Contact) and o.kind in ("node", "edge") and o.kind != c.kind
            and o.box == c.box and ((o.index in nodes) if c.kind == "edge" else (c.index in (o.index - 1, o.index)))]


def _other_view(c: Contact, active, grips) -> Contact | None:
    """The active frictionless contact that is c seen the other way (a second view would only be
    redundant), else None."""
    return next((o for o in _other_views(c, active) if o not in grips), None)


def _held_as_other_view(c: Contact, active, grips) -> bool:
    """True where a frictional contact already holds c's zone from its other view: the friction
    state stays with the view that has it."""
    return any(o in grips for o in _other_views(c, active))


def _one_per_zone(new: list[Contact]) -> list[Contact]:
    """The deepest new contact of each obstacle (a zone's node and edge views are one contact)."""
    seen, out = set(), []
    for c in new:
        if c.box not in seen:
            seen.add(c.box)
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
        self.rod = RodEquilibrium(scenario, n_segments)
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
        rod, geo, st = self.rod, self.rod.geometry, self.state
        frame = geo.frame(st.phi)
        geo.check_self_contact(frame.nodes)
        couple = rod.tip_couple(st, frame)  # bends the tip half-segment with the actuator's moment
        moment = rod.moment(self.load, st.theta)[0] + couple
        return physics.Shape(np.linspace(0, rod.L, rod.n + 1), frame.nodes[:, 0] * rod.L, -frame.nodes[:, 1] * rod.L,
                             geo.node_curvature(st.phi, moment) / rod.L, st.theta + rod.ds * couple / 2,
                             self.contact_force(frame), _describe(geo, st, frame))

    def contact_force(self, frame: Frame) -> np.ndarray:
        """Net force of the finger on the obstacles, world (x, y, z) [N]."""
        return sum((c["normal_force_n"] * np.asarray(c["normal"]) + np.asarray(c["tangential_force"])
                    for c in self.contacts(frame)), np.zeros(3))

    def contacts(self, frame: Frame | None = None) -> list[dict]:
        """Each closed contact's force on its obstacle, world frame [N]: obstacle index, unit normal
        into the obstacle, normal force (>= 0), tangential force vector and "stick"/"slip"/"frictionless"."""
        rod, geo, st = self.rod, self.rod.geometry, self.state
        frame = geo.frame(st.phi) if frame is None else frame
        world = lambda w: np.array([w[0], 0.0, -w[1]])
        scale = rod.EI / rod.L**2
        out = []
        for c, lam in st.active.items():
            if isinstance(c, Stick):
                continue
            grip = st.grips.get(c)
            on_finger = 0.0 if grip is None else (st.active[Stick(c)] if grip.coef is None else grip.coef * lam)
            tangent = None if grip is None else (grip.tangent if grip.tangent is not None else geo.foot_tangent(c, frame))
            tangential = -on_finger * tangent if grip is not None else np.zeros(2)
            state = "frictionless" if grip is None else ("stick" if grip.coef is None else "slip")
            out.append({"obstacle": geo.boxes[c.box].index, "normal": world(geo.force_direction(c, frame)).tolist(),
                        "normal_force_n": float(lam * scale), "tangential_force": (world(tangential) * scale).tolist(),
                        "state": state})
        return out


def _describe(geo: RodGeometry, state: State, frame: Frame) -> str:
    """Human-readable list of the closed contacts, e.g. 'obstacle 0 edge at s = 71.5 mm'."""
    normal = [c for c in state.active if isinstance(c, Contact)]
    if not normal:
        return "none"
    slip = lambda c: "" if c not in state.grips else (" sticking" if state.grips[c].coef is None else " sliding")
    items = sorted((geo.boxes[c.box].index, geo.feature(c, frame), c.index - (0.5 if c.kind == "edge" else 0), slip(c))
                   for c in normal)
    text = [f"obstacle {b} {feat} at s = {k * geo.ds * geo.L * 1e3:.1f} mm" + (" (tip)" if k == geo.n else "") + how
            for b, feat, k, how in items]
    kind = "Coulomb contact" if state.grips else "frictionless contact"
    return f"{kind} (discrete elastica, N = {geo.n}): " + "; ".join(text)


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
