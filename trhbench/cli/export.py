"""`bench export SCENARIO --format abaqus|calculix|sofa --out FILE`: the scenario for the thesis's tools.

An existing FILE (and, for SOFA, its sibling mesh files) is only replaced with `--force`.
"""
from __future__ import annotations

import sys
from pathlib import Path

from trhbench import spec
from trhbench.run import simulate

SOFA_MESHES = (("finger", "vtk"), ("cavity", "stl"), ("surface", "stl"))  # as trhbench.interop.sofa.write_meshes names them


def add_parser(sub) -> None:
    p = sub.add_parser("export", help="write the scenario as an Abaqus/CalculiX deck or a SOFA scene")
    p.add_argument("scenario", metavar="NAME|FILE")
    p.add_argument("--format", choices=("abaqus", "calculix", "sofa"), default="abaqus")
    p.add_argument("--out", required=True, metavar="FILE", help="e.g. finger.inp or scene.py")
    p.add_argument("--force", action="store_true", help="replace existing files")


def targets(path: Path, fmt: str) -> list[Path]:
    """Every file the export writes: the deck or scene, and a SOFA scene's meshes beside it."""
    if fmt != "sofa":
        return [path]
    stem = path.with_suffix("")
    return [path, *(stem.parent / f"{stem.name}_{kind}.{ext}" for kind, ext in SOFA_MESHES)]


def check_out(path: Path, fmt: str, force: bool) -> None:
    """--out must name a file in an existing directory; existing files need --force (ValueError otherwise)."""
    if path.is_dir() or str(path).endswith(("/", "\\")):
        raise ValueError(f"--out {path}: is a directory; expected a file name, e.g. {path / 'finger.inp'}")
    if not path.parent.is_dir():
        raise ValueError(f"--out {path}: no directory {path.parent}")
    existing = [str(p) for p in targets(path, fmt) if p.exists() or p.is_symlink()]
    if existing and not force:
        raise ValueError(f"--out {path}: would overwrite {', '.join(existing)}; add --force to replace")
    bad = [str(p) for p in targets(path, fmt) if p.is_dir()]
    if bad:
        raise ValueError(f"--out {path}: {', '.join(bad)} is a directory")


def write(scenario: spec.Scenario, path: Path, fmt: str) -> tuple[Path, str]:
    """Write the export; returns the main file and a note on what it is."""
    if fmt == "sofa":
        from trhbench.interop import sofa

        return sofa.write_scene(scenario, path), "SofaPython3 + SoftRobots scene (not run here: no SOFA on this machine)"
    from trhbench.interop import abaqus

    note = f"{fmt} input deck (docs/backends/calculix.md lists where the dialects differ)"
    return abaqus.write_deck(scenario, path, dialect=fmt), note


def main(args) -> int:
    try:
        scenario = simulate.load(args.scenario)
        check_out(Path(args.out), args.format, args.force)
        path, note = write(scenario, Path(args.out), args.format)
    except (spec.SpecError, ValueError) as exc:
        print(str(exc), file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"--out {args.out}: cannot write: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}: {note}", file=sys.stderr)
    return 0
