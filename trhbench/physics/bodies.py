"""Free rigid bodies and placed fingers as 3-D solids: frames, volumes, fluid loads, and whether two
overlap (issue 30). All SI, world frame.

A solid is a box, sphere or cylinder with a centre and a rotation; a finger at rest is the box of its
straight strip (length x width x contact envelope). Overlap is decided by GJK on the solids'
support functions (the distance between two convex sets), so every pair of shapes takes one code
path; solids that only touch do not overlap (a sample may rest on an obstacle).
"""
from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:  # the physics layer sits below the spec: it reads a Scenario's fields, never imports it
    from trhbench.spec import Scenario

# Defaults by shape, choices within DNV-RP-H103 / DNV-RP-N103 (REFERENCE.md §2): drag on the
# projected area at Re ~ 1e3-1e5 (a cube face-on 1.05, a sphere 0.5, a cylinder in cross-flow 1.2),
# added mass as a fraction of the displaced fluid's mass (a cube 0.69, a sphere 0.5 exactly in
# potential flow, a long cylinder in cross-flow 1.0, an upper bound for a short one).
DRAG_COEFFICIENT = {"box": 1.05, "sphere": 0.5, "cylinder": 1.2}
ADDED_MASS_COEFFICIENT = {"box": 0.69, "sphere": 0.5, "cylinder": 1.0}
SIZE_COUNT = {"box": 3, "sphere": 1, "cylinder": 2}  # box (x, y, z) edges; sphere (diameter,); cylinder (diameter, length)
TOUCH = 1e-7  # solids shrunk by this fraction of their size still meet: they overlap (closer only touch)


def rotation_matrix(rotation_vector) -> np.ndarray:
    """The rotation of a rotation vector (axis times angle [rad]), shape (3, 3) (Rodrigues)."""
    r = np.asarray(rotation_vector, float)
    angle = float(np.linalg.norm(r))
    if angle == 0.0:
        return np.eye(3)
    k = r / angle
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * cross + (1 - math.cos(angle)) * cross @ cross


def volume(shape: str, size) -> float:
    """Volume [m^3] of a body of `shape` with full extents `size` [m] (SIZE_COUNT says which)."""
    if shape == "box":
        return float(np.prod(size))
    if shape == "sphere":
        return math.pi * size[0] ** 3 / 6
    return math.pi * size[0] ** 2 / 4 * size[1]


class Solid(NamedTuple):
    """A convex solid: `kind` (box, sphere, cylinder), centre (3,) [m], rotation (3, 3) whose columns
    are its axes, and `half`: the box's half edges (3,), the sphere's (radius,), the cylinder's
    (radius, half length) with its axis the third column of `rotation`."""

    kind: str
    centre: np.ndarray
    rotation: np.ndarray
    half: tuple

    @property
    def radius(self) -> float:
        """Radius of the smallest sphere about the centre that holds the solid [m]."""
        return float(np.linalg.norm(self.half)) if self.kind != "sphere" else self.half[0]

    def support(self, d: np.ndarray) -> np.ndarray:
        """The solid's farthest point in direction d (3,) [m]."""
        local = self.rotation.T @ d
        if self.kind == "box":
            return self.centre + self.rotation @ (np.where(local >= 0, 1.0, -1.0) * self.half)
        if self.kind == "sphere":
            return self.centre + self.half[0] * d / max(np.linalg.norm(d), 1e-300)
        radial = np.hypot(local[0], local[1])
        rim = self.half[0] * local[:2] / radial if radial > 0 else np.zeros(2)
        return self.centre + self.rotation @ np.array([rim[0], rim[1], math.copysign(self.half[1], local[2])])

    def shrunk(self, factor: float) -> "Solid":
        """The same solid scaled about its centre by `factor`."""
        return self._replace(half=tuple(h * factor for h in self.half))


def body_solid(body) -> Solid:
    """A spec Body at its initial pose."""
    size = body.size
    half = tuple(s / 2 for s in size) if body.shape == "box" else (size[0] / 2,) + ((size[1] / 2,) if body.shape == "cylinder" else ())
    return Solid(body.shape, np.asarray(body.position, float), rotation_matrix(body.rotation), half)


def strip_solid(placed) -> Solid:
    """A placed finger's straight rest strip: length along its direction, width across the bending
    plane, its contact envelope (the larger of thickness and contact thickness) along its curl."""
    f = placed.finger
    frame = placed.frame
    envelope = max(f.thickness, f.contact_thickness or 0.0)
    centre = np.asarray(placed.base, float) + frame[:, 0] * f.length / 2
    return Solid("box", centre, frame, (f.length / 2, f.width / 2, envelope / 2))


