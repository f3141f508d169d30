"""Scenario specification: TOML in SI units (or quantity strings), validated, frozen, hashed.

`load(path)` returns a frozen `Scenario` or raises `SpecError` whose `.lines` name file, field,
value and the expected unit or range, one problem per line. The field tables below are also the
schema documentation (`schema_markdown`, written to scenarios/SCHEMA.md).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import stat
import tomllib
from dataclasses import asdict, dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np

from trhbench.physics import bodies as solids
from trhbench.physics import torque
from trhbench.spec import units
from trhbench.spec.fields import (REQUIRED, Choice, Extents, Field, Integer, Problems, Quantity, Schedule,
                                  Table, Text, Vector, parse_overrides, parse_table)

SCHEMA_VERSION = 1
# package data, so an installed wheel finds them as well as a checkout (scenarios/ is trhbench.scenarios)
SCENARIO_DIR = Path(str(resources.files("trhbench.scenarios")))

# Physical ranges in the tables below keep every input finite through the model (EI ~ E b h^3: a
# length of 1e120 m or a thickness of 1e-120 m would overflow or vanish); the schema shows them.
MAX_SAMPLES = 100_000  # recorded samples per case (duration / output_interval)
# Counts that size every engine's model and the reference's contact solve: ten thousand boxes were accepted.
MAX_OBSTACLES = 100
MAX_LOADS = 100
MAX_FINGERS = 16  # each finger is a whole rod model in every engine; a hand has a few
MAX_BODIES = 100
PLACEMENT_RANGE = 10  # (finger lengths) how far from the origin a finger's clamp may be
PERPENDICULAR = 1e-6  # largest |cos| between a finger's direction and curl (they are then made exactly so)
MAX_SCENARIO_BYTES = 16 << 20  # a scenario of 10^4-knot schedules is ~0.3 MB; 150 MB of keys took 4.5 GB to report

# Defaults are choices inside the seed's Table 1 ranges (TPU: E 1–5 MPa, nu 0.4–0.5,
# rho 1.1–1.2 g/cm^3); no measured TRH geometry is public. EI = E b h^3 / 12 = 1.08e-3 N*m^2 lies in
# the 1e-3–1e-2 N*m^2 range of published 0.1 m soft fingers (SoMo calibration).
FINGER = {
    "length": Quantity(0.1, "finger length along +x from the clamp", units.LENGTH, gt=0, within=(1e-3, 10)),
    "width": Quantity(0.02, "width along y", units.LENGTH, gt=0, within=(1e-4, 1)),
    "thickness": Quantity(0.006, "thickness along z (bending direction)", units.LENGTH, gt=0, within=(1e-5, 1)),
    "youngs_modulus": Quantity(3e6, "Young's modulus (TPU range 1–5 MPa)", units.PRESSURE, gt=0, within=(1e3, 1e12)),
    "poisson_ratio": Quantity(0.45, "Poisson's ratio (TPU 0.4–0.5)", units.NONE, gt=-1, lt=0.5),
    "density": Quantity(1150.0, "density (TPU 1.1–1.2 g/cm^3)", units.DENSITY, gt=0, within=(1, 1e5)),
    "damping_ratio": Quantity(0.2, "Kelvin–Voigt bending damping as the modal damping ratio of the "
                              "first cantilever mode in vacuum", units.NONE, ge=0, le=100),
    "tip": Choice("rounded", "contact shape of the free end: rounded (a half-cylinder of radius "
                  "contact_thickness / 2) or square (the flat end face and its two corners)", ("rounded", "square")),
    "contact_thickness": Quantity(None, "thickness of the finger's contact envelope (its surface is "
                                  "contact_thickness / 2 from the centreline); default the thickness",
                                  units.LENGTH, gt=0, within=(1e-5, 1)),
}
# Flexor defaults: 10 segments of 6 mm over 6 mm tubes as long as the finger is wide keep a < r
# (eq 4) over the whole range and give ~180 deg at 45 kPa on the default finger.
ACTUATOR = {
    "model": Choice("flexor", "torque model: flexor (eqs 1–4), extensor (eq 5), or a prescribed moment",
                    ("flexor", "extensor", "constant_moment")),
    "segments": Integer(10, "number of flexor segments n (eq 4)", ge=1, le=1000),
    "segment_width": Quantity(0.006, "segment width w (eq 4)", units.LENGTH, gt=0, within=(1e-5, 1)),
    "tube_radius": Quantity(0.006, "tube radius r (eqs 1–5)", units.LENGTH, gt=0, within=(1e-5, 1)),
    "tube_length": Quantity(0.02, "tube length l (eqs 1, 2, 5)", units.LENGTH, gt=0, within=(1e-5, 10)),
    "contact_radius": Quantity(0.006, "contact radius r_c (eq 3, reported only)", units.LENGTH, gt=0, within=(1e-5, 1)),
    "pressure": Schedule(None, "gauge supply pressure at the surface; required for flexor/extensor",
                         units.PRESSURE, ge=-1e8, le=1e8),
    "supply": Choice("pneumatic", "air line (pneumatic) or liquid-filled line (hydraulic)",
                     ("pneumatic", "hydraulic")),
    "line_fluid_density": Quantity(None, "density of the supply line's fluid; default 1.2 kg/m^3 "
                                   "(pneumatic) or 998 kg/m^3 (hydraulic)", units.DENSITY, ge=0, le=1e5),
    "hydrostatics": Choice("differential", "membrane pressure at depth: differential "
                           "P + (rho_line - rho_medium) g h, or the seed's eq 19 P + rho_medium g h",
                           ("differential", "seed_eq19")),
    "moment": Schedule(None, "internal bending moment for constant_moment; positive curls like "
                       "inflation (toward -z)", units.MOMENT, ge=-1e4, le=1e4),
}
ENVIRONMENT = {
    "gravity": Vector((0.0, 0.0, -9.81), "gravity vector; [0, 0, 0] turns it off", units.ACCELERATION, max_abs=1e4),
    "medium": Choice("air", "surrounding fluid; custom needs fluid_density and fluid_viscosity",
                     ("air", "fresh_water", "sea_water", "custom")),
    "depth": Quantity(0.0, "depth of the clamp (with [[fingers]]: of the origin, z up) below the surface",
                      units.LENGTH, ge=0, le=11000),
    "fluid_density": Quantity(None, "override of the medium's density", units.DENSITY, gt=0, le=1e5),
    "fluid_viscosity": Quantity(None, "override of the medium's dynamic viscosity", units.VISCOSITY, gt=0, le=1e6),
    "drag_coefficient": Quantity(None, "normal drag coefficient C_D of the strip; default 1.2 "
                                 "(flat plate of aspect ratio ~5, Hoerner/DNV)", units.NONE, ge=0, le=100),
    "added_mass_coefficient": Quantity(None, "factor on the strip's 2-D added mass rho pi (b/2)^2; "
                                       "default from DNV-RP-H103 for the plate's aspect ratio L/b",
                                       units.NONE, ge=0, le=100),
}
OBSTACLE = {
    "shape": Choice("box", "obstacle shape", ("box",)),
    "size": Vector(REQUIRED, "full edge lengths along x, y, z", units.LENGTH, positive=True, max_abs=1e7),
    "position": Vector(REQUIRED, "centre position (fixed in the world)", units.LENGTH, max_abs=1e7),
    "friction": Quantity(0.0, "Coulomb friction coefficient with the finger", units.NONE, ge=0, le=100),
}
LOAD = {
    "arclength": Quantity(REQUIRED, "where the force acts, as rest arclength from the clamp (0 < s <= length)",
                          units.LENGTH, gt=0, within=(1e-6, 10)),
    "force": Schedule(REQUIRED, "magnitude of the force, ramped like the actuator's schedules", units.FORCE,
                      ge=-1e6, le=1e6),
    "direction": Vector(REQUIRED, "direction of the force (normalised; no y component: the bending plane); "
                        "a follower load's direction is given on the straight finger and turns with its "
                        "tangent at the arclength", units.NONE, length=3, max_abs=1e6),
    "kind": Choice("dead", "dead (fixed in the world) or follower (turns with the finger)", ("dead", "follower")),
}
# [[fingers]]: several placed fingers instead of the single [finger] (issue 30). The single finger is
# base [0, 0, 0], direction [1, 0, 0], curl [0, 0, -1].
FINGERS = {
    "base": Vector(REQUIRED, "clamp position (world); within 10 finger lengths of the origin", units.LENGTH, max_abs=1e7),
    "direction": Vector(REQUIRED, "the straight finger's axis, from the clamp toward the tip (normalised)",
                        units.NONE, max_abs=1e6),
    "curl": Vector(REQUIRED, "the direction the finger bends toward under inflation, perpendicular to direction "
                   "(normalised); direction and curl span its bending plane", units.NONE, max_abs=1e6),
    "finger": Table({}, "this finger's own [finger] keys, e.g. [fingers.finger] length = '80 mm'; the others "
                    "are inherited from [finger]", of="finger"),
    "actuator": Table({}, "this finger's own [actuator] keys, e.g. its pressure schedule; the others are "
                      "inherited from [actuator] (a different model drops the inherited pressure or moment it "
                      "does not use)", of="actuator"),
}
# [[bodies]]: free rigid bodies (issue 30); gravity, buoyancy, drag and added mass act on them with the
# same [environment] as on the fingers.
BODY = {
    "shape": Choice(REQUIRED, "body shape", ("box", "sphere", "cylinder")),
    "size": Extents(REQUIRED, "full extents: box [x, y, z] edges (in its own axes); sphere [diameter]; "
                    "cylinder [diameter, length], its axis along its own z"),
    "mass": Quantity(None, "mass; give mass or density, not both", units.MASS, gt=0, within=(1e-9, 1e6)),
    "density": Quantity(None, "density; give mass or density, not both", units.DENSITY, gt=0, within=(1, 1e5)),
    "position": Vector(REQUIRED, "centre at t = 0 (world)", units.LENGTH, max_abs=1e7),
    "rotation": Vector((0.0, 0.0, 0.0), "orientation at t = 0 from the world axes, as a rotation vector (axis "
                       "times angle): ['0 deg', '30 deg', '0 deg'] turns it 30 deg about +y; plain numbers are radians",
                       units.NONE, max_abs=10),
    "friction": Quantity(0.0, "Coulomb friction coefficient against the fingers", units.NONE, ge=0, le=100),
    "support_removed_at": Quantity(None, "until this time a support carries the body's net weight (gravity less "
                                   "buoyancy), and the body is otherwise free; unset: no support, the weight acts "
                                   "from t = 0", units.TIME, ge=0, le=1e6),
    "support_release_time": Quantity(0.0, "the support's force ramps from the net weight to zero over this time "
                                     "from support_removed_at; 0 removes it at once", units.TIME, ge=0, le=1e6),
    "drag_coefficient": Quantity(None, "C_D of the drag 1/2 C_D rho A v^2 against the motion, A the area "
                                 "projected normal to it; default box 1.05 (a cube face-on), sphere 0.5, cylinder 1.2 (cross-flow)",
                                 units.NONE, ge=0, le=100),
    "added_mass_coefficient": Quantity(None, "added mass as a fraction of the displaced fluid's mass, the same "
                                       "in every direction; default box 0.69 (a cube, DNV-RP-H103), sphere 0.5, "
                                       "cylinder 1.0 (cross-flow)", units.NONE, ge=0, le=100),
}
SIMULATION = {
    "duration": Quantity(REQUIRED, "simulated time", units.TIME, gt=0, le=1e6),
    "output_interval": Quantity(0.01, "sampling interval of the recorded series", units.TIME, gt=0, within=(1e-6, 1e6)),
}
TOP = {
    "id": Text(REQUIRED, "scenario id with a version, e.g. fold_inflation-v1", r"[a-z][a-z0-9_]*-v\d+"),
    "title": Text("", "one-line title"),
    "description": Text("", "what the scenario tests"),
}
SECTIONS = {"": TOP, "finger": FINGER, "actuator": ACTUATOR, "environment": ENVIRONMENT,
            "obstacles": OBSTACLE, "loads": LOAD, "fingers": FINGERS, "bodies": BODY, "simulation": SIMULATION}

# Contact-geometry fields whose default is the geometry every spec had before they existed.
CONTACT_DEFAULTS = {"tip": "rounded", "contact_thickness": None}

# Water at 20 °C and standard air; sea water at 35 PSU (seed refs; REFERENCE.md §2).
MEDIA = {"air": (1.204, 1.81e-5), "fresh_water": (998.0, 1.0e-3), "sea_water": (1025.0, 1.08e-3)}
# DNV-RP-H103 Table A-2: added-mass coefficient of a rectangular plate against aspect ratio.
DNV_PLATE = ((1.0, 0.579), (2.0, 0.757), (5.0, 0.897), (10.0, 0.947), (1e9, 1.0))


class SpecError(ValueError):
    """Invalid scenario input; `.lines` holds one readable problem per line."""

    def __init__(self, lines):
        super().__init__("\n".join(lines))
        self.lines = list(lines)


@dataclass(frozen=True)
class Finger:
    length: float
    width: float
    thickness: float
    youngs_modulus: float
    poisson_ratio: float
    density: float
    damping_ratio: float
    tip: str = "rounded"
    contact_thickness: float | None = None

    @property
    def collision_radius(self) -> float:
        """Distance of the contact surface from the centreline [m]: contact_thickness / 2 (default h / 2)."""
        return (self.thickness if self.contact_thickness is None else self.contact_thickness) / 2

    @property
    def own_contact_thickness(self) -> bool:
        """True when the contact envelope is the finger's own thickness (contact_thickness unset or equal)."""
        return self.contact_thickness is None or abs(self.contact_thickness - self.thickness) <= 1e-12 * self.thickness

    @property
    def area(self) -> float:
        """Cross-section area [m^2]."""
        return self.width * self.thickness

    @property
    def bending_stiffness(self) -> float:
        """EI = E b h^3 / 12 [N*m^2] of the strip bending about y."""
        return self.youngs_modulus * self.width * self.thickness**3 / 12

    @property
    def mass_per_length(self) -> float:
        """Linear mass density mu [kg/m]."""
        return self.density * self.area

    @property
    def bending_viscosity(self) -> float:
        """Kelvin–Voigt coefficient c [N*m^2*s] (moment = EI kappa + c dkappa/dt) giving
        `damping_ratio` on the first cantilever mode: zeta = c omega_1 / (2 EI)."""
        omega1 = 1.8751**2 * math.sqrt(self.bending_stiffness / (self.mass_per_length * self.length**4))
        return 2 * self.damping_ratio * self.bending_stiffness / omega1


