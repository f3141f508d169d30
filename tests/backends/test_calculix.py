"""CalculiX backend against independent values: the plate bounds of a solid with nu > 0, and the
exported decks. The arc (nu = 0), the propped cantilever and an unshipped spec are in
test_physics_contract.py."""
import dataclasses
import shutil
import tomllib

import numpy as np
import pytest

from helpers import observed
from trhbench import spec
from trhbench.interop import abaqus
from trhbench.run.simulate import simulate

pytestmark = pytest.mark.skipif(shutil.which("ccx") is None, reason="ccx (calculix-ccx) not installed")
COARSE = {"elements_length": 20, "elements_width": 2, "elements_thickness": 2, "solve_times": 1}


def _scenario(extra: str, nu: float = 0.0, moment: str = "15 mN*m", gravity: str = "[0, 0, 0]"):
    text = f"""id = "t-v1"
[finger]
poisson_ratio = {nu}
[actuator]
model = "constant_moment"
moment = "{moment}"
[environment]
gravity = {gravity}
[simulation]
duration = "1 s"
{extra}"""
    return spec.from_dict(tomllib.loads(text))


def _solve(sc, **settings):
    """The observation at the end of the scenario (one solve: ccx runs the whole load path)."""
    return observed(simulate(sc, "calculix", {**COARSE, **settings}, times=[sc.simulation.duration]).final)


def test_poisson_solid_lies_between_beam_and_plate_stiffness():
    sc = _scenario("", nu=0.45)
    theta = _solve(sc).tip_angle_rad
    beam = sc.finger.length * 0.015 / sc.finger.bending_stiffness
    assert beam * (1 - 0.45**2) < theta < beam  # plate stiffness EI / (1 - nu^2) is the stiff bound


