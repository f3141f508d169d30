"""SofaPython3 + SoftRobots scene of a scenario, for SOFA users (written here, never run here).

`write_scene(scenario, path)` writes the scene script at `path` and beside it three mesh files:
`<stem>_finger.vtk` (legacy VTK tetrahedra of the strip with a cavity), `<stem>_cavity.stl` (the
cavity's walls, for SurfacePressureConstraint) and `<stem>_surface.stl` (the outer surface, for
collision). The components follow the SoftRobots PneunetGripper tutorial. SI units throughout.

The benchmark's actuator is an internal moment; SOFA's pneumatic actuator is a pressure on a
cavity. The cavity is a channel above the mid-plane; its pressure is set so that the end-cap
thrust p A_c z_c equals M(t, theta) at the circular-arc angle of that load. That is a first-order
equivalence, not the same load: see docs/backends/calculix.md.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from trhbench.interop import abaqus
from trhbench.physics import actuation
from trhbench.physics.mesh import write_vtk
from trhbench.spec import Scenario

# hex corners (C3D8 order) split into 6 tetrahedra around the 0-6 diagonal (conforming on a grid)
_HEX_TETS = ((0, 1, 2, 6), (0, 2, 3, 6), (0, 3, 7, 6), (0, 7, 4, 6), (0, 4, 5, 6), (0, 5, 1, 6))
# hex faces as corner quads, outward, in the order of abaqus._FACES (S1..S6)
_HEX_QUADS = ((0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7))
_NEIGHBOUR = ((0, 0, -1), (0, 0, 1), (0, -1, 0), (1, 0, 0), (0, 1, 0), (-1, 0, 0))
MESH = (20, 4, 4)  # hex cells along x, y, z before the split into tetrahedra


def cavity_cells(shape) -> np.ndarray:
    """Boolean mask, shape (nx*ny*nz,): the channel of cells above the mid-plane, inside the walls."""
    nx, ny, nz = shape
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    mask = (i >= 1) & (i <= nx - 2) & (j >= 1) & (j <= ny - 2) & (k == nz // 2)
    return mask.reshape(-1)


def _faces(mesh: abaqus.FingerMesh, solid: np.ndarray, toward) -> list:
    """Triangles (node ids) of solid cells' faces whose neighbour satisfies `toward(index)`."""
    index = {tuple(c): n for n, c in enumerate(mesh.cells)}
    tris = []
    for n in np.flatnonzero(solid):
        for quad, step in zip(_HEX_QUADS, _NEIGHBOUR):
            other = index.get(tuple(mesh.cells[n] + step))
            if toward(other):
                a, b, c, d = (mesh.elements[n][q] for q in quad)
                tris += [(a, b, c), (a, c, d)]
    return tris


def _write_stl(path: Path, points, tris) -> None:
    out = ["solid trhbench"]
    for tri in tris:
        p = points[list(tri)]
        normal = np.cross(p[1] - p[0], p[2] - p[0])
        normal /= np.linalg.norm(normal)
        out += [f"facet normal {normal[0]:.6g} {normal[1]:.6g} {normal[2]:.6g}", "outer loop",
                *(f"vertex {x:.9g} {y:.9g} {z:.9g}" for x, y, z in p), "endloop", "endfacet"]
    path.write_text("\n".join(out + ["endsolid trhbench"]) + "\n", encoding="ascii")