@dataclass(frozen=True)
class Actuator:
    model: str
    segments: int
    segment_width: float
    tube_radius: float
    tube_length: float
    contact_radius: float
    pressure: tuple | None
    supply: str
    line_fluid_density: float | None
    hydrostatics: str
    moment: tuple | None


@dataclass(frozen=True)
class Environment:
    gravity: tuple
    medium: str
    depth: float
    fluid_density: float
    fluid_viscosity: float
    drag_coefficient: float
    added_mass_coefficient: float

    @property
    def g(self) -> float:
        """|gravity| [m/s^2]."""
        return float(np.linalg.norm(self.gravity))


@dataclass(frozen=True)
class Obstacle:
    shape: str
    size: tuple
    position: tuple
    friction: float


@dataclass(frozen=True)
class Load:
    """A point force on the centreline: at rest arclength `arclength` [m], magnitude schedule `force`
    [N], unit `direction` in the x-z plane (world; a follower's on the straight finger), `kind`."""

    arclength: float
    force: tuple
    direction: tuple
    kind: str = "dead"


@dataclass(frozen=True)
class PlacedFinger:
    """One of [[fingers]]: the clamp `base` [m], the unit `direction` of the straight finger and the
    unit `curl` it bends toward (perpendicular to direction), world frame; its own finger and actuator
    ([finger] and [actuator] with its overrides)."""

    base: tuple
    direction: tuple
    curl: tuple
    finger: Finger
    actuator: Actuator

    @property
    def frame(self) -> np.ndarray:
        """The finger's own axes in the world, shape (3, 3): columns x (direction), y (direction x curl)
        and z (-curl), so that in its frame the finger lies along +x and curls toward -z."""
        d, c = np.asarray(self.direction, float), np.asarray(self.curl, float)
        return np.column_stack([d, np.cross(d, c), -c])

    def to_world(self, points) -> np.ndarray:
        """Points in the finger's frame, shape (n, 3) [m], in the world, shape (n, 3) [m]."""
        return np.asarray(self.base, float) + np.asarray(points, float) @ self.frame.T


