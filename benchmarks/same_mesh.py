"""Same mesh, every FEM engine: pybullet_fem, drake_fem, genesis_fem and CalculiX C3D4 static runs load
the one Kuhn tetrahedral mesh of `trhbench.physics.mesh` at each resolution, under a uniform moment with gravity off.

Each engine's settled tip angle is compared with the CalculiX C3D4 static solution on the same
mesh under the same load (engine error: same elements, same nodes, same load: an end couple on a
rigid tip for pybullet_fem and drake_fem, the muscle active stress for genesis_fem) and with the
elastica M L / EI (element plus engine error). The measured blocks of results/same_mesh.md.

    .venv/bin/python benchmarks/same_mesh.py [--quick | --dry]  # about 3 minutes on 2 cores, genesis_fem skipped
    .venv-genesis/bin/python benchmarks/same_mesh.py            # with genesis_fem (the genesis extra): about 15 minutes
"""
from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import numpy as np

from trhbench import spec
from trhbench.backends import registry
from trhbench.interop import abaqus, ccx
from trhbench.physics.mesh import strip_tet_mesh
from trhbench.run import runner
from trhbench.studies.convergence import Block, main, scenario_file

ROOT = Path(__file__).resolve().parents[1]
RESOLUTIONS = ((10, 1, 1), (20, 1, 2), (40, 1, 4))  # hexahedra along, across, through (6 tets each)
THETA = 0.5  # (rad) elastica tip angle M L / EI of the load: small strain, well inside every engine's range
ENGINES = ("pybullet_fem", "drake_fem", "genesis_fem")
REFERENCE = {"genesis_fem": "ccx_active"}  # the C3D4 run under that engine's load; others: "ccx" (tip couple)


def scenario_data(theta: float = THETA) -> tuple[dict, float]:
    """Constant moment M = EI theta / L [N*m] from t = 0, gravity off, critically damped, settled by 0.6 s."""
    probe = spec.from_dict({"id": "same_mesh-v1", "actuator": {"model": "constant_moment", "moment": "0 N*m"},
                           "simulation": {"duration": "0.6 s", "output_interval": "0.1 s"}})
    f = probe.finger
    moment = f.bending_stiffness * theta / f.length
    return {"id": "same_mesh-v1", "finger": {"damping_ratio": 1.0},
            "actuator": {"model": "constant_moment", "moment": f"{moment!r} N*m"},
            "environment": {"gravity": [0, 0, 0]},
            "simulation": {"duration": "0.6 s", "output_interval": "0.1 s"}}, moment


def scenario(theta: float = THETA):
    """The scenario of `scenario_data` and its moment [N*m]."""
    data, moment = scenario_data(theta)
    return spec.from_dict(data), moment


def c3d4_deck(finger, shape, moment: float) -> str:
    """CalculiX deck: the mesh's tets as C3D4, x = 0 face clamped, the tip face a rigid body whose
    rotation node carries the moment [N*m] about +y (NLGEOM static)."""
    points, tets = strip_tet_mesh(finger.length, finger.width, finger.thickness, *shape)
    n = len(points)
    root = np.flatnonzero(points[:, 0] <= 1e-12) + 1
    tip = np.flatnonzero(points[:, 0] >= finger.length - 1e-12) + 1
    ref, rot = n + 1, n + 2
    lines = ["*NODE"] + [f"{i + 1}, {x:.12g}, {y:.12g}, {z:.12g}" for i, (x, y, z) in enumerate(points)]
    lines += [f"{ref}, {finger.length:.12g}, 0, 0", f"{rot}, {finger.length:.12g}, 0, 0"]
    lines += ["*ELEMENT, TYPE=C3D4, ELSET=EFINGER"] + [f"{k + 1}, " + ", ".join(str(v + 1) for v in t)
                                                       for k, t in enumerate(tets)]
    lines += abaqus.nset("ROOT", root) + abaqus.nset("TIP", tip) + abaqus.nset("ROTN", [rot])
    lines += ["*MATERIAL, NAME=TPU", "*ELASTIC", f"{finger.youngs_modulus:.9g}, {finger.poisson_ratio:.9g}",
              "*SOLID SECTION, ELSET=EFINGER, MATERIAL=TPU", f"*RIGID BODY, NSET=TIP, REF NODE={ref}, ROT NODE={rot}",
              "*BOUNDARY", "ROOT, 1, 3", f"{rot}, 1, 1", f"{rot}, 3, 3",  # planar: no twist, no out-of-plane tilt
              "*STEP, NLGEOM, INC=1000", "*STATIC", "0.25, 1.0, 1e-5, 0.25", "*CLOAD", f"{rot}, 2, {moment:.12g}",
              "*NODE PRINT, NSET=ROTN", "U", "*END STEP"]
    return "\n".join(lines) + "\n"


