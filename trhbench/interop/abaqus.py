"""Abaqus-format input decks of the finger: structured hex mesh, material, clamp, end couple, body
loads, fixed box obstacles as contact pairs, and one NLGEOM static step per solve time.

Shared by the `calculix` backend (dialect "calculix", run by ccx) and `bench export`
(`write_deck`, dialect "abaqus" by default). The two dialects differ only in the *FRICTION data
line (CalculiX needs a stick slope); see docs/backends/calculix.md.

Node numbering: finger nodes first, then per obstacle the nodes of its hex grid (`box_cells`), all
in one *NODE block (meshio reads only one). SI units throughout.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from trhbench import physics
from trhbench.physics import actuation
from trhbench.reference import model
from trhbench.spec import Scenario

ELEMENTS = ("C3D8I", "C3D20R")
MATERIALS = ("linear", "neo_hooke")
DIALECTS = ("calculix", "abaqus")
DEFAULTS = {"element": "C3D8I", "elements_length": 40, "elements_width": 2, "elements_thickness": 4,
            "material": "linear", "solve_times": 5, "contact_stiffness": 20.0,
            "initial_increment": 0.25, "dialect": "abaqus", "control": "moment"}
# C3D20 corner order (xi, eta, zeta) then the midside nodes of edges 1-2, 2-3, 3-4, 4-1, 5-6, ...
_CORNERS = ((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1))
_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))
# Element faces of a hex (Abaqus S1..S6) as the local coordinate each one fixes: (axis, side)
CONTROLS = "10, 16, 9, 30, 20, 4, , 10"  # I_S empty: unused by ccx, Abaqus keeps its default
_FACES = {"S1": (2, 0), "S2": (2, 1), "S3": (1, 0), "S4": (0, 1), "S5": (1, 1), "S6": (0, 0)}


@dataclass
class FingerMesh:
    """Structured hex mesh of the strip [0, L] x [-b/2, b/2] x [-h/2, h/2].

    coords : ndarray, shape (n, 3) — rest positions [m]; node id = row + 1
    grid : ndarray, shape (n, 3) — (i, j, k) index of each node on the node grid
    elements : ndarray, shape (e, 8 or 20) — node ids per element (Abaqus order)
    cells : ndarray, shape (e, 3) — (i, j, k) index of each element
    shape : (nx, ny, nz) element counts; step: node-grid points per element edge (1 or 2)
    """

    coords: np.ndarray
    grid: np.ndarray
    elements: np.ndarray
    cells: np.ndarray
    shape: tuple
    step: int
    element: str

    @property
    def n_nodes(self) -> int:
        return len(self.coords)

    def nodes_where(self, axis: int, index: int) -> np.ndarray:
        """Node ids on the grid plane `axis` = `index` (in node-grid units)."""
        return np.flatnonzero(self.grid[:, axis] == index) + 1

    def stations(self) -> list[np.ndarray]:
        """Node ids of each cross-section along x, from the clamp to the tip."""
        return [self.nodes_where(0, i) for i in range(self.shape[0] * self.step + 1)]


def finger_mesh(finger, nx: int, ny: int, nz: int, element: str = "C3D8I") -> FingerMesh:
    """Mesh the finger with nx x ny x nz hex elements of type C3D8I (8 nodes) or C3D20R (20)."""
    step = 2 if element == "C3D20R" else 1
    axes = [np.arange(n * step + 1) for n in (nx, ny, nz)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    if step == 2:
        grid = grid[np.sum(grid % 2, axis=1) <= 1]  # serendipity: no face or body centres
    lookup = {tuple(g): n + 1 for n, g in enumerate(grid)}
    size = np.array([finger.length, finger.width, finger.thickness])
    coords = grid / (np.array([nx, ny, nz]) * step) * size - np.array([0.0, size[1] / 2, size[2] / 2])
    cells = np.stack(np.meshgrid(*[np.arange(n) for n in (nx, ny, nz)], indexing="ij"), -1).reshape(-1, 3)
    local = np.array(_CORNERS) * step
    if step == 2:
        local = np.vstack([local, [(local[a] + local[b]) // 2 for a, b in _EDGES]])
    elements = np.array([[lookup[tuple(c * step + off)] for off in local] for c in cells])
    return FingerMesh(coords, grid, elements, cells, (nx, ny, nz), step, element)


# ----------------------------------------------------------------------------- keyword writers

def _id_lines(ids, per_line: int = 16) -> list[str]:
    """Integers as comma-separated data lines of at most 16 entries (the Abaqus limit)."""
    ids = [int(i) for i in ids]
    return [", ".join(map(str, ids[k:k + per_line])) for k in range(0, len(ids), per_line)]


def _element_lines(first_id: int, elements) -> list[str]:
    """Element data lines; a 20-node element continues on a second line after a trailing comma."""
    out = []
    for n, conn in enumerate(elements):
        values = [first_id + n, *map(int, conn)]
        chunks = [values[k:k + 15] for k in range(0, len(values), 15)]
        out += [", ".join(map(str, c)) + ("," if k < len(chunks) - 1 else "") for k, c in enumerate(chunks)]
    return out


def nset(name: str, ids) -> list[str]:
    """A *NSET card of the node ids."""
    return [f"*NSET, NSET={name}", *_id_lines(ids)]


def box_mesh(obstacle, cells) -> tuple[np.ndarray, np.ndarray]:
    """A box obstacle as a structured grid of `cells` (nx, ny, nz) C3D8 hexahedra: node positions,
    shape (n, 3) [m], and each hex's node rows (0-based) in C3D8 order, shape (e, 8)."""
    centre, half = np.asarray(obstacle.position, float), np.asarray(obstacle.size, float) / 2
    axes = [np.linspace(c - h, c + h, n + 1) for c, h, n in zip(centre, half, cells)]
    xyz = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    row = lambda i, j, k: (i * (cells[1] + 1) + j) * (cells[2] + 1) + k
    hexes = [[row(i + a, j + b, k + c) for a, b, c in _CORNERS]
             for i in range(cells[0]) for j in range(cells[1]) for k in range(cells[2])]
    return xyz, np.array(hexes, int)


