"""Result files of a run directory: results.json (versioned schema + manifest) and results.csv."""
from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

from trhbench import __version__
from trhbench.backends import registry
from trhbench.interop import ccx
from trhbench.metrics import METRIC_NAMES
from trhbench.metrics.registry import METRICS
from trhbench.spec import read_text_bounded

SCHEMA_VERSION = 1
# the harness's own; each backend's come from the registry (`registry.all_distributions`)
DISTRIBUTIONS = ("numpy", "scipy", "meshcat")


def _git(*args) -> str | None:
    """Output of a git command in trhbench's checkout; None when installed from a wheel or git is missing."""
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():  # an installed trhbench: site-packages may sit in another repo
        return None
    try:
        return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10,
                              check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()



def manifest(command: list[str] | None = None) -> dict:
    """Where the numbers came from: versions, machine, commit, date, command."""
    versions = {}
    for dist in dict.fromkeys(DISTRIBUTIONS + registry.all_distributions()):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    versions["calculix"] = ccx.version()
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "trhbench_version": __version__, "commit": _git("rev-parse", "HEAD"),
        "dirty": bool(status) if status is not None else None,
        "python": sys.version.split()[0], "platform": platform.platform(), "cpu": _cpu(),
        "cpu_count": os.cpu_count(), "date_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "command": " ".join(command or sys.argv), "versions": versions,
    }