def active_stress_per_height(finger, shape, moment: float) -> float:
    """c [1/m] of the active nominal stress E c z along x, z the tet's centroid height, whose moment over
    a hexahedron slab is `moment` [N*m]: the load genesis_fem's muscle material carries."""
    points, tets = strip_tet_mesh(finger.length, finger.width, finger.thickness, *shape)
    zc = points[tets].mean(axis=1)[:, 2]
    volume = finger.length * finger.width * finger.thickness / len(tets)  # equal Kuhn tets
    return moment / (finger.youngs_modulus * np.sum(zc**2) * volume / finger.length)


def c3d4_active_deck(finger, shape, moment: float) -> str:
    """CalculiX deck: the same tets as C3D4 under genesis_fem's load, an active stress -E c z along x.

    It is an eigenstrain (1, -nu, -nu) T with T = c z at the nodes: C3D4's one integration point
    sees the centroid's T, and for an isotropic solid that eigenstrain is the uniaxial stress E T
    along x (the lateral stresses cancel). x = 0 face clamped, tip face free (NLGEOM static).
    """
    points, tets = strip_tet_mesh(finger.length, finger.width, finger.thickness, *shape)
    c = active_stress_per_height(finger, shape, moment)
    nu = finger.poisson_ratio
    root = np.flatnonzero(points[:, 0] <= 1e-12) + 1
    tip = np.flatnonzero(points[:, 0] >= finger.length - 1e-12) + 1
    lines = ["*NODE"] + [f"{i + 1}, {x:.12g}, {y:.12g}, {z:.12g}" for i, (x, y, z) in enumerate(points)]
    lines += ["*ELEMENT, TYPE=C3D4, ELSET=EFINGER"] + [f"{k + 1}, " + ", ".join(str(v + 1) for v in t)
                                                       for k, t in enumerate(tets)]
    lines += abaqus.nset("ROOT", root) + abaqus.nset("TIP", tip) + abaqus.nset("NALL", range(1, len(points) + 1))
    lines += ["*MATERIAL, NAME=TPU", "*ELASTIC", f"{finger.youngs_modulus:.9g}, {nu:.9g}",
              "*EXPANSION, TYPE=ORTHO, ZERO=0", f"1.0, {-nu:.9g}, {-nu:.9g}",
              "*SOLID SECTION, ELSET=EFINGER, MATERIAL=TPU", "*INITIAL CONDITIONS, TYPE=TEMPERATURE", "NALL, 0.0",
              "*BOUNDARY", "ROOT, 1, 3", "*STEP, NLGEOM, INC=1000", "*STATIC", "0.25, 1.0, 1e-5, 0.25", "*TEMPERATURE"]
    lines += [f"{i + 1}, {c * z:.12g}" for i, z in enumerate(points[:, 2])]
    lines += ["*NODE PRINT, NSET=TIP", "U", "*END STEP"]
    return "\n".join(lines) + "\n"


def ccx_active_tip(finger, shape, moment: float) -> tuple[float, float]:
    """C3D4 static tip angle [rad] under the active-stress load (the tip face's best-fit line in x-z)
    and the length change of the tip face's centre [m]."""
    points, _ = strip_tet_mesh(finger.length, finger.width, finger.thickness, *shape)
    tip = np.flatnonzero(points[:, 0] >= finger.length - 1e-12)
    u = _last_displacements(c3d4_active_deck(finger, shape, moment), "TIP")[0][:len(tip), 1:4]
    face = (points[tip] + u)[:, [0, 2]]
    normal = np.linalg.svd(face - face.mean(axis=0))[2][-1]
    normal = normal if normal[0] > 0 else -normal
    return math.atan2(-normal[1], normal[0]), float(u[:, 0].mean())