def box_cells(obstacle, mesh: "FingerMesh", finger) -> tuple[int, int, int]:
    """Hexahedra per axis of a box obstacle: faces no larger than the finger's elements (x and z at
    its element length, y at its element width), so the box can be a slave of the finger's body."""
    nx, ny, _ = mesh.shape
    spacing = (finger.length / nx, finger.width / ny, finger.length / nx)
    return tuple(max(1, math.ceil(size / d - 1e-9)) for size, d in zip(obstacle.size, spacing))


def _finger_surface(mesh: FingerMesh, tip_face: bool = True, body: bool = True) -> list[str]:
    """Element faces of the finger's outside except the clamped base: its body (the four long
    sides, with body True) and its end face (with tip_face True; a rounded tip's cap covers it)."""
    nx, ny, nz = mesh.shape
    lines = []
    for e, (i, j, k) in enumerate(mesh.cells, start=1):
        for label, (axis, side) in _FACES.items():
            index, n = (i, j, k)[axis], (nx, ny, nz)[axis]
            if (axis == 0 and not (side == 1 and tip_face)) or (axis != 0 and not body):
                continue
            if (side == 1 and index == n - 1) or (side == 0 and index == 0):
                lines.append(f"{e}, {label}")
    return lines


def _material(scenario: Scenario, material: str) -> list[str]:
    f, env = scenario.finger, scenario.environment
    lines = ["*MATERIAL, NAME=TPU"]
    if material == "neo_hooke":
        mu = f.youngs_modulus / (2 * (1 + f.poisson_ratio))
        bulk = f.youngs_modulus / (3 * (1 - 2 * f.poisson_ratio))
        lines += ["*HYPERELASTIC, NEO HOOKE", f"{mu / 2:.9g}, {2 / bulk:.9g}"]
    else:
        lines += ["*ELASTIC", f"{f.youngs_modulus:.9g}, {f.poisson_ratio:.9g}"]
    net = f.density - env.fluid_density  # buoyancy: the body load uses the net density (seed eq 17)
    lines += ["*DENSITY", f"{abs(net):.9g}"]
    return lines


def _gravity(scenario: Scenario) -> list[str]:
    """*DLOAD GRAV with the net density's sign folded into the direction (a buoyant finger rises)."""
    env, f = scenario.environment, scenario.finger
    g = np.asarray(env.gravity, float)
    if env.g == 0.0 or f.density == env.fluid_density:
        return []
    direction = g / env.g * math.copysign(1.0, f.density - env.fluid_density)
    return ["*DLOAD", "FINGER, GRAV, {:.9g}, {:.9g}, {:.9g}, {:.9g}".format(env.g, *direction)]