def single_finger(finger: Finger, actuator: Actuator) -> PlacedFinger:
    """The single [finger] as placed: clamped at the origin along +x, curling toward -z."""
    return PlacedFinger((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0), finger, actuator)


@dataclass(frozen=True)
class Body:
    """One of [[bodies]]: a free rigid `shape` of full extents `size` [m] (box edges; sphere diameter;
    cylinder diameter and length, axis along its z), `mass` [kg], centre `position` [m] and
    `rotation` vector [rad] at t = 0, `friction` against the fingers, the support's removal time and
    release time [s] (None: no support), and its drag and added-mass coefficients."""

    shape: str
    size: tuple
    mass: float
    position: tuple
    rotation: tuple
    friction: float
    support_removed_at: float | None
    support_release_time: float
    drag_coefficient: float
    added_mass_coefficient: float

    @property
    def volume(self) -> float:
        """[m^3]."""
        return solids.volume(self.shape, self.size)

    @property
    def density(self) -> float:
        """Mean density [kg/m^3]."""
        return self.mass / self.volume

    @property
    def weight_on_at(self) -> float:
        """When the net weight starts to come off the support [s]: support_removed_at (0 without a support)."""
        return 0.0 if self.support_removed_at is None else self.support_removed_at

    @property
    def support_gone_at(self) -> float:
        """When the support carries nothing any more [s] (0 without a support)."""
        return self.weight_on_at + (0.0 if self.support_removed_at is None else self.support_release_time)

    def extent_along(self, direction) -> float:
        """The body's width along `direction` (3,; normalised here) in its initial pose [m]."""
        d = np.asarray(direction, float) / np.linalg.norm(direction)
        solid = solids.body_solid(self)
        return float((solid.support(d) - solid.support(-d)) @ d)

    def support_share(self, t: float) -> float:
        """The share of the body's net weight the support carries at time t [s]: 1 until
        support_removed_at, then down linearly to 0 over support_release_time (0 without a support)."""
        if self.support_removed_at is None:
            return 0.0
        if t <= self.support_removed_at:
            return 1.0
        if self.support_release_time <= 0:
            return 0.0
        return max(0.0, 1.0 - (t - self.support_removed_at) / self.support_release_time)