def test_exported_deck_round_trips_through_meshio_and_runs_in_ccx(tmp_path):
    meshio = pytest.importorskip("meshio")
    import subprocess

    sc = _scenario("")
    for dialect in abaqus.DIALECTS:
        mesh = meshio.read(abaqus.write_deck(sc, tmp_path / f"{dialect}.inp", dialect=dialect,
                                             elements_length=10, elements_thickness=2, solve_times=1),
                           file_format="abaqus")
        assert mesh.cells[0].type == "hexahedron" and len(mesh.cells[0].data) == 10 * 2 * 2
        assert np.isclose(mesh.points[:, 0].max(), sc.finger.length)
        assert len(mesh.point_sets["BASE"]) == 3 * 3
    grasp = meshio.read(abaqus.write_deck(spec.load(spec.resolve("grasp_cube")), tmp_path / "grasp.inp",
                                          elements_length=10, elements_thickness=2), file_format="abaqus")
    finger, cube = (g := spec.load(spec.resolve("grasp_cube"))).finger, g.obstacles[0]
    spacing = (finger.length / 10, finger.width / 2, finger.length / 10)  # the finger's element sides
    cells = [int(np.ceil(size / d)) for size, d in zip(cube.size, spacing)]
    # finger; cube: its grid and one hull element on its corners (the tip's master); cap
    assert [len(block.data) for block in grasp.cells] == [10 * 2 * 2, np.prod(cells) + 1, 2 * 16]
    cube_points = grasp.points[np.unique(grasp.cells[1].data)]
    assert np.allclose(cube_points.max(axis=0) - cube_points.min(axis=0), cube.size)  # the grid spans the box
    hull = grasp.points[grasp.cells[1].data[-1]]
    assert np.allclose(hull.max(axis=0) - hull.min(axis=0), cube.size)  # and so does its hull
    assert np.allclose(grasp.points[grasp.cells[1].data[0]].min(axis=0), [0.025, -0.02, -0.11])
    square = dataclasses.replace(grasp_sc := spec.load(spec.resolve("grasp_cube")),
                                 finger=dataclasses.replace(grasp_sc.finger, tip="square"))
    assert len(meshio.read(abaqus.write_deck(square, tmp_path / "square.inp", elements_length=10, elements_thickness=2),
                           file_format="abaqus").point_sets["TIP"]) == 3 * 3  # the tip face's nodes only
    rounded = meshio.read(abaqus.write_deck(grasp_sc, tmp_path / "round.inp",
                                            elements_length=10, elements_thickness=2),
                          file_format="abaqus")
    cap = (rounded.points[rounded.point_sets["TIP"]] - [sc.finger.length, 0, 0])[9:].reshape(3, 18, 3)
    r = sc.finger.thickness / 2
    assert np.allclose(np.hypot(cap[:, 0, 0], cap[:, 0, 2]), 0) and np.allclose(np.hypot(cap[:, 1:, 0], cap[:, 1:, 2]), r)
    wedges = rounded.cells[-1]
    assert wedges.type == "wedge" and len(wedges.data) == 2 * abaqus.CAP_SEGMENTS  # 2 y intervals x 16 arc segments
    p = rounded.points[wedges.data]  # each wedge: 3 tets (0 1 2 3), (1 2 3 4), (2 3 4 5) with positive volume
    tet = lambda a, b, c, d: np.einsum("ij,ij->i", np.cross(p[:, b] - p[:, a], p[:, c] - p[:, a]), p[:, d] - p[:, a]) / 6
    volumes = [tet(0, 1, 2, 3), tet(1, 2, 3, 4), tet(2, 3, 4, 5)]
    assert all(np.all(v > 0) for v in volumes)
    polygon = abaqus.CAP_SEGMENTS / 2 * r**2 * np.sin(np.pi / abaqus.CAP_SEGMENTS)  # the 16-gon half-disc's area
    assert np.sum(volumes) == pytest.approx(polygon * sc.finger.width, rel=1e-9)
    run = subprocess.run(["ccx", "-i", "calculix"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert "ERROR" not in run.stdout and "displacements" in (tmp_path / "calculix.dat").read_text()


@pytest.mark.slow
def test_the_frictional_reference_holds_against_calculix_at_nu_0():
    # the independent check of issue 29, coarse: CalculiX's rounded cap rolls and slides under
    # surface-to-surface Coulomb friction; at nu = 0 its bending stiffness is the beam's EI. The
    # published refinement (results/calculix_friction.md) moves F by 0.15 % from this mesh
    from trhbench import reference

    sc = spec.load("grasp_cube_friction")
    sc = dataclasses.replace(sc, finger=dataclasses.replace(sc.finger, poisson_ratio=0.0))
    ref = reference.static(sc)
    final = simulate(sc, "calculix", {"elements_length": 20, "elements_width": 2, "elements_thickness": 2}).final
    f, n = np.asarray(final["contact_force_n"]), np.asarray(ref["contact_normal"])
    t = np.array([n[2], 0.0, -n[0]])
    assert f @ n == pytest.approx(ref["contact_normal_force_n"], rel=0.02)
    assert f @ t == pytest.approx(ref["contact_tangential_force_n"], rel=0.02)


def _tip_loaded(arclength: float, kind: str = "dead") -> spec.Scenario:
    """The 100 x 20 x 6 mm finger at nu = 0 (the beam), no actuator, under P = 3 EI / L^2 along -z at
    `arclength`, ramped over 0.5 s: Mattiasson's cantilever where the load is at the tip."""
    finger = {"length": 0.1, "width": 0.02, "thickness": 0.006, "youngs_modulus": 3e6, "poisson_ratio": 0.0}
    ei = 3e6 * 0.02 * 0.006**3 / 12
    return spec.from_dict({
        "id": "loaded-v1", "finger": finger, "actuator": {"model": "constant_moment", "moment": 0.0},
        "environment": {"gravity": [0, 0, 0]}, "simulation": {"duration": 1.0, "output_interval": 0.5},
        "loads": [{"arclength": arclength, "force": {"times": [0, 0.5], "values": [0, 3 * ei / 0.1**2]},
                   "direction": [0, 0, -1], "kind": kind}]})


@pytest.mark.parametrize("arclength", [0.1, 0.07, 0.0725])  # at the tip, on a section, between two
def test_dead_point_loads_meet_the_elastica(arclength):
    """Measured on 20x2x2: +0.08 % (tip, 56.5 deg), +0.11 % and +0.21 % (between sections, linear shares)."""
    from trhbench import reference

    sc = _tip_loaded(arclength)
    tip = np.degrees(_solve(sc, solve_times=2).tip_angle_rad)
    assert tip == pytest.approx(reference.static(sc)["tip_angle_deg"], rel=4e-3)


def test_a_follower_point_load_is_unsupported():
    from trhbench.backends.base import Unsupported

    with pytest.raises(Unsupported, match="follower"):
        _solve(_tip_loaded(0.1, kind="follower"))
