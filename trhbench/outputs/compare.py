"""Compare two runs case by case (asv-compare style): old, new, ratio, and regressions.

Accuracy metrics regress when they grow past `threshold` (relative) and past a small absolute
floor (a 0.001 % error doubling is noise, not a regression); timings are compared only when
asked, since they vary between machines and runs.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

from trhbench.metrics.registry import METRICS, TIMING as TIMING_KIND, accuracy_metrics, magnitude
from trhbench.outputs.report import md_cell

# From the metric registry: every error metric, and the timings with a better direction
ACCURACY = {m.name: m for m in accuracy_metrics()}
TIMING = {m.name: m for m in METRICS.values() if m.kind == TIMING_KIND and m.better is not None}


@dataclass
class Row:
    case: str
    metric: str
    old: object
    new: object
    ratio: float | None
    regressed: bool


def _index(doc: dict) -> dict[tuple, list[dict]]:
    """Records by case key (scenario id, spec_hash, backend): the physics is part of what a case is."""
    out: dict = {}
    for r in doc["records"]:
        out.setdefault((r["scenario"], r.get("spec_hash"), r["backend"]), []).append(r)
    return out


def _settings_key(record: dict) -> str:
    return json.dumps(record.get("settings") or {}, sort_keys=True)


def _pairs(olds: list[dict], news: list[dict]) -> tuple[list[tuple], list[dict], list[dict]]:
    """Old/new records of one case key paired by equal settings (a lone leftover pair by position);
    returns the pairs and the unpaired old and new records."""
    news, pairs, left = list(news), [], []
    for old in olds:
        same = next((n for n in news if _settings_key(n) == _settings_key(old)), None)
        if same is None:
            left.append(old)
        else:
            news.remove(same)
            pairs.append((old, same))
    if len(left) == 1 and len(news) == 1:
        return pairs + [(left[0], news[0])], [], []
    return pairs, left, news


def _label(key: tuple, record: dict, several: bool) -> str:
    settings = ", ".join(f"{k}={v}" for k, v in sorted((record.get("settings") or {}).items()))
    return f"{key[0]} x {key[2]}" + (f" [{settings}]" if several else "")


def _compare_value(case, metric, old, new, threshold) -> Row:
    """A regression grows the value's badness (`registry.magnitude`) past `threshold` (relative) and
    past the metric's absolute floor."""
    if old is None or new is None:
        return Row(case, metric.name, old, new, None, old is not None and new is None)
    a, b = magnitude(metric, old), magnitude(metric, new)
    ratio = abs(new) / abs(old) if old else None
    regressed = b > a + abs(a) * threshold and b - a > metric.floor
    return Row(case, metric.name, old, new, ratio, regressed)


def compare(old_doc: dict, new_doc: dict, threshold: float = 0.05, timings: bool = False) -> list[Row]:
    """Rows for every case of both runs, matched by scenario id, spec_hash and backend.

    Missing cases and status changes from ok count as regressions; cases only in the new run are
    `added`; a case whose physics changed (same id and backend, another spec_hash) is a `spec_hash`
    row, not compared (see `physics_changes`).
    """
    old_index, new_index = _index(old_doc), _index(new_doc)
    metrics = {**ACCURACY, **(TIMING if timings else {})}
    rows, moved = [], _moved(old_index, new_index)
    for key, olds in old_index.items():
        pairs, gone, _ = _pairs(olds, new_index.get(key, []))
        several = len(olds) > 1
        for old, new in pairs:
            rows += _case_rows(_label(key, old, several), old, new, metrics, threshold)
        for old in gone:
            if key in moved:
                rows.append(Row(_label(key, old, several), "spec_hash", key[1], moved[key], None, False))
            else:
                rows.append(Row(_label(key, old, several), "status", old["status"], "missing", None, True))
    targets = {(k[0], h, k[2]) for k, h in moved.items()}  # new keys already shown as a physics change
    for key, news in new_index.items():
        _, _, added = _pairs(old_index.get(key, []), news)
        for new in added if key not in targets else []:
            rows.append(Row(_label(key, new, len(news) > 1), "status", "—", f"added ({new['status']})", None, False))
    return rows


def _moved(old_index: dict, new_index: dict) -> dict[tuple, str]:
    """Old case keys absent from the new run whose (id, backend) is there with another spec_hash: key -> new hash."""
    new_hashes: dict = {}
    for sid, h, backend in new_index:
        new_hashes.setdefault((sid, backend), []).append(h)
    out = {}
    for key in old_index:
        others = [h for h in new_hashes.get((key[0], key[2]), []) if h != key[1] and (key[0], h, key[2]) not in old_index]
        if key not in new_index and others:
            out[key] = others[0]
    return out


def _case_rows(case: str, old: dict, new: dict, metrics: dict, threshold: float) -> list[Row]:
    """Status, settings and metric rows of one matched case."""
    rows = []
    if old["status"] != new["status"]:
        rows.append(Row(case, "status", old["status"], new["status"], None, old["status"] == "ok"))
    if (old.get("settings") or {}) != (new.get("settings") or {}):
        rows.append(Row(case, "settings", old.get("settings"), new.get("settings"), None, False))
    for name, metric in metrics.items():
        o, n = (old.get("metrics") or {}).get(name), (new.get("metrics") or {}).get(name)
        if o is not None or n is not None:
            rows.append(_compare_value(case, metric, o, n, threshold))
    return rows


def physics_changes(rows: list[Row]) -> list[str]:
    """One warning line per case whose physics (spec_hash) differs between the runs."""
    return [f"warning: {r.case}: the physics changed (spec_hash {r.old} -> {r.new}); not compared"
            for r in rows if r.metric == "spec_hash"]


def _fmt(value) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def markdown(rows: list[Row]) -> str:
    """The comparison as a Markdown table, regressions flagged."""
    lines = ["| case | metric | old | new | ratio | |", "|---|---|---|---|---|---|"]
    for r in rows:
        ratio = "—" if r.ratio is None else f"{r.ratio:.3f}"
        cells = [md_cell(c) for c in (r.case, r.metric, _fmt(r.old), _fmt(r.new))]
        lines.append(f"| {' | '.join(cells)} | {ratio} | {'REGRESSED' if r.regressed else ''} |")
    return "\n".join(lines)
