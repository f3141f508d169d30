"""The wheel (what `pip install .` installs) holds every trhbench package and the scenario data.

scripts/check-wheel.sh (run by .ci/run) goes further: it installs the wheel into a fresh virtualenv
and runs `bench list` and one quick case there.
"""
from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

import trhbench

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
PACKAGE_DIR = PYPROJECT["tool"]["setuptools"]["package-dir"]


def _package_dirs() -> dict[str, Path]:
    """Every directory of Python files under the mapped roots, as dotted package name -> directory."""
    found = {}
    for package, rel in PACKAGE_DIR.items():
        base = ROOT / rel
        for path in [base, *base.rglob("*")]:
            if path.is_dir() and path.name != "__pycache__" and (path == base or any(path.glob("*.py"))):
                found[".".join([package, *path.relative_to(base).parts])] = path
    return found


def test_every_package_directory_is_a_listed_package():
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    for name, path in _package_dirs().items():
        assert (path / "__init__.py").is_file(), f"{path.relative_to(ROOT)} has Python files but no __init__.py"
        assert name in listed, f"{name} ({path.relative_to(ROOT)}) is missing from [tool.setuptools] packages"


def _source_copy(dest: Path) -> Path:
    """The checkout's tracked and untracked-not-ignored files in `dest`, so stale build/ output stays out."""
    listed = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT,
                            capture_output=True, text=True)
    if listed.returncode != 0:  # not a git checkout: everything but the usual build output
        shutil.copytree(ROOT, dest, ignore=shutil.ignore_patterns(".venv", "build", "runs", "*.egg-info", ".git"))
        return dest
    for rel in listed.stdout.splitlines():
        if (ROOT / rel).is_file():  # deleted but not yet committed files are listed too
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, dest / rel)
    return dest


def _offline_build_possible() -> bool:
    """True when this interpreter has a setuptools new enough for pyproject.toml (no download needed)."""
    if importlib.util.find_spec("setuptools") is None:
        return False
    from importlib.metadata import version

    return int(version("setuptools").split(".")[0]) >= 77


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> zipfile.ZipFile:
    tmp = tmp_path_factory.mktemp("wheel")
    src = _source_copy(tmp / "src")
    # with the test extra's setuptools the build needs no network; else pip fetches the pinned one
    isolation = ["--no-build-isolation"] if _offline_build_possible() else [
        "--build-constraint", str(ROOT / "constraints.txt")]
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--quiet", *isolation,
                    "-w", str(tmp / "dist")], check=True, cwd=tmp)
    (built,) = (tmp / "dist").glob("trhbench-*.whl")
    with zipfile.ZipFile(built) as zf:
        yield zf


def test_wheel_holds_every_module(wheel):
    names = set(wheel.namelist())
    for package, path in _package_dirs().items():
        for module in path.glob("*.py"):
            assert f"{package.replace('.', '/')}/{module.name}" in names, f"{module.relative_to(ROOT)} not in the wheel"


def test_wheel_holds_the_scenarios_and_their_schema(wheel):
    names = set(wheel.namelist())
    shipped = [p.name for p in (ROOT / "scenarios").glob("*.toml")] + ["SCHEMA.md"]
    assert shipped[:-1], "no scenarios in scenarios/"
    for name in shipped:
        assert f"trhbench/scenarios/{name}" in names, f"scenarios/{name} not in the wheel"


def test_wheel_declares_the_bench_command_and_an_spdx_license(wheel):
    info = next(n for n in wheel.namelist() if n.endswith(".dist-info/METADATA")).rsplit("/", 1)[0]
    assert "bench = trhbench.cli:main" in wheel.read(f"{info}/entry_points.txt").decode()
    metadata = wheel.read(f"{info}/METADATA").decode().splitlines()
    assert "License-Expression: MIT" in metadata
    assert f"Version: {trhbench.__version__}" in metadata, "the wheel's version is trhbench.__version__"
