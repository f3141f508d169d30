"""SOFA scene exporter (not runnable here: parsed, components named as in SoftRobots' PneunetGripper
tutorial, meshes load) and the external-results importer."""
import ast
import hashlib

import numpy as np
import pytest

from trhbench import spec
from trhbench.interop import sofa
from trhbench.outputs import importer

TUTORIAL_COMPONENTS = {"MeshVTKLoader", "MeshTopology", "MechanicalObject", "TetrahedronFEMForceField",
                       "UniformMass", "BoxROI", "RestShapeSpringsForceField", "SurfacePressureConstraint",
                       "BarycentricMapping", "EulerImplicitSolver", "SparseLDLSolver", "MeshSTLLoader",
                       "FreeMotionAnimationLoop", "GenericConstraintSolver", "LinearSolverConstraintCorrection",
                       "TriangleCollisionModel", "DefaultContactManager", "LocalMinDistance"}


def _added_objects(tree) -> set:
    return {node.args[0].value for node in ast.walk(tree)
            if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "addObject"
            and node.args and isinstance(node.args[0], ast.Constant)}


def test_sofa_scene_parses_and_uses_the_tutorial_components(tmp_path):
    scene = sofa.write_scene(spec.load(spec.resolve("grasp_cube")), tmp_path / "grasp.py")
    tree = ast.parse(scene.read_text())
    assert "createScene" in {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    assert TUTORIAL_COMPONENTS <= _added_objects(tree)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # meshio's STL binary probe
def test_sofa_meshes_load_and_close_the_cavity(tmp_path):
    meshio = pytest.importorskip("meshio")
    sc = spec.load(spec.resolve("fold_inflation"))
    sofa.write_scene(sc, tmp_path / "fold.py")
    finger = meshio.read(tmp_path / "fold_finger.vtk")
    tets = finger.cells_dict["tetra"]
    vectors = finger.points[tets[:, 1:]] - finger.points[tets[:, :1]]
    volume = np.sum(np.linalg.det(vectors)) / 6
    f = sc.finger
    nx, ny, nz = sofa.MESH
    hollow = (nx - 2) * (ny - 2) / (nx * ny * nz)  # the channel's share of the strip
    assert volume == pytest.approx(f.length * f.width * f.thickness * (1 - hollow), rel=1e-9)
    cavity = meshio.read(tmp_path / "fold_cavity.stl")
    tri = cavity.points[cavity.cells_dict["triangle"]]
    # a closed surface encloses its volume (divergence theorem); outward of the cavity it is positive
    enclosed = np.sum(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))) / 6
    assert enclosed == pytest.approx(f.length * f.width * f.thickness * hollow, rel=1e-6)
    meshio.read(tmp_path / "fold_surface.stl")


def _csv(tmp_path, body: str):
    path = tmp_path / "abaqus.csv"
    path.write_text(body)
    return path


def test_import_gives_a_runner_record_with_provenance(tmp_path):
    path = _csv(tmp_path, "# from Abaqus 2024\npressure_pa,tip_angle_deg,contact_force_n,centreline_x_m,centreline_z_m\n"
                          "20000,60.5,,,\n40000,109.0,0.2,0;0.05;0.1;0.12,0;-0.01;-0.04;-0.08\n")
    (record,) = importer.import_results(path, "abaqus", "grasp_cube", tmp_path)
    sc = spec.load(spec.resolve("grasp_cube"))
    assert record["backend"] == "external:abaqus" and record["status"] == "ok"
    assert record["spec_hash"] == sc.spec_hash and record["scenario"] == sc.id
    assert record["settings"]["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert record["series"]["tip_angle_deg"] == [60.5, 109.0]
    assert record["series"]["contact_force_n"] == [None, 0.2]
    assert record["series"]["t_s"][-1] == sc.simulation.duration
    assert record["shape"]["s_m"][1] == pytest.approx(np.hypot(0.05, 0.01))
    assert len(record["shape"]["curvature_1pm"]) == 2  # interior points, as the runner's profile
    assert record["notes"] and record["metrics"] == {}


def test_import_rejects_bad_files(tmp_path):
    with pytest.raises(importer.CsvFormatError, match="tip_angle_deg"):
        importer.import_results(_csv(tmp_path, "pressure_pa,contact_force_n\n1,2\n"), "sofa", "grasp_cube")
    with pytest.raises(importer.CsvFormatError, match="not a number"):
        importer.import_results(_csv(tmp_path, "pressure_pa,tip_angle_deg,contact_force_n\n1,x,\n"), "sofa", "grasp_cube")
    with pytest.raises(importer.CsvFormatError, match="tool"):
        importer.import_results(_csv(tmp_path, "pressure_pa,tip_angle_deg,contact_force_n\n1,2,\n"), "ansys", "grasp_cube")