@dataclass
class DeckIds:
    """Node numbers and set names a reader of the results needs."""

    ref_node: int
    rot_node: int
    obstacle_sets: list
    cap_nodes: list
    cap_elements: list = field(default_factory=list)


def deck_lines(scenario: Scenario, mesh: FingerMesh, loads, settings: dict, forces=None) -> tuple[list[str], DeckIds]:
    """The whole input deck as lines, one *STEP per entry of `loads`, ramped within the step: tip
    rotations [rad] (settings["control"] = "rotation") or tip moments [N*m] ("moment"); `forces`,
    one row per step, the magnitudes [N] of the scenario's dead [[loads]] at the step's end."""
    dialect = settings["dialect"]
    obstacle_first = mesh.n_nodes + 1
    boxes = [box_mesh(ob, box_cells(ob, mesh, scenario.finger)) for ob in scenario.obstacles]
    ref = obstacle_first + sum(len(xyz) for xyz, _ in boxes)
    rot = ref + 1 if dialect == "calculix" else ref
    cap = tip_cap(mesh, scenario.finger) if _rounded(scenario) else np.zeros((0, 3))
    cap_nodes = list(range(rot + 1, rot + 1 + len(cap)))
    wedges = cap_elements(cap_nodes) if len(cap) else np.zeros((0, 6), int)
    first_wedge = len(mesh.elements) + sum(len(h) + 1 for _, h in boxes) + 1  # + 1: a box's hull
    ids = DeckIds(ref, rot, [f"OBST{i + 1}" for i in range(len(scenario.obstacles))], cap_nodes,
                  list(range(first_wedge, first_wedge + len(wedges))))
    lines = ["*HEADING", f"trhbench {scenario.id} spec {scenario.spec_hash} ({dialect} dialect, SI units)"]
    lines += _nodes(scenario, mesh, dialect, cap, [xyz for xyz, _ in boxes])
    lines += [f"*ELEMENT, TYPE={mesh.element}, ELSET=FINGER", *_element_lines(1, mesh.elements)]
    lines += _obstacle_model(boxes, mesh, obstacle_first)
    if len(wedges):  # the rounded cap: rigid with the tip, outside ELSET FINGER (no weight, not reported)
        lines += ["*ELEMENT, TYPE=C3D6, ELSET=CAP", *_element_lines(first_wedge, wedges)]
    tip = mesh.nodes_where(0, mesh.shape[0] * mesh.step)
    lines += nset("NFINGER", range(1, mesh.n_nodes + 1)) + nset("BASE", mesh.nodes_where(0, 0))
    lines += nset("TIP", [*tip, *ids.cap_nodes]) + nset("TIPREF", sorted({ids.ref_node, ids.rot_node}))
    lines += _material(scenario, settings["material"]) + ["*SOLID SECTION, ELSET=FINGER, MATERIAL=TPU"]
    lines += ["*SOLID SECTION, ELSET=CAP, MATERIAL=TPU"] if len(wedges) else []
    lines += _rigid_tip(ids, dialect)
    lines += _contact(scenario, mesh, settings, ids)
    lines += ["*BOUNDARY", "BASE, 1, 3"] + [f"{name}, 1, 3" for name in ids.obstacle_sets]
    lines += _held_twist(scenario, ids, dialect)
    if any(ld.kind == "follower" for ld in scenario.loads):
        raise ValueError("a follower point load has no *CLOAD: a deck's concentrated loads are dead loads")
    shares = [point_load_nodes(mesh, ids, ld.arclength) for ld in scenario.loads]
    for n, value in enumerate(loads):
        point = _point_loads(scenario, shares, forces[n]) if shares else []
        lines += _step(scenario, ids, value, settings, first=n == 0, point=point)
    return lines, ids


def load_magnitudes(scenario: Scenario, times) -> np.ndarray:
    """The [[loads]] magnitudes [N] at `times` [s], shape (len(times), loads)."""
    ramps = [actuation.Ramp(ld.force) for ld in scenario.loads]
    return np.array([[r(t) for r in ramps] for t in times]).reshape(len(times), len(ramps))