def atomic_write(path: Path, text: str) -> None:
    """Write a file so that readers never see it half-written: a temporary file, synced, renamed over it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())  # the rename must not reach the disk before the data
        os.chmod(tmp, 0o644)  # mkstemp's 0600 would make published files private
        os.replace(tmp, path)
    except BaseException:  # an interrupt mid-write leaves the old file and no temporary one
        Path(tmp).unlink(missing_ok=True)
        raise


STATUSES = ("ok", "failed", "timeout", "unsupported", "skipped")
ID_PATTERN = r"[a-z][a-z0-9_]*-v\d+"  # as spec.TOP["id"]: ids become file names, so nothing else is read back
BACKEND_PATTERN = r"[A-Za-z0-9_][A-Za-z0-9_.:+-]{0,63}"
HASH_PATTERN = r"[0-9a-f]{16}"


def cache_root() -> Path:
    """Where trhbench keeps its caches (references, case costs): $TRHBENCH_CACHE, else ~/.cache/trhbench."""
    root = os.environ.get("TRHBENCH_CACHE") or Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "trhbench"
    return Path(root)


def new_record(scenario, backend: str, status: str, message: str = "", *, settings: dict, quick: bool = False,
               backend_version: str | None = None, notes: list | None = None, series: dict | None = None,
               shape: dict | None = None) -> dict:
    """A result record with every field of the format, metrics and frames empty until filled.

    scenario : the `spec.Scenario`, or the path of one that could not be read (then no spec hash).
    """
    if hasattr(scenario, "spec_hash"):
        ident = {"scenario": scenario.id, "spec_hash": scenario.spec_hash, "spec_source": scenario.source}
    else:
        ident = {"scenario": str(scenario), "spec_hash": None, "spec_source": str(scenario)}
    return {**ident, "backend": backend, "backend_version": backend_version, "settings": settings, "quick": quick,
            "status": status, "message": message, "notes": list(notes or []), "metrics": {},
            "series": series or {}, "shape": shape, "frames": None}


def reference_key(scenario_id: str, spec_hash: str) -> str:
    """Key of a reference in results.json: one per (id, spec_hash), e.g. `grasp_cube-v1@3f2a...`."""
    return f"{scenario_id}@{spec_hash}"


def reference(doc: dict, scenario_id: str, spec_hash: str | None = None) -> dict:
    """The reference of (id, spec_hash) in a results document ({} if none); without a hash, the id's only one.

    Files written before references were keyed by hash hold them by id alone: read as well.
    """
    refs = doc.get("references") or {}
    if spec_hash is not None and reference_key(scenario_id, spec_hash) in refs:
        return refs[reference_key(scenario_id, spec_hash)] or {}
    same = [v for k, v in refs.items() if k.split("@", 1)[0] == scenario_id and "@" in k]
    if spec_hash is None and len(same) == 1:
        return same[0] or {}
    return refs.get(scenario_id) or {}


def finite(value, where: str = "", found: list | None = None):
    """`value` with every NaN/inf float replaced by None (strict JSON); their paths appended to `found`."""
    if isinstance(value, float) and not math.isfinite(value):
        if found is not None:
            found.append(where or "value")
        return None
    if isinstance(value, dict):
        return {k: finite(v, f"{where}.{k}" if where else str(k), found) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v, f"{where}[{i}]", found) for i, v in enumerate(value)]
    return value


def dumps(value, indent=None) -> str:
    """Strict JSON (no NaN/Infinity: they become null)."""
    return json.dumps(finite(value), indent=indent, allow_nan=False)


def _strict_record(record: dict) -> dict:
    """A record in strict JSON; a non-finite number becomes null and a note says where."""
    found: list = []
    clean = finite(record, "", found)
    if found:
        shown = ", ".join(found[:5]) + (f" and {len(found) - 5} more" if len(found) > 5 else "")
        clean["notes"] = [*(clean.get("notes") or []), f"non-finite values written as null: {shown}"]
    return clean


def write(run_dir, records: list[dict], references: dict, command=None, extra_manifest=None,
          other_records=None, info: dict | None = None) -> Path:
    """Write DIR/results.json and DIR/results.csv (strict JSON); returns the JSON path.

    other_records : finished records of cases not in this run, kept on resume (written when any).
    info : the manifest, if taken already (`manifest(command)`: about a second the first time, which
        an interrupted run must not wait for)
    """
    run_dir = Path(run_dir)
    info = dict(info) if info is not None else manifest(command)
    info.update(extra_manifest or {})
    records = [_strict_record(r) for r in records]
    doc = {"schema_version": SCHEMA_VERSION, "manifest": info, "references": references, "records": records}
    if other_records:
        doc["other_records"] = [_strict_record(r) for r in other_records]
    atomic_write(run_dir / "results.json", dumps(doc, indent=1))
    atomic_write(run_dir / "results.csv", to_csv(records))
    return run_dir / "results.json"


def read(run_dir) -> dict:
    """Load DIR/results.json (or a results.json path), checking schema version, structure, ids and names.

    Raises ValueError (one line naming file and field) on anything a reader could trip on or be
    misled by: ids and backend names become file and scene names, so only safe ones are read back.
    """
    path = Path(run_dir)
    path = path / "results.json" if path.is_dir() else path
    try:
        doc = json.loads(read_text_bounded(path, MAX_RESULTS_BYTES), parse_constant=lambda name: None,
                         parse_float=_finite_float)
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not UTF-8 text") from None
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"{path}: not valid JSON: {str(exc)[:200]}") from None
    except MemoryError:
        raise ValueError(f"{path}: too large to read in the memory this process may use") from None
    problem = document_problem(doc)
    if problem:
        raise ValueError(f"{path}: {problem}")
    return doc


MAX_RESULTS_BYTES = 1 << 30  # a sweep of 10^4 cases with their frames is ~0.6 GB; past this, reading needs ~10 GB


def _finite_float(text: str) -> float | None:
    """A JSON number, None where it overflows a float (1e400): the writer writes non-finite values as null."""
    value = float(text)
    return value if math.isfinite(value) else None


def document_problem(doc) -> str | None:
    """What makes a results document unreadable (field and what was expected), or None."""
    if not isinstance(doc, dict):
        return f"expected a JSON object with schema_version, manifest, references, records; got {type(doc).__name__}"
    if doc.get("schema_version") != SCHEMA_VERSION:
        return f"schema_version {doc.get('schema_version')!r} is not {SCHEMA_VERSION}"
    for key, kind in (("manifest", dict), ("references", dict), ("records", list), ("other_records", list)):
        if key in doc and not isinstance(doc[key], kind):
            return f"{key}: expected a JSON {'object' if kind is dict else 'array'}"
    if "records" not in doc:
        return "records: missing"
    doc.setdefault("manifest", {}), doc.setdefault("references", {})
    for key, ref in doc["references"].items():
        problem = reference_problem(ref)
        if problem:
            return f"references[{key!r}]{problem}"
    for key in ("records", "other_records"):
        for i, record in enumerate(doc.get(key, [])):
            problem = record_problem(record)
            if problem:
                return f"{key}[{i}]{problem}"
    return None


def record_problem(record) -> str | None:
    """What is wrong with one record ('.field: expected ...'), or None."""
    import re

    if not isinstance(record, dict):
        return ": expected a JSON object"
    for key, pattern in (("scenario", ID_PATTERN), ("backend", BACKEND_PATTERN), ("spec_hash", HASH_PATTERN)):
        value = record.get(key)
        if not isinstance(value, str) or not re.fullmatch(pattern, value):
            return f".{key} = {value!r}: expected a string matching {pattern}" if key in record else f".{key}: missing"
    if record.get("status") not in STATUSES:
        return f".status = {record.get('status')!r}: expected one of {', '.join(STATUSES)}"
    for key, kind in (("metrics", dict), ("settings", dict), ("series", dict), ("notes", list)):
        if record.get(key) is not None and not isinstance(record[key], kind):
            return f".{key}: expected a JSON {'object' if kind is dict else 'array'}"
    return _content_problem(record)


def _number(value) -> bool:
    """A JSON number or null (what the writer writes for a value, finite or not)."""
    return value is None or (isinstance(value, (int, float)) and not isinstance(value, bool))


def _numbers(value, nested: bool = False) -> bool:
    """A list of numbers or nulls (`nested`: a list of such lists)."""
    return isinstance(value, list) and all(_numbers(v) if nested else _number(v) for v in value)


def _content_problem(record: dict) -> str | None:
    """What the writer could not have written in a record's message, metrics, notes, series, shape, frames."""
    for key in ("message", "backend_version"):
        if record.get(key) is not None and not isinstance(record[key], str):
            return f".{key} = {str(record[key])[:40]}: expected a string"
    for name, value in (record.get("metrics") or {}).items():
        problem = _metric_problem(name, value)
        if problem:
            return problem
    if not all(isinstance(n, str) for n in record.get("notes") or []):
        return ".notes: expected an array of strings"
    for name, value in (record.get("series") or {}).items():
        if not _numbers(value):
            return f".series.{name}: expected an array of numbers"
    return (_curve_problem(record.get("shape"), ".shape", ("x_m", "z_m")) or _frames_problem(record.get("frames"))
            or _grasp_problem(record))