@dataclass(frozen=True)
class Simulation:
    duration: float
    output_interval: float


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. `backends` holds raw per-engine settings, checked by each backend."""

    id: str
    title: str
    description: str
    finger: Finger
    actuator: Actuator
    environment: Environment
    obstacles: tuple
    simulation: Simulation
    backends: dict = field(default_factory=dict, compare=False, hash=False)
    source: str = field(default="<memory>", compare=False, hash=False)
    loads: tuple = ()  # Load, after the unhashed fields so that positional construction is unchanged
    fingers: tuple = ()  # PlacedFinger of [[fingers]]; empty: the single [finger] (`all_fingers`)
    bodies: tuple = ()  # Body of [[bodies]]

    @property
    def name(self) -> str:
        """Scenario id without its version suffix."""
        return self.id.rsplit("-v", 1)[0]

    @property
    def all_fingers(self) -> tuple:
        """Every finger as a PlacedFinger: [[fingers]], or the single [finger] (`single_finger`)."""
        return self.fingers or (single_finger(self.finger, self.actuator),)

    def in_finger_frame(self, index: int) -> "Scenario":
        """Finger `index` of `all_fingers` alone as a single-finger scenario in its own frame (clamp at
        the origin along +x, curling toward -z): its finger and actuator, gravity turned into its frame,
        the depth of its clamp; no obstacles, loads, bodies or other fingers (they are in the world)."""
        placed, env = self.all_fingers[index], self.environment
        g = placed.frame.T @ np.asarray(env.gravity, float)
        g[np.abs(g) <= 1e-12 * max(np.linalg.norm(g), 1e-300)] = 0.0  # rounding off an in-plane gravity
        local = replace(env, gravity=tuple(g.tolist()), depth=env.depth - placed.base[2])
        return Scenario(self.id, self.title, self.description, placed.finger, placed.actuator, local, (),
                        self.simulation, {}, self.source)

    @property
    def frictional(self) -> bool:
        """Some obstacle has Coulomb friction (friction > 0)."""
        return any(o.friction > 0 for o in self.obstacles)

    def physics(self) -> dict:
        """Everything that defines the physics (not the engine settings), as plain data."""
        data = asdict(self)
        data.pop("backends"), data.pop("source")
        for key in ("loads", "fingers", "bodies"):  # a spec without them keeps the hash it had before they existed
            if not data[key]:
                del data[key]
        for key, default in CONTACT_DEFAULTS.items():  # unset, they leave the hash of older specs as it was
            if data["finger"][key] == default:
                del data["finger"][key]
        return data

    @property
    def spec_hash(self) -> str:
        """sha256 (16 hex digits) of the canonical physics, so a result traces to its inputs."""
        text = json.dumps({"schema": SCHEMA_VERSION, **self.physics()}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def fluid_loads_matter(self) -> bool:
        """True when the medium is dense enough (> 1 % of the finger) for drag/added mass to count."""
        return self.environment.fluid_density > 0.01 * self.finger.density


def _aspect_added_mass(aspect: float) -> float:
    ratios, coefs = zip(*DNV_PLATE)
    return float(np.interp(max(aspect, 1.0), ratios, coefs))


def _environment(raw: dict, finger: dict, problems: Problems) -> Environment | None:
    medium = raw["medium"]
    if medium == "custom":
        for key in ("fluid_density", "fluid_viscosity"):
            if raw[key] is None:
                problems.add(f"environment.{key}", REQUIRED, "required when medium = 'custom'")
        if raw["fluid_density"] is None or raw["fluid_viscosity"] is None:
            return None
        rho, mu = raw["fluid_density"], raw["fluid_viscosity"]
    else:
        rho = raw["fluid_density"] if raw["fluid_density"] is not None else MEDIA[medium][0]
        mu = raw["fluid_viscosity"] if raw["fluid_viscosity"] is not None else MEDIA[medium][1]
    cd = 1.2 if raw["drag_coefficient"] is None else raw["drag_coefficient"]
    if raw["added_mass_coefficient"] is not None:
        ca = raw["added_mass_coefficient"]
    else:
        ca = _aspect_added_mass((finger["length"] or 1.0) / (finger["width"] or 1.0))
    return Environment(raw["gravity"], medium, raw["depth"], rho, mu, cd, ca)


def _check_actuator(act: dict, problems: Problems, where: str = "actuator") -> None:
    needs = {"flexor": "pressure", "extensor": "pressure", "constant_moment": "moment"}[act["model"]]
    other = "moment" if needs == "pressure" else "pressure"
    if act[needs] is None:
        problems.add(f"{where}.{needs}", REQUIRED, f"required for model = {act['model']!r}")
    if act[other] is not None:
        problems.add(f"{where}.{other}", REQUIRED, f"not used by model = {act['model']!r}; remove it")
    if act["model"] == "flexor" and None not in (act["segment_width"], act["tube_radius"], act["segments"]):
        theta = np.linspace(0.0, 2 * np.pi * 0.999, 400)
        a = torque.flexor_half_width(theta, act["segments"], act["segment_width"], act["tube_radius"])
        if np.max(a) >= act["tube_radius"]:
            problems.add(where, REQUIRED,
                         f"flexor model out of range: eq 4 gives a = {np.max(a) * 1e3:.3g} mm >= tube_radius "
                         f"= {act['tube_radius'] * 1e3:.3g} mm (need a < r: narrower segment_width or more segments)")


def _check_obstacles(obstacles: list, finger: dict, problems: Problems) -> None:
    length, half_w = finger["length"], finger["width"] / 2
    half_h = max(finger["thickness"], finger["contact_thickness"] or 0.0) / 2
    for i, ob in enumerate(obstacles):
        lo = np.subtract(ob.position, np.divide(ob.size, 2))
        hi = np.add(ob.position, np.divide(ob.size, 2))
        rest_lo, rest_hi = (0.0, -half_w, -half_h), (length, half_w, half_h)
        if np.all(lo < rest_hi) and np.all(hi > rest_lo):
            problems.add(f"obstacles[{i}]", REQUIRED, "intersects the finger in its rest position "
                         f"(x in [0, {length:g}] m, |y| <= {half_w:g} m, |z| <= {half_h:g} m)")


def _checked_loads(loads: list[dict], finger: dict, problems: Problems) -> list[Load]:
    out = []
    for i, ld in enumerate(loads):
        d = np.asarray(ld["direction"], float)
        if ld["arclength"] > finger["length"] * (1 + 1e-12):
            problems.add(f"loads[{i}].arclength", ld["arclength"], f"expected at most finger.length = {finger['length']:g} m")
        if abs(d[1]) > 1e-12 * max(np.linalg.norm(d), 1e-300):
            problems.add(f"loads[{i}].direction", list(ld["direction"]), "expected no y component: the finger bends in the x-z plane")
        elif not np.linalg.norm(d) > 0:
            problems.add(f"loads[{i}].direction", list(ld["direction"]), "expected a nonzero vector")
        else:
            out.append(Load(ld["arclength"], ld["force"], tuple((d / np.linalg.norm(d)).tolist()), ld["kind"]))
    return out


def _array_of_tables(data: dict, name: str, fields: dict, problems: Problems, most: int) -> list[dict]:
    """The parsed tables of [[name]] (at most `most`), those without a problem (the others are in `problems`)."""
    items = data.get(name, [])
    if not isinstance(items, list):
        problems.add(name, items, f"expected an array of tables [[{name}]]")
        return []
    if len(items) > most:
        problems.add(name, REQUIRED, f"{len(items)} tables [[{name}]]: expected at most {most}")
        return []
    out = []
    for i, item in enumerate(items):
        before = len(problems.lines) + problems.more
        table = parse_table(item, fields, f"{name}[{i}]", problems)
        if len(problems.lines) + problems.more == before:
            out.append(table)
    return out


def _placed_fingers(tables: list[dict], raw: dict, problems: Problems) -> list[PlacedFinger]:
    """[[fingers]] with their [finger] and [actuator] overrides merged in and their axes made unit."""
    out = []
    for i, table in enumerate(tables):
        where = f"fingers[{i}]"
        finger = {**raw["finger"], **parse_overrides(table["finger"], FINGER, f"{where}.finger", problems)}
        over = parse_overrides(table["actuator"], ACTUATOR, f"{where}.actuator", problems)
        act = {**raw["actuator"], **over}
        if over.get("model", act["model"]) != raw["actuator"]["model"]:  # the inherited schedule of another model
            act.update({k: over.get(k) for k in ("pressure", "moment")})
        _check_actuator(act, problems, f"{where}.actuator")
        axes = _finger_axes(table, where, problems)
        reach = PLACEMENT_RANGE * finger["length"]
        if np.linalg.norm(table["base"]) > reach:
            problems.add(f"{where}.base", list(table["base"]), f"expected within {PLACEMENT_RANGE} finger lengths "
                         f"({reach:g} m) of the origin")
        if axes is not None:
            out.append(PlacedFinger(tuple(table["base"]), *axes, Finger(**finger), Actuator(**act)))
    return out


def _finger_axes(table: dict, where: str, problems: Problems) -> tuple | None:
    """(direction, curl) as unit vectors, curl made exactly perpendicular; None (and a problem) if they
    are zero or not perpendicular."""
    unit = {}
    for key in ("direction", "curl"):
        v = np.asarray(table[key], float)
        norm = float(np.linalg.norm(v))
        if not (norm > 0 and math.isfinite(norm)):
            problems.add(f"{where}.{key}", list(table[key]), "expected a nonzero vector (it is normalised)")
        else:
            unit[key] = v / norm
    if len(unit) < 2:
        return None
    d, c = unit["direction"], unit["curl"]
    if abs(d @ c) > PERPENDICULAR:
        angle = math.degrees(math.acos(min(1.0, max(-1.0, float(d @ c)))))
        problems.add(f"{where}.curl", list(table["curl"]), f"expected a direction perpendicular to {where}.direction "
                     f"(they are {angle:.6g} deg apart, not 90)")
        return None
    c = c - (d @ c) * d
    return tuple(d.tolist()), tuple((c / np.linalg.norm(c)).tolist())


SIZE_DOC = {"box": "[x, y, z] edges", "sphere": "[diameter]", "cylinder": "[diameter, length]"}


def _checked_bodies(tables: list[dict], problems: Problems) -> list[Body]:
    """[[bodies]] with a size of their shape's count, exactly one of mass or density, and their
    shape's default fluid coefficients."""
    out = []
    for i, b in enumerate(tables):
        where, shape = f"bodies[{i}]", b["shape"]
        count = solids.SIZE_COUNT[shape]
        if len(b["size"]) != count:
            problems.add(f"{where}.size", list(b["size"]), f"expected {count} length(s) [m] for a {shape}: {SIZE_DOC[shape]}")
            continue
        if (b["mass"] is None) == (b["density"] is None):
            problems.add(f"{where}.mass", REQUIRED, "expected exactly one of mass [kg] or density [kg/m^3]")
            continue
        if b["support_release_time"] > 0 and b["support_removed_at"] is None:
            problems.add(f"{where}.support_release_time", b["support_release_time"],
                         "not used without support_removed_at: set it, or remove this")
        volume = solids.volume(shape, b["size"])
        mass = b["mass"] if b["mass"] is not None else b["density"] * volume
        cd = solids.DRAG_COEFFICIENT[shape] if b["drag_coefficient"] is None else b["drag_coefficient"]
        ca = solids.ADDED_MASS_COEFFICIENT[shape] if b["added_mass_coefficient"] is None else b["added_mass_coefficient"]
        out.append(Body(shape, b["size"], mass, b["position"], b["rotation"], b["friction"], b["support_removed_at"],
                        b["support_release_time"], cd, ca))
    return out