def point_load_nodes(mesh: FingerMesh, ids: DeckIds, arclength: float) -> list[tuple[int, float]]:
    """(node, share) that carry a point load at rest arclength s [m]: the two cross-sections around s
    by linear interpolation, each share split evenly over its section's nodes (no couple about the
    centreline); the rigid tip section through its reference node on the centreline."""
    sections = mesh.stations()
    x = np.array([mesh.coords[ids_[0] - 1, 0] for ids_ in sections])
    k = int(np.clip(np.searchsorted(x, arclength) - 1, 0, len(x) - 2))
    w = float(np.clip((arclength - x[k]) / (x[k + 1] - x[k]), 0.0, 1.0))
    out = []
    for index, weight in ((k, 1.0 - w), (k + 1, w)):
        if weight <= 0.0:
            continue
        if index == len(sections) - 1:  # the tip section is the rigid body's
            out.append((ids.ref_node, weight))
        else:
            out += [(int(node), weight / len(sections[index])) for node in sections[index]]
    return out


def _point_loads(scenario: Scenario, shares: list, magnitudes) -> list[str]:
    """*CLOAD lines of the dead point loads at `magnitudes` [N]: every component written, zeros too,
    since a load left out of a step keeps its last value (OP=MOD)."""
    lines = ["*CLOAD"]
    for ld, nodes, f in zip(scenario.loads, shares, magnitudes):
        for node, share in nodes:
            lines += [f"{node}, {dof}, {f * share * c:.12g}" for dof, c in enumerate(ld.direction, start=1)]
    return lines


def _nodes(scenario: Scenario, mesh: FingerMesh, dialect: str, cap, box_nodes: list) -> list[str]:
    """All nodes: finger, the boxes' grids, the tip's reference (and CalculiX rotation) node, the cap."""
    extra = [(scenario.finger.length, 0.0, 0.0)] * (2 if dialect == "calculix" else 1)
    xyz = np.vstack([mesh.coords, *box_nodes, extra, cap])
    return ["*NODE"] + [f"{n}, {x:.12g}, {y:.12g}, {z:.12g}" for n, (x, y, z) in enumerate(xyz, start=1)]


def _obstacle_model(boxes: list, mesh: FingerMesh, first_node: int) -> list[str]:
    """Each box, fully fixed (so rigid), twice over its corners: as a grid of C3D8 elements whose
    outer faces are OBSTS (slave of the finger's body), and as one C3D8 on its corners whose faces
    are OBSTM (master of the finger's tip)."""
    lines = []
    node, eid = first_node, len(mesh.elements) + 1
    for i, (xyz, hexes) in enumerate(boxes):
        hull = eid + len(hexes)
        lines += [f"*ELEMENT, TYPE=C3D8, ELSET=OBSTE{i + 1}", *_element_lines(eid, hexes + node)]
        lines += _element_lines(hull, [_hull(xyz) + node])
        lines += nset(f"OBST{i + 1}", range(node, node + len(xyz)))
        lines += [f"*SOLID SECTION, ELSET=OBSTE{i + 1}, MATERIAL=TPU"]
        # one face a side: the tip slides on a face without crossing master-face boundaries
        lines += [f"*SURFACE, NAME=OBSTM{i + 1}, TYPE=ELEMENT"] + [f"{hull}, {s}" for s in _FACES]
        lines += [f"*SURFACE, NAME=OBSTS{i + 1}, TYPE=ELEMENT", *_outer_faces(eid, hexes, xyz)]
        node, eid = node + len(xyz), hull + 1
    return lines


def _hull(xyz) -> np.ndarray:
    """Rows of a box grid's 8 corner nodes in C3D8 order."""
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    corner = lambda c: int(np.argmin(np.abs(xyz - np.where(np.array(c), hi, lo)).sum(axis=1)))
    return np.array([corner(c) for c in _CORNERS], int)


def _outer_faces(first_id: int, hexes, xyz) -> list[str]:
    """'element, Sn' of the hex faces on the outside of a box grid."""
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    out = []
    for n, conn in enumerate(hexes):
        corner0, corner6 = xyz[conn[0]], xyz[conn[6]]
        for label, (axis, side) in _FACES.items():
            coord = (corner6 if side else corner0)[axis]
            if math.isclose(coord, (hi if side else lo)[axis], abs_tol=1e-12):
                out.append(f"{first_id + n}, {label}")
    return out


