"""Physics shared by the reference and every backend: fluid loads, obstacle geometry, chain discretisation.

One definition of each, so that engines differ only in how they integrate the same loads
(docs/physics.md). All SI; the finger bends in the x–z plane, obstacles are axis-aligned boxes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:  # the physics layer sits below the spec: it reads a Scenario's fields, never imports it
    from trhbench.spec import Scenario


# ----------------------------------------------------------------------------- finger state


@dataclass
class Shape:
    """Equilibrium centreline: arclength s [m], x, z [m], curvature [1/m] (positive curls toward -z)."""

    s: np.ndarray
    x: np.ndarray
    z: np.ndarray
    curvature: np.ndarray
    tip_angle: float  # [rad]
    contact_force: np.ndarray  # (3,) net force of the finger on the obstacles [N]
    contact: str  # "none" or a description of the contact the reference assumed


def schedule_knots(scenario: Scenario) -> list[float]:
    """Times [s] of the actuator's and the point loads' schedule knots (where the load path has a kink)."""
    act = scenario.actuator
    knots = set((act.pressure or act.moment)[0])
    for load in scenario.loads:
        knots.update(load.force[0])
    return sorted(knots)


# ----------------------------------------------------------------------------- fluid loads


def drag_factor(scenario: Scenario) -> float:
    """Factor k = 1/2 C_D rho b of the quadratic normal drag per unit length, f = -k |v_n| v_n [kg/m^2]."""
    env = scenario.environment
    return 0.5 * env.drag_coefficient * env.fluid_density * scenario.finger.width


def drag_per_length(scenario: Scenario, v_normal):
    """Quadratic normal drag (seed eq 13 per unit length) [N/m], opposing v_normal [m/s]."""
    return -drag_factor(scenario) * np.abs(v_normal) * v_normal


def added_mass_per_length(scenario: Scenario) -> float:
    """Added mass of the strip moving normal to its face [kg/m]: C_a rho pi (b/2)^2 (DNV-RP-H103)."""
    env, f = scenario.environment, scenario.finger
    return env.added_mass_coefficient * env.fluid_density * math.pi * (f.width / 2) ** 2


def net_weight_per_length(scenario: Scenario) -> np.ndarray:
    """Weight minus buoyancy (seed eq 17) per unit length, world (x, y, z) [N/m]."""
    f, env = scenario.finger, scenario.environment
    return (f.mass_per_length - env.fluid_density * f.area) * np.asarray(env.gravity)


def link_added_inertia(scenario: Scenario, lengths):
    """Added mass of straight links of `lengths` [m] in normal motion: translation m_a l [kg] and
    rotation about the link centre m_a l^3 / 12 [kg*m^2] (the strip's normal flow, integrated)."""
    lengths = np.asarray(lengths, float)
    m_a = added_mass_per_length(scenario)
    return m_a * lengths, m_a * lengths**3 / 12


def has_out_of_plane_gravity(scenario: Scenario) -> bool:
    """True when gravity has a y component (it would bend the finger out of the x–z plane)."""
    return abs(scenario.environment.gravity[1]) > 1e-12


# ----------------------------------------------------------------------------- obstacles


@dataclass(frozen=True)
class Box:
    """An obstacle's section in the x–z plane: centre (x, z), half sizes (hx, hz) [m], friction [-],
    and its index in `scenario.obstacles`; x_lo, x_hi, z_lo, z_hi are its bounds [m]."""

    index: int
    x: float
    z: float
    hx: float
    hz: float
    friction: float
    x_lo: float = field(init=False, repr=False, compare=False)
    x_hi: float = field(init=False, repr=False, compare=False)
    z_lo: float = field(init=False, repr=False, compare=False)
    z_hi: float = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        bounds = {"x_lo": self.x - self.hx, "x_hi": self.x + self.hx, "z_lo": self.z - self.hz, "z_hi": self.z + self.hz}
        for name, value in bounds.items():  # frozen: set once, here
            object.__setattr__(self, name, value)

    def corners(self) -> list[tuple[float, float]]:
        """(x, z) corners [m], counter-clockwise from (x_lo, z_lo)."""
        return [(self.x_lo, self.z_lo), (self.x_hi, self.z_lo), (self.x_hi, self.z_hi), (self.x_lo, self.z_hi)]

    def signed_distance(self, x, z):
        """Signed distance [m] of points (x, z) to the rectangle (negative inside), with the outward
        unit normal (nx, nz) of the nearest surface point."""
        return box_signed_distance(np.asarray(x) - self.x, np.asarray(z) - self.z, self.hx, self.hz)


def overlaps_width(obstacle, finger) -> bool:
    """True when the obstacle's y extent overlaps the finger's width (otherwise planar motion never meets it)."""
    py, sy = obstacle.position[1], obstacle.size[1]
    return py - sy / 2 < finger.width / 2 and py + sy / 2 > -finger.width / 2


def in_plane_boxes(scenario: Scenario) -> list[Box]:
    """The obstacles the finger can touch (overlapping its width), as x–z sections."""
    out = []
    for i, ob in enumerate(scenario.obstacles):
        if overlaps_width(ob, scenario.finger):
            (px, _, pz), (sx, _, sz) = ob.position, ob.size
            out.append(Box(i, px, pz, sx / 2, sz / 2, ob.friction))
    return out


def box_signed_distance(dx, dz, hx: float, hz: float):
    """Signed distance [m] of points at offsets (dx, dz) from a rectangle's centre to the rectangle of
    half sizes (hx, hz), negative inside, and the outward unit normal (nx, nz) of the nearest surface point."""
    qx, qz = np.abs(dx) - hx, np.abs(dz) - hz
    ox, oz = np.maximum(qx, 0.0), np.maximum(qz, 0.0)
    outside = np.hypot(ox, oz)
    dist = outside + np.minimum(np.maximum(qx, qz), 0.0)
    sx, sz = np.sign(dx) + (dx == 0), np.sign(dz) + (dz == 0)
    safe = np.maximum(outside, 1e-15)
    face_x = qx >= qz  # inside (or on a face): the nearer face is the one of the larger q
    nx = np.where(outside > 0, sx * ox / safe, np.where(face_x, sx, 0.0))
    nz = np.where(outside > 0, sz * oz / safe, np.where(face_x, 0.0, sz))
    return dist, nx, nz


def segment_box_distance(ax, az, bx, bz, box: Box):
    """Distance [m] from each segment (ax, az)-(bx, bz) to the rectangle `box` (0 where it enters it).

    The distance between a segment and a convex polygon is attained at an endpoint of one of them,
    unless they intersect (Liang-Barsky clipping of the segment against the rectangle)."""
    ax, az, bx, bz = (np.asarray(v, float) for v in (ax, az, bx, bz))
    dx, dz = bx - ax, bz - az
    t0, t1 = np.zeros_like(ax), np.ones_like(ax)
    miss = np.zeros(ax.shape, bool)
    for p, q in ((-dx, ax - box.x_lo), (dx, box.x_hi - ax), (-dz, az - box.z_lo), (dz, box.z_hi - az)):
        parallel = p == 0
        miss |= parallel & (q < 0)
        r = np.divide(q, p, out=np.zeros_like(q), where=~parallel)
        t0 = np.where(~parallel & (p < 0), np.maximum(t0, r), t0)
        t1 = np.where(~parallel & (p > 0), np.minimum(t1, r), t1)
    hits = ~miss & (t0 <= t1)
    ends = [np.maximum(box.signed_distance(x, z)[0], 0.0) for x, z in ((ax, az), (bx, bz))]
    length2 = np.maximum(dx * dx + dz * dz, 1e-300)
    for cx, cz in box.corners():
        t = np.clip(((cx - ax) * dx + (cz - az) * dz) / length2, 0.0, 1.0)
        ends.append(np.hypot(ax + t * dx - cx, az + t * dz - cz))
    return np.where(hits, 0.0, np.min(ends, axis=0))


def missed_touch(scenario: Scenario, a: Shape, b: Shape, touch: float, bulge: float = 0.15) -> str | None:
    """Why the load step from centreline `a` to `b` may have passed an obstacle unseen, else None.

    Each centreline point is taken to move along its chord a -> b, with its contact disc (radius
    `scenario.finger.collision_radius`; a square tip's end is its two corners). The step may have
    missed a touch where a chord comes nearer an obstacle than both its ends by more than `touch`
    [m] (it went through), or where a point clear of the obstacle at both ends passes it within
    `bulge` times its own travel (the true path is an arc bowing off the chord by about a tenth of
    the travel per radian turned, so the chord alone cannot clear it)."""
    radius = scenario.finger.collision_radius
    xb, zb = np.interp(a.s, b.s, b.x), np.interp(a.s, b.s, b.z)
    ends = [(a.x, a.z), (xb, zb)]
    discs = np.full(a.s.size, radius)
    if scenario.finger.tip == "square":  # the end face: its two corners, and no disc beyond it
        keep = a.s <= a.s[-1] - radius + 1e-12
        ends = [_with_corners(x, z, keep, radius) for x, z in ends]
        discs = np.concatenate([discs[keep], [0.0, 0.0]])
    (ax, az), (bx, bz) = ends
    travel = np.hypot(bx - ax, bz - az)
    for box in in_plane_boxes(scenario):
        da, db = (box.signed_distance(x, z)[0] - discs for x, z in ends)
        chord = segment_box_distance(ax, az, bx, bz, box) - discs
        through = chord < np.minimum(np.minimum(da, db), 0.0) - touch
        grazed = (da > touch) & (db > touch) & (chord < bulge * travel)
        if np.any(through):
            return f"the step passes through obstacle {box.index}"
        if np.any(grazed):
            return f"the step passes within {np.min(chord[grazed]) * 1e3:.3g} mm of obstacle {box.index}"
    return None


def _with_corners(x, z, keep, radius):
    """Centreline points kept, then the square tip's two corners, at the last segment's normal."""
    tx, tz = x[-1] - x[-2], z[-1] - z[-2]
    norm = max(np.hypot(tx, tz), 1e-300)
    nx, nz = -tz / norm * radius, tx / norm * radius
    return (np.concatenate([x[keep], [x[-1] + nx, x[-1] - nx]]),
            np.concatenate([z[keep], [z[-1] + nz, z[-1] - nz]]))


# ----------------------------------------------------------------------------- chain discretisation


class StaggeredChain(NamedTuple):
    """Rigid-link chain with joints at the cell centres s_j = (j + 1/2) l, l = L / n: the half link
    [0, l/2] belongs to the clamp, then n - 1 links of length l and a half link l/2 at the tip, so
    each joint carries the bending of one length l (second-order curvature, exact tip angle under
    a uniform moment)."""

    link: float  # l [m]
    lengths: np.ndarray  # (n,) moving link lengths [m]
    joints: np.ndarray  # (n,) joint arclengths s_j [m]


class ChainLoad(NamedTuple):
    """A [[loads]] force on a staggered chain: its moving link, its distance along the link from the
    joint [m], its magnitude schedule (a Ramp), its direction (x, z) and whether it follows the link."""

    link: int
    along: float
    ramp: object
    direction: tuple
    follower: bool


def chain_loads(scenario: Scenario, chain: StaggeredChain, notes: list) -> list[ChainLoad]:
    """The scenario's point loads on the chain's moving links; a load on the clamp's half link
    [0, l/2], which does not move, is left out with a note."""
    from trhbench.physics.actuation import Ramp

    out = []
    for ld in scenario.loads:
        k = int(np.searchsorted(chain.joints, ld.arclength, side="right")) - 1
        if k < 0:
            notes.append(f"a point load at s = {ld.arclength:g} m acts on the clamp's half link: no effect")
            continue
        out.append(ChainLoad(k, ld.arclength - float(chain.joints[k]), Ramp(ld.force),
                             (ld.direction[0], ld.direction[2]), ld.kind == "follower"))
    return out


def follower_direction(direction: tuple, chord_x: float, chord_z: float) -> tuple[float, float]:
    """A follower load's rest direction (x, z), given on the straight finger (tangent +x), turned with
    the chord (chord_x, chord_z) [m] of the element that carries it: its world direction (x, z)."""
    norm = math.hypot(chord_x, chord_z)
    tx, tz = chord_x / norm, chord_z / norm
    dx, dz = direction
    return tx * dx - tz * dz, tz * dx + tx * dz


def staggered_chain(length: float, n: int) -> StaggeredChain:
    """The staggered chain of n joints along a finger of `length` [m]."""
    link = length / n
    lengths = np.full(n, link)
    lengths[-1] = link / 2
    return StaggeredChain(link, lengths, (np.arange(n) + 0.5) * link)