def _grasp_problem(record: dict) -> str | None:
    """The fields of a record with [[fingers]] or [[bodies]]: `grasp` (each finger's final centreline
    and forces, each body's pose) and the fingers' and bodies' viewer frames."""
    grasp, frames = record.get("grasp"), record.get("frames") or {}
    if grasp is None:
        return None if "fingers" not in frames and "bodies" not in frames else ".frames: fingers or bodies without grasp"
    if not isinstance(grasp, dict) or not isinstance(grasp.get("fingers"), list) or not isinstance(grasp.get("bodies"), list):
        return ".grasp: expected a JSON object with fingers and bodies arrays"
    for i, f in enumerate(grasp["fingers"]):
        where = f".grasp.fingers[{i}]"
        if not isinstance(f, dict):
            return f"{where}: expected a JSON object"
        vectors = {k: f.get(k) for k in ("normal_force_n", "tangential_force_n") if f.get(k) is not None}
        problem = _curve_problem({k: f.get(k) for k in ("s_m", "x_m", "z_m") if k in f}, where, ("x_m", "z_m"))
        if problem or not _number(f.get("tip_angle_deg")) or not all(_numbers(v) for v in vectors.values()):
            return problem or f"{where}: expected tip_angle_deg a number and the forces arrays of numbers or null"
    for i, b in enumerate(grasp["bodies"]):
        if not isinstance(b, dict) or not _numbers(b.get("position_m")) or not _numbers(b.get("rotation")) \
                or not (b.get("velocity_m_s") is None or _numbers(b["velocity_m_s"])):
            return f".grasp.bodies[{i}]: expected position_m and rotation arrays of numbers, velocity_m_s one or null"
    return _grasp_frames_problem(frames, len(grasp["fingers"]), len(grasp["bodies"]))


def _grasp_frames_problem(frames: dict, fingers: int, bodies: int) -> str | None:
    """frames.fingers (per finger x_m, z_m per frame) and frames.bodies (per body position_m, rotation per frame)."""
    n = len(frames.get("t_s") or [])
    for key, count, fields in (("fingers", fingers, ("x_m", "z_m")), ("bodies", bodies, ("position_m", "rotation"))):
        views = frames.get(key)
        if views is None:
            continue
        if not isinstance(views, list) or len(views) != count:
            return f".frames.{key}: expected an array of {count} (one per entry of grasp.{key})"
        for i, view in enumerate(views):
            if not isinstance(view, dict) or not all(_numbers(view.get(k), True) and len(view[k]) == n for k in fields):
                return f".frames.{key}[{i}]: expected {' and '.join(fields)}, arrays of {n} arrays of numbers"
    return None