def _rigid_tip(ids: "DeckIds", dialect: str) -> list[str]:
    """The tip cross-section made rigid, so that its reference node carries the end couple."""
    if dialect == "calculix":
        return [f"*RIGID BODY, NSET=TIP, REF NODE={ids.ref_node}, ROT NODE={ids.rot_node}"]
    return [f"*RIGID BODY, REF NODE={ids.ref_node}, TIE NSET=TIP"]


def _held_twist(scenario: Scenario, ids: "DeckIds", dialect: str) -> list[str]:
    """Hold the rigid tip's rotations about x and z when the loads are planar (gravity in x-z).

    They are zero in the planar equilibrium; held, they stop the out-of-plane mode on which ccx's
    Newton iteration lost convergence at 138-148 deg with gravity on a 40x2x4 mesh.
    """
    if abs(scenario.environment.gravity[1]) > 0.0:
        return []
    if dialect == "calculix":
        return [f"{ids.rot_node}, 1, 1", f"{ids.rot_node}, 3, 3"]
    return [f"{ids.ref_node}, 4, 4", f"{ids.ref_node}, 6, 6"]


def _tip_load(ids: "DeckIds", value: float, control: str, dialect: str) -> list[str]:
    """Rotation about +y [rad] (control "rotation") or moment [N*m] ("moment") of the rigid tip.

    CalculiX holds the rotation in the translational dof 2 of ROT NODE, Abaqus in dof 5 of REF NODE.
    """
    node, dof = (ids.rot_node, 2) if dialect == "calculix" else (ids.ref_node, 5)
    if control == "rotation":
        return ["*BOUNDARY", f"{node}, {dof}, {dof}, {value:.12g}"]
    return ["*CLOAD", f"{node}, {dof}, {value:.12g}"]


def _rounded(scenario: Scenario) -> bool:
    """The spec's finger.tip: a rounded tip carries the rigid half-cylinder cap (only where it can touch)."""
    return bool(scenario.obstacles) and scenario.finger.tip == "rounded"


CAP_SEGMENTS = 16  # arc segments of the rounded tip's half-cylinder


def tip_cap(mesh: FingerMesh, finger, segments: int = CAP_SEGMENTS) -> np.ndarray:
    """Nodes of a half-cylinder of radius h/2 about the tip's y axis (x = L, z = 0), beyond the tip
    face: the rounded end. Per y station of the mesh, its centre then the arc from z = -h/2 to +h/2;
    shape (n_y * (segments + 2), 3) [m]. They belong to the rigid tip (`cap_elements`)."""
    phi = np.linspace(-np.pi / 2, np.pi / 2, segments + 1)
    ys = np.unique(mesh.coords[:, 1])
    r = finger.thickness / 2
    station = lambda y: [(finger.length, y, 0.0)] + [(finger.length + r * math.cos(p), y, r * math.sin(p)) for p in phi]
    return np.array([xyz for y in ys for xyz in station(y)])


def cap_elements(cap_nodes: list, segments: int = CAP_SEGMENTS) -> np.ndarray:
    """C3D6 wedges filling the cap between consecutive y stations, one per arc segment: (centre,
    arc k+1, arc k) at y_j then y_j+1 (positive volume); their face S4 is the arc, the contact
    surface. Shape (n, 6) of node ids."""
    per = segments + 2
    ids = np.asarray(cap_nodes).reshape(-1, per)
    out = [(a[0], a[k + 2], a[k + 1], b[0], b[k + 2], b[k + 1])
           for a, b in zip(ids[:-1], ids[1:]) for k in range(segments)]
    return np.array(out, int).reshape(-1, 6)


def _slave_surface(mesh: FingerMesh, ids: "DeckIds") -> list[str]:
    """The finger's contact surfaces (surface to surface): FINGERT, its tip (the end face, or with a
    rounded tip the cap's arc faces), and FINGERB, its body (the long sides)."""
    tip = ["*SURFACE, NAME=FINGERT, TYPE=ELEMENT"]
    tip += [f"{e}, S4" for e in ids.cap_elements] if ids.cap_elements else _finger_surface(mesh, body=False)
    return tip + ["*SURFACE, NAME=FINGERB, TYPE=ELEMENT", *_finger_surface(mesh, tip_face=False)]