def obstacle_solid(obstacle) -> Solid:
    """A fixed axis-aligned box obstacle."""
    return Solid("box", np.asarray(obstacle.position, float), np.eye(3), tuple(s / 2 for s in obstacle.size))


def overlap(a: Solid, b: Solid) -> bool:
    """True when the solids interpenetrate: they still meet when each is shrunk by TOUCH."""
    if np.linalg.norm(a.centre - b.centre) >= a.radius + b.radius:
        return False
    return distance(a.shrunk(1 - TOUCH), b.shrunk(1 - TOUCH)) <= 0.0


def distance(a: Solid, b: Solid, max_iterations: int = 100) -> float:
    """Distance between two convex solids [m] (0 where they meet), by GJK on their Minkowski difference."""
    scale = a.radius + b.radius
    support = lambda d: a.support(d) - b.support(-d)
    simplex = [support(b.centre - a.centre if np.any(b.centre != a.centre) else np.array([1.0, 0.0, 0.0]))]
    v = simplex[0]
    for _ in range(max_iterations):
        if np.linalg.norm(v) <= 1e-12 * scale:
            return 0.0
        w = support(-v)
        if v @ v - v @ w <= 1e-12 * scale * np.linalg.norm(v):  # no point nearer the origin: converged
            return float(np.linalg.norm(v))
        simplex, v = _nearest_on_simplex(simplex + [w])
    return float(np.linalg.norm(v))


def _nearest_on_simplex(points: list) -> tuple[list, np.ndarray]:
    """The smallest face of the simplex `points` (1-4 points) whose hull holds the point of the
    simplex nearest the origin, and that point (every face tried, by its barycentric least squares)."""
    best_face, best_point, best = None, None, math.inf
    for k in range(1, len(points) + 1):
        for face in itertools.combinations(points, k):
            point = _affine_nearest(face)
            if point is not None and (n := float(np.linalg.norm(point))) < best * (1 - 1e-12):
                best_face, best_point, best = list(face), point, n
    return best_face, best_point


def _affine_nearest(face) -> np.ndarray | None:
    """The point of the affine hull of `face` nearest the origin, or None where it lies outside the face."""
    p = np.asarray(face, float)
    if len(p) == 1:
        return p[0]
    edges = (p[1:] - p[0]).T
    coef, *_ = np.linalg.lstsq(edges, -p[0], rcond=None)
    bary = np.concatenate([[1 - coef.sum()], coef])
    return None if np.any(bary < -1e-12) else p[0] + edges @ coef


# ----------------------------------------------------------------------------- fluid loads on a body


def net_weight(body, scenario: Scenario) -> np.ndarray:
    """Weight minus buoyancy of a fully submerged body, world (x, y, z) [N] (seed eq 17 for a body)."""
    env = scenario.environment
    return (body.mass - env.fluid_density * body.volume) * np.asarray(env.gravity, float)


def added_mass(body, scenario: Scenario) -> float:
    """Added mass of the body's translation [kg]: C_a rho V, the same in every direction (rotation's
    added inertia is left out)."""
    return body.added_mass_coefficient * scenario.environment.fluid_density * body.volume


def projected_area(body, direction, rotation=None) -> float:
    """Area of the body's shadow on the plane normal to `direction` (3,) [m^2], turned by `rotation`
    (3, 3; default its initial pose)."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    rotation = rotation_matrix(body.rotation) if rotation is None else np.asarray(rotation, float)
    local = np.abs(rotation.T @ d)
    s = body.size
    if body.shape == "box":
        return float(local @ np.array([s[1] * s[2], s[0] * s[2], s[0] * s[1]]))
    if body.shape == "sphere":
        return math.pi * s[0] ** 2 / 4
    return math.pi * s[0] ** 2 / 4 * local[2] + s[0] * s[1] * math.sqrt(max(0.0, 1 - local[2] ** 2))


def drag(body, scenario: Scenario, velocity, rotation=None) -> np.ndarray:
    """Quadratic drag on the body moving at `velocity` (3,) [m/s] through still fluid, world [N]:
    -1/2 C_D rho A |v| v, A the projected area normal to v with the body turned by `rotation`."""
    v = np.asarray(velocity, float)
    speed = float(np.linalg.norm(v))
    if speed == 0.0:
        return np.zeros(3)
    rho = scenario.environment.fluid_density
    return -0.5 * body.drag_coefficient * rho * projected_area(body, v, rotation) * speed * v
