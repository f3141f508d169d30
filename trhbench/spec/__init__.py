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
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from trhbench.physics import torque
from trhbench.spec import units
from trhbench.spec.fields import (REQUIRED, Choice, Field, Integer, Problems, Quantity, Schedule, Text,
                             Vector, parse_table)

SCHEMA_VERSION = 1
# package data, so an installed wheel finds them as well as a checkout (scenarios/ is trhbench.scenarios)
SCENARIO_DIR = Path(str(resources.files("trhbench.scenarios")))

# Physical ranges in the tables below keep every input finite through the model (EI ~ E b h^3: a
# length of 1e120 m or a thickness of 1e-120 m would overflow or vanish); the schema shows them.
MAX_SAMPLES = 100_000  # recorded samples per case (duration / output_interval)
# Counts that size every engine's model and the reference's contact solve: ten thousand boxes were accepted.
MAX_OBSTACLES = 100
MAX_LOADS = 100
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
    "depth": Quantity(0.0, "depth of the clamp below the surface", units.LENGTH, ge=0, le=11000),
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
            "obstacles": OBSTACLE, "loads": LOAD, "simulation": SIMULATION}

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

    @property
    def name(self) -> str:
        """Scenario id without its version suffix."""
        return self.id.rsplit("-v", 1)[0]

    @property
    def frictional(self) -> bool:
        """Some obstacle has Coulomb friction (friction > 0)."""
        return any(o.friction > 0 for o in self.obstacles)

    def physics(self) -> dict:
        """Everything that defines the physics (not the engine settings), as plain data."""
        data = asdict(self)
        data.pop("backends"), data.pop("source")
        if not data["loads"]:  # a spec without [[loads]] keeps the hash it had before they existed
            del data["loads"]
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


def _check_actuator(act: dict, problems: Problems) -> None:
    needs = {"flexor": "pressure", "extensor": "pressure", "constant_moment": "moment"}[act["model"]]
    other = "moment" if needs == "pressure" else "pressure"
    if act[needs] is None:
        problems.add(f"actuator.{needs}", REQUIRED, f"required for model = {act['model']!r}")
    if act[other] is not None:
        problems.add(f"actuator.{other}", REQUIRED, f"not used by model = {act['model']!r}; remove it")
    if act["model"] == "flexor" and None not in (act["segment_width"], act["tube_radius"], act["segments"]):
        theta = np.linspace(0.0, 2 * np.pi * 0.999, 400)
        a = torque.flexor_half_width(theta, act["segments"], act["segment_width"], act["tube_radius"])
        if np.max(a) >= act["tube_radius"]:
            problems.add("actuator", REQUIRED,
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
    """The parsed tables of [[name]] (at most `most`), those with every field valid (the others are in `problems`)."""
    items = data.get(name, [])
    if not isinstance(items, list):
        problems.add(name, items, f"expected an array of tables [[{name}]]")
        return []
    if len(items) > most:
        problems.add(name, REQUIRED, f"{len(items)} tables [[{name}]]: expected at most {most}")
        return []
    parsed = [parse_table(item, fields, f"{name}[{i}]", problems) for i, item in enumerate(items)]
    return [t for t in parsed if None not in t.values()]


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
    backends = data.get("backends", {})
    if not isinstance(backends, dict) or not all(isinstance(v, dict) for v in backends.values()):
        problems.add("backends", backends, "expected tables [backends.NAME] of engine settings")
        backends = {}
    if problems.lines:
        raise SpecError(problems.lines)
    _check_actuator(raw["actuator"], problems)
    _check_obstacles(obstacles, raw["finger"], problems)
    loads = _checked_loads(loads, raw["finger"], problems)
    env = _environment(raw["environment"], raw["finger"], problems)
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
                    backends, source, tuple(loads))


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
    for name, fields in SECTIONS.items():
        title = {"": "Top level", "obstacles": "[[obstacles]] (any number)"}.get(name, f"[{name}]")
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