def write_meshes(scenario: Scenario, stem: Path) -> dict:
    """Write the finger, cavity and surface meshes; returns file names and the cavity's A_c z_c [m^3]."""
    mesh = abaqus.finger_mesh(scenario.finger, *MESH)
    hollow = cavity_cells(MESH)
    solid = ~hollow
    points = mesh.coords
    tets = [[conn[v] - 1 for v in tet] for conn in mesh.elements[solid] for tet in _HEX_TETS]
    # cavity walls: solid faces toward a hollow cell, turned to face into the solid (outward of the cavity)
    walls = [(a - 1, c - 1, b - 1) for a, b, c in _faces(mesh, solid, lambda o: o is not None and hollow[o])]
    outer = [(a - 1, b - 1, c - 1) for a, b, c in _faces(mesh, solid, lambda o: o is None)]
    names = {k: f"{stem.name}_{k}.{ext}" for k, ext in (("finger", "vtk"), ("cavity", "stl"), ("surface", "stl"))}
    write_vtk(stem.parent / names["finger"], points, tets)
    _write_stl(stem.parent / names["cavity"], points, walls)
    _write_stl(stem.parent / names["surface"], points, outer)
    f = scenario.finger
    nx, ny, nz = MESH
    area = (ny - 2) / ny * f.width * f.thickness / nz
    z_c = (nz // 2 + 0.5) / nz * f.thickness - f.thickness / 2
    return {**names, "lever": area * z_c}


def pressure_table(scenario: Scenario, lever: float, n: int = 21):
    """Times [s] and cavity pressures [Pa] whose end-cap moment p A_c z_c is M(t, theta_arc)."""
    act = actuation.Actuation(scenario)
    times = np.linspace(0.0, scenario.simulation.duration, n)
    moments = [act.moment(t, abaqus._arc_angle(scenario, t)) for t in times]
    return times, np.array(moments) / lever


def write_scene(scenario: Scenario, path) -> Path:
    """Write a SofaPython3 scene (`createScene(rootNode)`) and its meshes; returns the scene path."""
    path = Path(path)
    files = write_meshes(scenario, path.with_suffix(""))
    times, pressures = pressure_table(scenario, files["lever"])
    path.write_text(_scene_text(scenario, files, times, pressures), encoding="utf-8")
    return path


def _scene_text(scenario: Scenario, files: dict, times, pressures) -> str:
    f, env = scenario.finger, scenario.environment
    # buoyancy folded into gravity: the finger's inertia stays its own mass (no added mass here)
    g = np.asarray(env.gravity) * (1 - env.fluid_density / f.density)
    boxes = [(list(ob.position), list(ob.size), ob.friction) for ob in scenario.obstacles]
    mu = max([b[2] for b in boxes], default=0.0)
    return _TEMPLATE.format(
        id=scenario.id, spec_hash=scenario.spec_hash, finger=files["finger"], cavity=files["cavity"],
        surface=files["surface"], gravity=[float(v) for v in g], E=f.youngs_modulus, nu=f.poisson_ratio,
        mass=f.density * f.length * f.width * f.thickness, clamp=[-1e-3, -f.width, -f.thickness, 1e-4, f.width, f.thickness],
        times=[round(float(t), 9) for t in times], pressures=[float(p) for p in pressures], boxes=boxes, mu=mu,
        dt=min(1e-3, scenario.simulation.output_interval), alarm=f.thickness / 2, contact=f.thickness / 10)


_TEMPLATE = '''"""SOFA scene of trhbench scenario {id} (spec {spec_hash}), written by trhbench.interop.sofa.write_scene.

Not run by trhbench: check it in your SOFA (SofaPython3 + SoftRobots) before trusting it.
SI units. The cavity pressure follows PRESSURES (end-cap equivalence to the benchmark's moment).
"""
import numpy as np

import Sofa.Core

TIMES = {times}
PRESSURES = {pressures}  # Pa
BOXES = {boxes}  # (centre, size, friction) of the fixed boxes [m]


def box_mesh(centre, size):
    """Corner positions and 12 outward triangles of a box."""
    c, h = np.asarray(centre), np.asarray(size) / 2
    corners = [list(c + h * np.array([sx, sy, sz])) for sz in (-1, 1) for sy in (-1, 1) for sx in (-1, 1)]
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    return corners, [t for a, b, c_, d in quads for t in ((a, b, c_), (a, c_, d))]


class PressureController(Sofa.Core.Controller):
    """Sets the cavity pressure of the schedule at each time step."""

    def __init__(self, constraint, node):
        super().__init__()
        self.constraint, self.node = constraint, node

    def onAnimateBeginEvent(self, event):
        t = self.node.getRoot().time.value
        self.constraint.value = [float(np.interp(t, TIMES, PRESSURES))]


def createScene(rootNode):
    rootNode.addObject("RequiredPlugin", pluginName="SoftRobots SofaPython3")
    rootNode.gravity.value = {gravity}
    rootNode.dt.value = {dt}
    rootNode.addObject("FreeMotionAnimationLoop")
    rootNode.addObject("GenericConstraintSolver", tolerance=1e-12, maxIterations=10000)
    rootNode.addObject("DefaultPipeline")
    rootNode.addObject("BruteForceBroadPhase")
    rootNode.addObject("BVHNarrowPhase")
    rootNode.addObject("DefaultContactManager", response="FrictionContactConstraint", responseParams="mu={mu}")
    rootNode.addObject("LocalMinDistance", name="Proximity", alarmDistance={alarm}, contactDistance={contact}, angleCone=0.0)

    finger = rootNode.addChild("finger")
    finger.addObject("EulerImplicitSolver", name="odesolver", rayleighStiffness=0.1, rayleighMass=0.1)
    finger.addObject("SparseLDLSolver", name="preconditioner")
    finger.addObject("MeshVTKLoader", name="loader", filename="{finger}")
    finger.addObject("MeshTopology", src="@loader", name="container")
    finger.addObject("MechanicalObject", name="tetras", template="Vec3")
    finger.addObject("UniformMass", totalMass={mass})
    finger.addObject("TetrahedronFEMForceField", template="Vec3", name="FEM", method="large",
                     poissonRatio={nu}, youngModulus={E})
    finger.addObject("BoxROI", name="boxROI", box={clamp}, doUpdate=False)
    finger.addObject("RestShapeSpringsForceField", points="@boxROI.indices", stiffness=1e12, angularStiffness=1e12)
    finger.addObject("LinearSolverConstraintCorrection")

    cavity = finger.addChild("cavity")
    cavity.addObject("MeshSTLLoader", name="loader", filename="{cavity}")
    cavity.addObject("MeshTopology", src="@loader", name="topo")
    cavity.addObject("MechanicalObject", name="cavity")
    pressure = cavity.addObject("SurfacePressureConstraint", name="SurfacePressureConstraint", template="Vec3",
                                value=0.0, triangles="@topo.triangles", valueType="pressure")
    cavity.addObject("BarycentricMapping", name="mapping", mapForces=False, mapMasses=False)

    collision = finger.addChild("collisionFinger")
    collision.addObject("MeshSTLLoader", name="loader", filename="{surface}")
    collision.addObject("MeshTopology", src="@loader", name="topo")
    collision.addObject("MechanicalObject", name="collisMech")
    collision.addObject("TriangleCollisionModel", selfCollision=False)
    collision.addObject("LineCollisionModel", selfCollision=False)
    collision.addObject("PointCollisionModel", selfCollision=False)
    collision.addObject("BarycentricMapping")

    for n, (centre, size, _) in enumerate(BOXES):
        corners, triangles = box_mesh(centre, size)
        box = rootNode.addChild(f"box{{n}}")
        box.addObject("MeshTopology", position=corners, triangles=triangles)
        box.addObject("MechanicalObject", position=corners)
        box.addObject("TriangleCollisionModel", simulated=False, moving=False)
        box.addObject("LineCollisionModel", simulated=False, moving=False)
        box.addObject("PointCollisionModel", simulated=False, moving=False)

    rootNode.addObject(PressureController(pressure, rootNode))
    return rootNode
'''