def _contact(scenario: Scenario, mesh: FingerMesh, settings: dict, ids: "DeckIds") -> list[str]:
    """Two contact pairs a box, as ccx pushes along the master's normal: the tip (slave) on the box
    (master), whose face is flat where a tip lands on it; the box (slave, its grid) on the finger's
    body (master), whose normal is the right one where the body lies across a box edge."""
    if not scenario.obstacles:
        return []
    nx, ny, nz = mesh.shape
    size = min(scenario.finger.length / nx, scenario.finger.width / ny, scenario.finger.thickness / nz)
    slope = settings["contact_stiffness"] * scenario.finger.youngs_modulus / size  # penalty slope
    lines = _slave_surface(mesh, ids)
    for i, ob in enumerate(scenario.obstacles):
        for pair in (f"FINGERT, OBSTM{i + 1}", f"OBSTS{i + 1}, FINGERB"):
            lines += [f"*CONTACT PAIR, INTERACTION=SI{i + 1}, TYPE=SURFACE TO SURFACE", pair]
        lines += [f"*SURFACE INTERACTION, NAME=SI{i + 1}", "*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR",
                  f"{slope:.6g}"]
        if ob.friction > 0:
            # CalculiX needs the stick slope (shear stress per slip) on the data line; Abaqus infers it
            stick = f", {slope:.6g}" if settings["dialect"] == "calculix" else ""
            lines += ["*FRICTION", f"{ob.friction:.6g}{stick}"]
    return lines


def _step(scenario: Scenario, ids: DeckIds, value: float, settings: dict, first: bool, point=()) -> list[str]:
    inc = settings["initial_increment"]
    lines = ["*STEP, NLGEOM, INC=1000", "*STATIC", f"{inc:g}, 1.0, {inc * 1e-4:g}, {max(inc, 0.25):g}"]
    # 10/16/30 iterations before the divergence check, the log-rate check and the cutback (ccx
    # defaults 4/8/16): the rigid tip converges steadily but slowly, the defaults cut it to tiny steps
    lines += ["*CONTROLS, PARAMETERS=TIME INCREMENTATION", CONTROLS]
    lines += _tip_load(ids, value, settings["control"], settings["dialect"])
    lines += point
    if first:
        lines += _gravity(scenario)
    lines += ["*NODE PRINT, NSET=NFINGER", "U", "*NODE PRINT, NSET=TIPREF", "RF" if settings["dialect"] == "calculix" else "RF, RM"]
    for name in ids.obstacle_sets:
        lines += [f"*NODE PRINT, NSET={name}, TOTALS=ONLY", "RF"]
    return lines + ["*END STEP"]


# ----------------------------------------------------------------------------- export

def solve_times(scenario: Scenario, count: int) -> np.ndarray:
    """`count` evenly spaced load times in (0, duration] plus the schedule's knots inside [s]."""
    duration = scenario.simulation.duration
    act = scenario.actuator
    knots = [t for t in physics.schedule_knots(scenario) if 0.0 < t < duration]
    return np.unique(np.round(np.concatenate([np.linspace(0.0, duration, count + 1)[1:], knots]), 12))


def write_deck(scenario: Scenario, path, **settings) -> Path:
    """Write the deck of `scenario` for Abaqus (dialect="abaqus", default) or CalculiX.

    The moment of each step is the actuator's M(t, theta) at the circular-arc tip angle
    theta = L M / EI of that load (gravity and contact ignored), since a deck cannot iterate on its
    own result; the `calculix` backend iterates on theta instead. Settings (keys of
    DEFAULTS): element, elements_length/width/thickness, material, solve_times, contact_stiffness,
    initial_increment, dialect. Returns the path written.
    """
    unknown = set(settings) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"unknown deck settings {sorted(unknown)}; expected {sorted(DEFAULTS)}")
    opts = {**DEFAULTS, **settings}
    f = scenario.finger
    mesh = finger_mesh(f, opts["elements_length"], opts["elements_width"], opts["elements_thickness"], opts["element"])
    act = actuation.Actuation(scenario)
    times = solve_times(scenario, opts["solve_times"])
    moments = [act.moment(t, _arc_angle(scenario, t)) for t in times]
    lines, _ = deck_lines(scenario, mesh, moments, opts, load_magnitudes(scenario, times))
    path = Path(path)
    path.write_text("\n".join(lines) + "\n", encoding="ascii")
    return path


def _arc_angle(scenario: Scenario, t: float) -> float:
    try:
        return model.uniform_moment_tip_angle(scenario, t)
    except model.ModelRangeError:
        return 0.0


# ----------------------------------------------------------------------------- chambered finger

