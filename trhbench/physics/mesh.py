"""The one tetrahedral mesh of the finger that every FEM engine loads (pybullet_fem, drake_fem, the
CalculiX C3D4 run of benchmarks/same_mesh.py).

A structured grid of nx x ny x nz hexahedra over the strip, each cut into 6 tetrahedra around its
main diagonal (Kuhn): conforming across neighbours, no mesher needed, and the same nodes and
elements for every engine at a given resolution, so that differences between engines on it are the
engines' and not the mesher's. Written as legacy ASCII VTK (cell type 10), which both PyBullet's
loadSoftBody and Drake's VTK reader read.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np


def strip_tet_mesh(length: float, width: float, thickness: float, nx: int, ny: int, nz: int):
    """Structured tetrahedral mesh of the strip [0, L] x [-b/2, b/2] x [-h/2, h/2] [m].

    Each of the nx * ny * nz hexahedra is cut into 6 tetrahedra around its main diagonal, which is
    conforming across neighbours. Returns points (n, 3) [m] and positively oriented tets (6 nx ny nz, 4);
    node (i, j, k) of the grid is point (i * (ny + 1) + j) * (nz + 1) + k.
    """
    axes = (np.linspace(0, length, nx + 1), np.linspace(-width / 2, width / 2, ny + 1),
            np.linspace(-thickness / 2, thickness / 2, nz + 1))
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    ids = np.arange(points.shape[0]).reshape(nx + 1, ny + 1, nz + 1)
    corner = np.stack([ids[a:a + nx, b:b + ny, c:c + nz].ravel()
                       for a in (0, 1) for b in (0, 1) for c in (0, 1)], axis=1)  # corner[4a + 2b + c]
    paths = ((4, 6), (4, 5), (2, 6), (2, 3), (1, 5), (1, 3))  # monotone paths from corner 0 to corner 7
    tets = np.concatenate([corner[:, [0, i, j, 7]] for i, j in paths])
    p = points[tets]
    flip = np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0]) < 0
    tets[flip] = tets[flip][:, [0, 2, 1, 3]]
    return points, tets


def stations(length: float, nx: int, ny: int, nz: int) -> tuple[np.ndarray, np.ndarray]:
    """The mesh's cross-sections at its node planes x = const: their rest arclength s [m], shape
    (nx + 1,), and the indices of their nodes, shape (nx + 1, (ny + 1) (nz + 1))."""
    return np.linspace(0, length, nx + 1), np.arange((nx + 1) * (ny + 1) * (nz + 1)).reshape(nx + 1, -1)


def write_vtk(path, points: np.ndarray, tets: np.ndarray) -> None:
    """Legacy ASCII VTK unstructured grid of tetrahedra (cell type 10), as loadSoftBody and Drake read it."""
    lines = ["# vtk DataFile Version 2.0", "trhbench finger", "ASCII", "DATASET UNSTRUCTURED_GRID",
             f"POINTS {len(points)} double"]
    lines += [f"{x:.12g} {y:.12g} {z:.12g}" for x, y, z in points]
    lines.append(f"CELLS {len(tets)} {5 * len(tets)}")
    lines += ["4 " + " ".join(map(str, t)) for t in tets]
    lines.append(f"CELL_TYPES {len(tets)}")
    lines += ["10"] * len(tets)
    with open(path, "w", encoding="ascii") as f:
        f.write("\n".join(lines) + "\n")


def finger_vtk(finger, shape: tuple[int, int, int], folder: str | None = None):
    """The finger's mesh at `shape` = (nx, ny, nz) hexahedra, written once per resolution and size.

    Returns (path, points (n, 3) [m], tets (m, 4)); the file lives in `folder` (default: a
    trhbench folder under the system temp dir), named by the dimensions [m] and the shape.
    """
    dims = (finger.length, finger.width, finger.thickness)
    points, tets = strip_tet_mesh(*dims, *shape)
    folder = Path(folder or os.path.join(tempfile.gettempdir(), "trhbench_meshes"))
    folder.mkdir(parents=True, exist_ok=True)
    name = "finger_" + "_".join(f"{d:.6g}" for d in dims) + "_" + "x".join(map(str, shape)) + ".vtk"
    path = folder / name
    if not path.exists():  # written once; a partial file from a crash is replaced atomically below
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        write_vtk(str(tmp), points, tets)
        os.replace(tmp, path)
    return str(path), points, tets