def _metric_problem(name: str, value) -> str | None:
    metric = METRICS.get(name)
    if metric is not None and metric.unit == "text":
        ok, expected = value is None or isinstance(value, str), "a string or null"
    elif metric is not None and metric.unit == "bool":
        ok, expected = value is None or isinstance(value, bool), "true, false or null"
    elif metric is not None:
        ok, expected = _number(value), "a number or null"
    else:  # a backend's extra metrics: counts, rates, words
        ok, expected = _number(value) or isinstance(value, (str, bool)), "a number, a string or null"
    return None if ok else f".metrics.{name}: expected {expected}"


def _curve_problem(shape, where: str, required: tuple) -> str | None:
    """A centreline {x_m, z_m, ...}: arrays of numbers, x_m and z_m of one length; None is allowed."""
    if shape is None:
        return None
    if not isinstance(shape, dict):
        return f"{where}: expected a JSON object with {', '.join(required)}, or null"
    for key in required:
        if key not in shape:
            return f"{where}.{key}: missing"
    for key, value in shape.items():
        if not _numbers(value):
            return f"{where}.{key}: expected an array of numbers"
    if len(shape["x_m"]) != len(shape["z_m"]):
        return f"{where}: x_m and z_m of different lengths"
    return None


def _frames_problem(frames) -> str | None:
    if frames is None:
        return None
    if not isinstance(frames, dict) or not all(k in frames for k in ("t_s", "x_m", "z_m")):
        return ".frames: expected a JSON object with t_s, x_m, z_m, or null"
    if not _numbers(frames["t_s"]) or not _numbers(frames["x_m"], True) or not _numbers(frames["z_m"], True):
        return ".frames: expected t_s an array of numbers and x_m, z_m arrays of arrays of numbers"
    if not len(frames["t_s"]) == len(frames["x_m"]) == len(frames["z_m"]):
        return ".frames: t_s, x_m and z_m of different lengths"
    if any(len(x) != len(z) for x, z in zip(frames["x_m"], frames["z_m"])):
        return ".frames: a frame's x_m and z_m of different lengths"
    return None


def reference_problem(ref) -> str | None:
    """What makes a reference dict unreadable ('.field: expected ...'), or None; a `problem` is allowed."""
    if ref is None:
        return None
    if not isinstance(ref, dict):
        return ": expected a JSON object"
    for key in ("tip_angle_deg", "contact_force_n", "contact_normal_force_n", "contact_tangential_force_n"):
        if not _number(ref.get(key)):
            return f".{key}: expected a number or null"
    for key in ("problem", "contact", "model"):
        if ref.get(key) is not None and not isinstance(ref[key], str):
            return f".{key}: expected a string"
    if ref.get("contact_normal") is not None and not _numbers(ref["contact_normal"]):
        return ".contact_normal: expected an array of numbers"
    problem = _curve_problem(ref.get("shape"), ".shape", ("x_m", "z_m"))
    return problem or _dynamic_problem(ref.get("dynamic"))


def _dynamic_problem(dyn) -> str | None:
    if dyn is None:
        return None
    if not isinstance(dyn, dict):
        return ".dynamic: expected a JSON object"
    if dyn.get("problem") is not None:
        return None if isinstance(dyn["problem"], str) else ".dynamic.problem: expected a string"
    if not _numbers(dyn.get("t_s")) or not _numbers(dyn.get("tip_angle_deg")) or len(dyn["t_s"]) != len(dyn["tip_angle_deg"]):
        return ".dynamic: expected t_s and tip_angle_deg, arrays of numbers of one length"
    if not _number(dyn.get("error_deg")):
        return ".dynamic.error_deg: expected a number or null"
    return None


def to_csv(records: list[dict]) -> str:
    """One flat row per record."""
    buf = io.StringIO()
    names = csv_metrics(records)
    cols = ["scenario", "spec_hash", "backend", "backend_version", "status", "message", *names, "settings"]
    writer = csv.writer(buf)
    writer.writerow(cols)
    for r in records:
        m = r.get("metrics") or {}
        writer.writerow([r["scenario"], r["spec_hash"], r["backend"], r.get("backend_version") or "",
                         r["status"], r.get("message", ""), *["" if m.get(k) is None else m[k] for k in names],
                         json.dumps(r.get("settings", {}), sort_keys=True)])
    return buf.getvalue()


def csv_metrics(records: list[dict]) -> list[str]:
    """The CSV's metric columns: every metric that applies to all scenarios, and a scoped one (the
    grasp metrics) only where some record carries it, so that other runs' CSVs keep their columns."""
    present = {name for r in records for name in (r.get("metrics") or {})}
    return [name for name in METRIC_NAMES if METRICS[name].applies is None or name in present]