def _check_placement(fingers: list[PlacedFinger], bodies: list[Body], obstacles: list, env: Environment,
                     problems: Problems, placed: bool) -> None:
    """Nothing overlaps at t = 0 (solids that touch may: a sample may rest on an obstacle), and in a
    liquid every clamp and body is below the surface. `placed`: the fingers are [[fingers]] (the
    single [finger] was checked against the obstacles by `_check_obstacles`)."""
    strips = [solids.strip_solid(f) for f in fingers]
    for j, strip in enumerate(strips if placed else []):
        for k in range(j):
            if solids.overlap(strip, strips[k]):
                problems.add(f"fingers[{j}]", REQUIRED, f"intersects fingers[{k}] in their straight rest positions")
        for i, ob in enumerate(obstacles):
            if solids.overlap(strip, solids.obstacle_solid(ob)):
                problems.add(f"obstacles[{i}]", REQUIRED, f"intersects fingers[{j}] in its straight rest position")
    shapes = [solids.body_solid(b) for b in bodies]
    for i, shape in enumerate(shapes):
        where = f"bodies[{i}]"
        for j, strip in enumerate(strips):
            if solids.overlap(shape, strip):
                finger = f"fingers[{j}]" if placed else "the finger"
                problems.add(where, REQUIRED, f"overlaps {finger} at t = 0 (its straight rest strip)")
        for k in range(i):
            if solids.overlap(shape, shapes[k]):
                problems.add(where, REQUIRED, f"overlaps bodies[{k}] at t = 0")
        for k, ob in enumerate(obstacles):
            if solids.overlap(shape, solids.obstacle_solid(ob)):
                problems.add(where, REQUIRED, f"overlaps obstacles[{k}] at t = 0 (touching is allowed)")
    if env.medium != "air":
        _check_submerged(fingers if placed else [], bodies, env, problems)


