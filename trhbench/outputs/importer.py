"""Import results computed elsewhere (Abaqus, SOFA, SolidWorks, ...) as result records.

The CSV (documented in docs/external-results.md): one row per load point, columns
`pressure_pa, tip_angle_deg, contact_force_n` (required; contact_force_n, the magnitude of the
finger's net force on the obstacles [N] as in the runner's series, may be empty) and optional
`t_s` and `centreline_x_m`, `centreline_z_m` (each a `;`-separated list of points, last row used for
the shape). Records match the runner's format, with provenance in `settings` and `notes`.
"""
from __future__ import annotations

import csv
import hashlib
import io
import math
from pathlib import Path

import numpy as np

from trhbench import spec
from trhbench.run import results

TOOLS = ("abaqus", "sofa", "solidworks", "other")
REQUIRED = ("pressure_pa", "tip_angle_deg", "contact_force_n")
MAX_CSV_BYTES = 256 << 20  # (bytes) 10^6 load points with centrelines; past it a reader needs gigabytes
NOTE = ("imported: computed outside trhbench, not re-run; the harness scores it like any backend but "
        "cannot check its settings or convergence")


class CsvFormatError(ValueError):
    """The CSV does not follow docs/external-results.md; the message says where."""


def import_results(csv_path, tool: str, scenario_name: str, run_dir=None) -> list[dict]:
    """Records (one) for the external results in `csv_path` for scenario `scenario_name`.

    run_dir : where the lead's CLI stores the run (recorded as provenance only; nothing is written).
    Returns a list with one record dict: scenario, spec_hash, backend "external:<tool>",
    backend_version, settings (provenance), status "ok", message, metrics {}, series, shape, notes.
    """
    if tool not in TOOLS:
        raise CsvFormatError(f"tool = {tool!r}: expected one of {', '.join(TOOLS)}")
    path = Path(csv_path)
    try:
        data = spec.read_bounded(path, MAX_CSV_BYTES)
    except spec.InputError as exc:
        raise CsvFormatError(str(exc)) from None
    rows = _read_rows(path, data)
    scenario = spec.load(spec.resolve(scenario_name))
    series = _series(rows, scenario, path)
    digest = hashlib.sha256(data).hexdigest()
    settings = {"source_file": path.name, "sha256": digest, "tool": tool,
                "run_dir": str(run_dir) if run_dir is not None else None}
    return [results.new_record(scenario, f"external:{tool}", "ok", f"imported {len(rows)} rows from {path.name}",
                               settings=settings, backend_version=rows[0].get("tool_version") or "unknown",
                               notes=[NOTE], series=series, shape=_shape(rows[-1], path))]


def _read_rows(path: Path, data: bytes) -> list[dict]:
    try:
        lines = io.StringIO(data.decode("utf-8"), newline="")
        reader = csv.DictReader(line for line in lines if not line.lstrip().startswith("#"))
        missing = [c for c in REQUIRED if c not in (reader.fieldnames or [])]
        if missing:
            raise CsvFormatError(f"{path}: missing column(s) {', '.join(missing)}; expected {', '.join(REQUIRED)}")
        rows = list(reader)
    except UnicodeDecodeError as exc:
        raise CsvFormatError(f"{path}: not UTF-8 text (byte {exc.start}); save the CSV as UTF-8") from None
    except csv.Error as exc:
        raise CsvFormatError(f"{path}: not a readable CSV: {exc}") from None
    except MemoryError:
        raise CsvFormatError(f"{path}: too large to read in the memory this process may use") from None
    if not rows:
        raise CsvFormatError(f"{path}: no data rows")
    return rows


def _number(row: dict, key: str, path: Path, line: int, optional=False, ge: float | None = None):
    """A finite number (>= ge when given) from one cell; None for an empty optional cell."""
    text = (row.get(key) or "").strip()
    if not text and optional:
        return None
    try:
        value = float(text)
    except ValueError:
        raise CsvFormatError(f"{path}: row {line}: {key} = {text!r} is not a number") from None
    if not math.isfinite(value):
        raise CsvFormatError(f"{path}: row {line}: {key} = {text!r}: expected a finite number")
    if ge is not None and value < ge:
        raise CsvFormatError(f"{path}: row {line}: {key} = {text!r}: expected a number >= {ge:g}")
    return value


def _series(rows: list, scenario, path: Path) -> dict:
    """t_s, tip_angle_deg, pressure_pa, contact_force_n (|net force on the obstacles| [N], or None)."""
    n = len(rows)
    times = [_number(r, "t_s", path, i + 2, optional=True, ge=0.0) for i, r in enumerate(rows)]
    if any(t is None for t in times):
        # a static sweep without times: the rows are load points spread over the scenario's duration
        times = list(np.linspace(0.0, scenario.simulation.duration, n + 1)[1:]) if n > 1 else [scenario.simulation.duration]
    for i in range(1, n):
        if not times[i] > times[i - 1]:
            raise CsvFormatError(f"{path}: row {i + 2}: t_s = {times[i]:g}: times must increase (previous row {times[i - 1]:g})")
    force = [_number(r, "contact_force_n", path, i + 2, optional=True, ge=0.0) for i, r in enumerate(rows)]
    return {"t_s": [float(t) for t in times],
            "tip_angle_deg": [_number(r, "tip_angle_deg", path, i + 2) for i, r in enumerate(rows)],
            "pressure_pa": [_number(r, "pressure_pa", path, i + 2) for i, r in enumerate(rows)],
            "contact_force_n": force}


def _shape(row: dict, path: Path):
    """Final centreline from the last row's `centreline_x_m` / `centreline_z_m`, or None; the
    curvature profile is computed the way the runner computes it (metrics.core.curvature_profile)."""
    from trhbench.metrics.core import curvature_profile

    xs, zs = (row.get("centreline_x_m") or "").strip(), (row.get("centreline_z_m") or "").strip()
    if not xs or not zs:
        return None
    try:
        x, z = np.array([float(v) for v in xs.split(";")]), np.array([float(v) for v in zs.split(";")])
    except ValueError:
        raise CsvFormatError(f"{path}: centreline_x_m / centreline_z_m must be ';'-separated numbers") from None
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(z))):
        raise CsvFormatError(f"{path}: centreline_x_m / centreline_z_m: expected finite numbers")
    if len(x) != len(z) or len(x) < 3:
        raise CsvFormatError(f"{path}: centreline needs >= 3 points and as many x as z values")
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(z)))])  # inextensible: chord arclength
    s_kappa, kappa = curvature_profile(x, z)
    return {"s_m": s.tolist(), "x_m": x.tolist(), "z_m": z.tolist(),
            "curvature_s_m": s_kappa.tolist(), "curvature_1pm": kappa.tolist()}
