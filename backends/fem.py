"""What the meshed solid backends share (drake_fem, genesis_fem, pybullet_fem, calculix): the
settings of the finger's hexahedral grid (trhbench.physics.mesh) and reading them back as a shape."""
from __future__ import annotations

from trhbench.spec.fields import Integer

SHAPE_KEYS = ("elements_length", "elements_width", "elements_thickness")


def mesh_settings(length: int, thickness: int, width: int = 1, *, length_note: str = "",
                  thickness_note: str = "", least_length: int = 1) -> dict:
    """The three grid settings with their defaults; a note adds what the count costs in that engine."""
    return {
        "elements_length": Integer(length, "hexahedra along the length" + (f"; {length_note}" if length_note else ""),
                                   ge=least_length, le=500),
        "elements_width": Integer(width, "hexahedra across the width", ge=1, le=20),
        "elements_thickness": Integer(thickness, "hexahedra through the thickness"
                                      + (f"; {thickness_note}" if thickness_note else ""), ge=1, le=40),
    }


def mesh_shape(settings: dict) -> tuple[int, int, int]:
    """(nx, ny, nz): hexahedra along the length, width and thickness."""
    return tuple(settings[key] for key in SHAPE_KEYS)
