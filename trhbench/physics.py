"""Physics shared by the reference and every backend: fluid loads, obstacle geometry, chain discretisation.

One definition of each, so that engines differ only in how they integrate the same loads
(docs/physics.md). All SI; the finger bends in the x–z plane, obstacles are axis-aligned boxes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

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
    """Times [s] of the actuator schedule's knots (where the load path has a kink)."""
    act = scenario.actuator
    return list((act.pressure or act.moment)[0])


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
    and its index in `scenario.obstacles`."""

    index: int
    x: float
    z: float
    hx: float
    hz: float
    friction: float

    @property
    def x_lo(self) -> float:
        return self.x - self.hx

    @property
    def x_hi(self) -> float:
        return self.x + self.hx

    @property
    def z_lo(self) -> float:
        return self.z - self.hz

    @property
    def z_hi(self) -> float:
        return self.z + self.hz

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


# ----------------------------------------------------------------------------- chain discretisation


class StaggeredChain(NamedTuple):
    """Rigid-link chain with joints at the cell centres s_j = (j + 1/2) l, l = L / n: the half link
    [0, l/2] belongs to the clamp, then n - 1 links of length l and a half link l/2 at the tip, so
    each joint carries the bending of one length l (second-order curvature, exact tip angle under
    a uniform moment)."""

    link: float  # l [m]
    lengths: np.ndarray  # (n,) moving link lengths [m]
    joints: np.ndarray  # (n,) joint arclengths s_j [m]


def staggered_chain(length: float, n: int) -> StaggeredChain:
    """The staggered chain of n joints along a finger of `length` [m]."""
    link = length / n
    lengths = np.full(n, link)
    lengths[-1] = link / 2
    return StaggeredChain(link, lengths, (np.arange(n) + 0.5) * link)