def ccx_tip_angle(finger, shape, moment: float) -> tuple[float, float]:
    """The C3D4 static tip rotation about +y [rad] (the rotation node's dof 2) and ccx's wall time [s]."""
    rows, wall = _last_displacements(c3d4_deck(finger, shape, moment), "ROTN")
    return float(rows[0, 2]), wall


def _last_displacements(deck: str, node_set: str):
    """ccx on the deck: the rows (node, u_x, u_y, u_z) of node_set at the last time, and ccx's wall time [s]."""
    with tempfile.TemporaryDirectory(prefix="trhbench-c3d4-") as tmp:
        proc, wall = ccx.run(deck, Path(tmp))
        found = ccx.blocks(Path(tmp, "finger.dat").read_text()) if Path(tmp, "finger.dat").exists() else {}
        if proc.returncode or not found or ("displacements", node_set) not in found[max(found)]:
            raise RuntimeError(f"ccx wrote no displacements of {node_set}: " + ccx.errors(proc.stdout, Path(tmp)))
    return found[max(found)][("displacements", node_set)], wall


def rows(ctx) -> list[dict]:
    """One dict per resolution: ccx and engine angles [rad] (None where an engine did not run or settle)
    and wall times [s]."""
    data, moment = scenario_data()
    sc, path = spec.from_dict(data), scenario_file(data, ctx.folder)
    out = []
    for shape in RESOLUTIONS[:1] if ctx.quick else RESOLUTIONS:
        row = {"shape": shape, "tets": 6 * math.prod(shape)}
        row["ccx"], row["ccx_s"] = ccx_tip_angle(sc.finger, shape, moment)
        row["ccx_active"], _ = ccx_active_tip(sc.finger, shape, moment)
        settings = dict(zip(("elements_length", "elements_width", "elements_thickness"), shape))
        records = runner.run_cases([runner.Case(path, name, settings) for name in ENGINES], progress=ctx.progress)
        for name, r in zip(ENGINES, records):
            angle = (r.get("metrics") or {}).get("tip_angle_deg")  # the registry's: None where not settled
            row[name] = None if angle is None else math.radians(angle)
            row[name + "_s"] = (r.get("metrics") or {}).get("wall_s")
        out.append(row)
    return out


def pct(value, reference) -> str:
    return "—" if value is None else f"{100 * (value / reference - 1):+.1f} %"


def table(data: list[dict]) -> str:
    """The Markdown table: angles over the elastica, engine errors against C3D4, total against the elastica."""
    head = ["mesh (hex x 6 tets)", "tets", "C3D4 θ/θ_el", "C3D4 active stress θ/θ_el"]
    for name in ENGINES:
        head += [f"{name} θ/θ_el", f"{name} vs C3D4 (engine)", f"{name} vs elastica (element + engine)"]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for r in data:
        cells = ["x".join(map(str, r["shape"])), str(r["tets"]), f"{r['ccx'] / THETA:.3f}",
                 f"{r['ccx_active'] / THETA:.3f}"]
        for name in ENGINES:
            value = r[name]
            cells += ["—" if value is None else f"{value / THETA:.3f}", pct(value, r[REFERENCE.get(name, "ccx")]),
                      pct(value, THETA)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def times(data: list[dict]) -> str:
    head = ["mesh", "ccx static [s]"] + [f"{name} 0.6 s simulated [s]" for name in ENGINES]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for r in data:
        cells = ["x".join(map(str, r["shape"])), f"{r['ccx_s']:.2f}"]
        cells += ["—" if r[n + "_s"] is None else f"{r[n + '_s']:.1f}" for n in ENGINES]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def measured(ctx) -> str:
    data = rows(ctx)
    versions = ", ".join(registry.load_class(n).version() for n in ENGINES if not registry.missing(n))
    return f"{table(data)}\n\nWall times ({versions}; CalculiX from the system):\n\n{times(data)}"


if __name__ == "__main__":  # the fork server re-imports this module in each case's process
    sys.exit(main(ROOT / "results" / "same_mesh.md", [Block("measured", measured)]))