def _check_submerged(fingers: list[PlacedFinger], bodies: list[Body], env: Environment, problems: Problems) -> None:
    """Clamps and bodies above the surface of a liquid (environment.depth is the origin's depth, z up)."""
    for j, f in enumerate(fingers):
        if f.base[2] > env.depth:
            problems.add(f"fingers[{j}].base", list(f.base), f"the clamp is above the surface of the {env.medium}: "
                         f"expected z <= environment.depth = {env.depth:g} m")
    for i, body in enumerate(bodies):
        top = float(solids.body_solid(body).support(np.array([0.0, 0.0, 1.0]))[2])
        if top > env.depth:
            problems.add(f"bodies[{i}].position", list(body.position), f"the body reaches above the surface of the "
                         f"{env.medium} (top at z = {top:g} m): expected it all below z = environment.depth = {env.depth:g} m")


def from_dict(data: dict, source: str = "<memory>") -> Scenario:
    """Validate raw TOML data; raise SpecError listing every problem.

    `[backends.NAME]` tables are checked for shape only: their names and settings belong to the
    backends, above this layer (`trhbench.run.simulate.load` checks them).
    """
    problems = Problems(source)
    top = parse_table({k: v for k, v in data.items() if k in TOP}, TOP, "", problems)
    for key in data:
        if key not in TOP and key not in SECTIONS and key != "backends":
            problems.add(key, REQUIRED, f"unknown section; expected one of {', '.join(list(SECTIONS)[1:])}, backends")
    raw = {name: parse_table(data.get(name, {}), SECTIONS[name], name, problems)
           for name in ("finger", "actuator", "environment", "simulation")}
    obstacles = [Obstacle(**ob) for ob in _array_of_tables(data, "obstacles", OBSTACLE, problems, MAX_OBSTACLES)]
    loads = _array_of_tables(data, "loads", LOAD, problems, MAX_LOADS)
    finger_tables = _array_of_tables(data, "fingers", FINGERS, problems, MAX_FINGERS)
    body_tables = _array_of_tables(data, "bodies", BODY, problems, MAX_BODIES)
    backends = data.get("backends", {})
    if not isinstance(backends, dict) or not all(isinstance(v, dict) for v in backends.values()):
        problems.add("backends", backends, "expected tables [backends.NAME] of engine settings")
        backends = {}
    if problems.lines:
        raise SpecError(problems.lines)
    _check_actuator(raw["actuator"], problems)
    fingers = _placed_fingers(finger_tables, raw, problems)
    if fingers and loads:
        problems.add("loads", REQUIRED, "[[loads]] act on the single [finger]; with [[fingers]] expected none")
    if not finger_tables:
        _check_obstacles(obstacles, raw["finger"], problems)
    loads = _checked_loads(loads, raw["finger"], problems)
    bodies = _checked_bodies(body_tables, problems)
    env = _environment(raw["environment"], raw["finger"], problems)
    if problems.lines:
        raise SpecError(problems.lines)
    if fingers or bodies:
        placed = fingers or [single_finger(Finger(**raw["finger"]), Actuator(**raw["actuator"]))]
        _check_placement(placed, bodies, obstacles, env, problems, bool(fingers))
    sim = raw["simulation"]
    if sim["output_interval"] > sim["duration"]:
        problems.add("simulation.output_interval", sim["output_interval"],
                     f"must not exceed simulation.duration = {sim['duration']:g} s")
    elif sim["duration"] / sim["output_interval"] > MAX_SAMPLES:
        problems.add("simulation.output_interval", sim["output_interval"],
                     f"gives {sim['duration'] / sim['output_interval']:.3g} samples over {sim['duration']:g} s; "
                     f"expected at most {MAX_SAMPLES} (a longer interval)")
    if problems.lines:
        raise SpecError(problems.lines)
    return Scenario(top["id"], top["title"], top["description"], Finger(**raw["finger"]),
                    Actuator(**raw["actuator"]), env, tuple(obstacles), Simulation(**sim),
                    backends, source, tuple(loads), tuple(fingers), tuple(bodies))