def chamber_cells(shape, period: int = 4) -> np.ndarray:
    """Boolean mask over the cells of `shape` (nx, ny, nz): PneuNet-style chambers above the
    mid-plane, `period - 1` cells long, separated by one-cell walls, closed by one-cell skins."""
    nx, ny, nz = shape
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    hollow = (i >= 1) & (i <= nx - 2) & (i % period != 0) & (j >= 1) & (j <= ny - 2)
    return (hollow & (k >= nz // 2) & (k <= nz - 2)).reshape(-1)


def chambered_deck_lines(scenario: Scenario, shape, pressures, material: str = "linear",
                         period: int = 4) -> tuple[list[str], FingerMesh, np.ndarray]:
    """Deck of the clamped finger with pressurised chambers: one NLGEOM step per pressure [Pa] on
    the chamber walls (*DLOAD P, a follower load). Returns the lines, the full mesh and the ids
    of the nodes written (nodes only inside chambers are left out)."""
    mesh = finger_mesh(scenario.finger, *shape)
    hollow = chamber_cells(shape, period)
    solid = np.flatnonzero(~hollow)
    used = np.unique(mesh.elements[solid])
    lines = ["*HEADING", f"trhbench chambered {scenario.id}", "*NODE"]
    lines += [f"{n}, {x:.12g}, {y:.12g}, {z:.12g}" for n, (x, y, z) in zip(used, mesh.coords[used - 1])]
    lines += ["*ELEMENT, TYPE=C3D8I, ELSET=FINGER", *_element_lines_ids(solid + 1, mesh.elements[solid])]
    lines += nset("NFINGER", used) + nset("BASE", mesh.nodes_where(0, 0))
    lines += _material(scenario, material) + ["*SOLID SECTION, ELSET=FINGER, MATERIAL=TPU", "*BOUNDARY", "BASE, 1, 3"]
    walls = _chamber_walls(mesh, hollow)
    for p in pressures:
        lines += ["*STEP, NLGEOM, INC=1000", "*STATIC", "0.25, 1.0, 2.5e-05, 0.25",
                  "*CONTROLS, PARAMETERS=TIME INCREMENTATION", CONTROLS, "*DLOAD"]
        lines += [f"{e}, P{face[1:]}, {p:.9g}" for e, face in walls]  # *DLOAD names face Sn "Pn"
        lines += _gravity(scenario) + ["*NODE PRINT, NSET=NFINGER", "U", "*END STEP"]
    return lines, mesh, used


def _element_lines_ids(ids, elements) -> list[str]:
    return [", ".join(map(str, [int(e), *map(int, conn)])) for e, conn in zip(ids, elements)]


def _chamber_walls(mesh: FingerMesh, hollow: np.ndarray) -> list[tuple[int, str]]:
    """(element id, face label) of solid faces that border a chamber cell."""
    index = {tuple(c): n for n, c in enumerate(mesh.cells)}
    out = []
    for n in np.flatnonzero(~hollow):
        for label, (axis, side) in _FACES.items():
            step = np.zeros(3, int)
            step[axis] = 1 if side == 1 else -1
            other = index.get(tuple(mesh.cells[n] + step))
            if other is not None and hollow[other]:
                out.append((n + 1, label))
    return out


def chamber_moment_estimate(finger, shape, pressure: float, period: int = 4) -> tuple[float, float]:
    """First-order end-cap model of the chambered finger: each chamber's thrust p A_c, carried by
    its walls at the lever e = z_c - z_na about the hollow section's neutral axis, bends the
    chambered lengths only. Returns (moment [N*m], tip angle [rad] = M l_chambers / EI_hollow)."""
    nx, ny, nz = shape
    b, h, E = finger.width, finger.thickness, finger.youngs_modulus
    dy, dz, dx = b / ny, h / nz, finger.length / nx
    top = nz - 1 - nz // 2  # chamber layers
    a_c, z_c = (ny - 2) * dy * top * dz, (nz // 2 * dz + top * dz / 2) - h / 2
    area = b * h - a_c
    z_na = -a_c * z_c / area
    inertia = b * h**3 / 12 + b * h * z_na**2 - ((ny - 2) * dy * (top * dz) ** 3 / 12 + a_c * (z_c - z_na) ** 2)
    cells = [i for i in range(1, nx - 1) if i % period != 0]
    moment = pressure * a_c * (z_c - z_na)
    return moment, moment * len(cells) * dx / (E * inertia)
