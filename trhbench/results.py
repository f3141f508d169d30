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
from trhbench.metrics import METRIC_NAMES

SCHEMA_VERSION = 1
# the harness's own; each backend's come from the registry (`registry.all_distributions`)
DISTRIBUTIONS = ("numpy", "scipy", "meshcat")


def _git(*args) -> str | None:
    """Output of a git command in trhbench's checkout; None when installed from a wheel or git is missing."""
    root = Path(__file__).resolve().parent.parent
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


def _ccx_version() -> str | None:
    from shutil import which

    if which("ccx") is None:
        return None
    try:
        out = subprocess.run(["ccx", "-v"], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    line = out.strip().splitlines()[-1] if out.strip() else "unknown"
    return line.replace("This is Version", "").strip()


def manifest(command: list[str] | None = None) -> dict:
    """Where the numbers came from: versions, machine, commit, date, command."""
    versions = {}
    for dist in dict.fromkeys(DISTRIBUTIONS + registry.all_distributions()):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    versions["calculix"] = _ccx_version()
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
        doc = json.loads(path.read_text(encoding="utf-8"), parse_constant=lambda name: None)
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not UTF-8 text") from None
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"{path}: not valid JSON: {str(exc)[:200]}") from None
    problem = document_problem(doc)
    if problem:
        raise ValueError(f"{path}: {problem}")
    return doc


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
    return None


def to_csv(records: list[dict]) -> str:
    """One flat row per record."""
    buf = io.StringIO()
    cols = ["scenario", "spec_hash", "backend", "backend_version", "status", "message", *METRIC_NAMES, "settings"]
    writer = csv.writer(buf)
    writer.writerow(cols)
    for r in records:
        m = r.get("metrics") or {}
        writer.writerow([r["scenario"], r["spec_hash"], r["backend"], r.get("backend_version") or "",
                         r["status"], r.get("message", ""), *["" if m.get(k) is None else m[k] for k in METRIC_NAMES],
                         json.dumps(r.get("settings", {}), sort_keys=True)])
    return buf.getvalue()