class InputError(ValueError):
    """An input file that cannot be read as one: not a regular file, or larger than its cap."""


def read_bounded(path, max_bytes: int) -> bytes:
    """The bytes of the regular file at path, at most max_bytes of them.

    InputError (naming the file) for a FIFO, a device (/dev/zero) or a directory, which are never
    opened for reading (a FIFO would block), and for a file past the cap; OSError as open raises it.
    """
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise InputError(f"{path}: not a regular file ({_file_kind(mode)}); expected a file")
        chunks, size = [], 0
        while size <= max_bytes and (chunk := os.read(fd, min(1 << 20, max_bytes + 1 - size))):
            chunks.append(chunk)
            size += len(chunk)
        if size > max_bytes:
            raise InputError(f"{path}: larger than {_size(max_bytes)}, the most such a file may be")
        return b"".join(chunks)
    except MemoryError:
        raise InputError(f"{path}: too large to read in the memory this process may use") from None
    finally:
        os.close(fd)


def read_text_bounded(path, max_bytes: int) -> str:
    """`read_bounded` decoded as UTF-8 (UnicodeDecodeError as decoding raises it)."""
    return read_bounded(path, max_bytes).decode("utf-8")


def _file_kind(mode: int) -> str:
    kinds = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
             (stat.S_ISDIR, "a directory"), (stat.S_ISSOCK, "a socket"))
    return next((name for test, name in kinds if test(mode)), "not a plain file")


def _size(n: int) -> str:
    return f"{n / 2**20:g} MiB" if n < 2**30 else f"{n / 2**30:g} GiB"


def load(path) -> Scenario:
    """Read and validate a scenario TOML file (path or shipped scenario name)."""
    path = resolve(path)
    try:
        data = tomllib.loads(read_text_bounded(path, MAX_SCENARIO_BYTES))
    except tomllib.TOMLDecodeError as exc:
        raise SpecError([f"{path}: TOML syntax error: {exc}"]) from None
    except RecursionError:
        raise SpecError([f"{path}: TOML nested too deeply to read"]) from None
    except UnicodeDecodeError as exc:
        raise SpecError([f"{path}: not UTF-8 text (byte {exc.start})"]) from None
    except InputError as exc:
        raise SpecError([str(exc)]) from None
    except OSError as exc:
        raise SpecError([f"{path}: cannot read: {exc.strerror}"]) from None
    except (ValueError, MemoryError) as exc:  # an integer of more than 4300 digits; a TOML too big for memory
        raise SpecError([f"{path}: cannot read: {type(exc).__name__}: {str(exc)[:200]}"]) from None
    return from_dict(data, str(path))

def output_times(scenario: Scenario, until: float | None = None) -> np.ndarray:
    """The scenario's output times after t = 0 [s]: multiples of output_interval up to `until`
    (default: the duration)."""
    dt, end = scenario.simulation.output_interval, scenario.simulation.duration if until is None else until
    return np.arange(1, int(round(end / dt)) + 1) * dt



def resolve(name_or_path) -> Path:
    """A shipped scenario name ('grasp_cube') or a path to a TOML file."""
    path = Path(name_or_path)
    if path.suffix != ".toml" and (SCENARIO_DIR / f"{name_or_path}.toml").exists():
        return SCENARIO_DIR / f"{name_or_path}.toml"
    return path


def shipped() -> list[Path]:
    """The scenario files shipped in the trhbench.scenarios package (scenarios/ of the checkout)."""
    return sorted(SCENARIO_DIR.glob("*.toml"))


def schema_markdown() -> str:
    """The schema documentation generated from the field tables."""
    out = ["# Scenario schema", "",
           "Generated from `trhbench/spec/__init__.py` (`bench schema`); values are SI numbers or quantity strings "
           "such as `\"100 mm\"`, `\"60 kPa\"`, `\"1.15 g/cm^3\"`, checked for dimension. Unknown keys are errors.",
           "The finger is a strip clamped at the origin along +x, width along y; inflation curls the tip toward -z.", ""]
    titles = {"": "Top level", "obstacles": f"[[obstacles]] (at most {MAX_OBSTACLES})",
              "loads": f"[[loads]] (at most {MAX_LOADS})",
              "fingers": f"[[fingers]] (at most {MAX_FINGERS}; none: the single [finger] at the origin along +x, "
                         "curling toward -z)",
              "bodies": f"[[bodies]] (at most {MAX_BODIES})"}
    for name, fields in SECTIONS.items():
        title = titles.get(name, f"[{name}]")
        out += [f"## {title}", "", "| key | expected | default | meaning |", "|---|---|---|---|"]
        out += [f"| `{key}` | {f.expected()} | {_shown_default(f)} | {f.doc} |" for key, f in fields.items()]
        out.append("")
    out += ["## [backends.NAME]", "", "Engine settings only (resolution, timestep, solver), never physics; "
            "each backend documents its own keys (`bench list --settings`).", ""]
    return "\n".join(out)


def _shown_default(f: Field) -> str:
    if f.default is REQUIRED:
        return "required"
    if f.default is None:
        return "—"
    return f"`{f.default!r}`" if not isinstance(f.default, float) else f"`{f.default:g}`"


def toml_value(value) -> str:
    """One value in TOML syntax (JSON strings and numbers are valid TOML)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return json.dumps(value)


def dump_toml(data: dict) -> str:
    """Raw scenario data as a TOML document (the shapes scenario files use)."""
    top = [f"{k} = {toml_value(v)}" for k, v in data.items() if not isinstance(v, (dict, list))]
    out = top + [""]
    for name, table in data.items():
        if name == "backends":
            out += sum(([f"[backends.{b}]", *(f"{k} = {toml_value(v)}" for k, v in t.items()), ""]
                        for b, t in table.items()), [])
        elif isinstance(table, dict):
            out += [f"[{name}]", *(f"{k} = {toml_value(v)}" for k, v in table.items()), ""]
        elif isinstance(table, list):
            out += sum(([f"[[{name}]]", *(f"{k} = {toml_value(v)}" for k, v in t.items()), ""] for t in table), [])
    return "\n".join(out)
