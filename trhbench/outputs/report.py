"""Markdown comparison tables of a run: one table per scenario."""
from __future__ import annotations

import html

from trhbench.metrics.registry import METRIC_NAMES, cell, table_metrics


def md_cell(text) -> str:
    """Text for a Markdown table cell: HTML escaped (a message may hold `<script>`), no `|`, one line."""
    return html.escape(str(text), quote=False).replace("|", "/").replace("\r", " ").replace("\n", " ")


def _extras(record: dict) -> str:
    """Backend-specific metrics beyond the common ones (e.g. particles, particle_steps_per_s)."""
    extra = {k: v for k, v in (record.get("metrics") or {}).items() if k not in METRIC_NAMES and v is not None}
    return ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in sorted(extra.items())) or "—"


def _settings(record: dict) -> str:
    text = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in sorted(record.get("settings", {}).items()))
    return text or "—"


def _status(record: dict) -> str:
    if record["status"] == "ok":
        return "ok"
    return f"{record['status']}: {md_cell(record.get('message', '')[:160])}"


def spread(records: list[dict]) -> str:
    """For an unreferenced scenario: the range of final tip angles and forces across the engines."""
    ok = [r for r in records if r["status"] == "ok"]
    parts = []
    for key, unit in (("tip_angle_deg", "deg"), ("contact_force_n", "N")):
        values = [r["metrics"][key] for r in ok if r["metrics"].get(key) is not None]
        if len(values) > 1:
            lo, hi = min(values), max(values)
            parts.append(f"{key} {lo:.4g}–{hi:.4g} {unit} (spread {hi - lo:.3g} {unit} over {len(values)} engines)")
    text = "; ".join(parts) if parts else "fewer than two engines answered"
    return f"Unscored: the spread across engines is all there is to judge by: {text}."


def table_columns(records: list[dict]) -> list:
    """The metrics shown for one scenario's records: the registry's table metrics that apply to every
    scenario; where the records carry scoped ones (a grasp of free bodies), those too, and of the
    others only the columns some record fills (the single finger's obstacle and shape columns would
    be dashes throughout)."""
    carried = {name for r in records for name in (r.get("metrics") or {})}
    scoped = [m for m in table_metrics() if m.applies is not None and m.name in carried]
    if not scoped:
        return [m for m in table_metrics() if m.applies is None]
    filled = {name for r in records for name, v in (r.get("metrics") or {}).items() if v is not None}
    return [m for m in table_metrics() if m in scoped or (m.applies is None and m.name in filled)]


def scenario_table(records: list[dict]) -> str:
    """Markdown table of one scenario's records."""
    columns = table_columns(records)
    head = ["backend", "status", *[m.label for m in columns], "extra", "settings"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in records:
        cells = [r["backend"], _status(r), *[md_cell(cell(r, m.name)) for m in columns], md_cell(_extras(r)),
                 md_cell(_settings(r))]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def partial_note(doc: dict) -> list[str]:
    """Lines saying the run is partial (interrupted, `complete: false`) and how to finish it; [] if complete."""
    info = doc.get("manifest") or {}
    lines = []
    if info.get("complete") is False:
        lines += [f"**Partial run**: {info.get('cases_done', len(doc['records']))} of {info.get('cases_total', '?')} "
                  "cases finished (interrupted); `bench run --resume DIR` runs the rest.", ""]
    if doc.get("other_records"):
        lines += [f"{len(doc['other_records'])} finished record(s) of cases not in the last invocation are kept "
                  "in results.json (`other_records`), not shown here.", ""]
    return lines


def concurrency_note(info: dict) -> str:
    """' N cases ran at a time ...' when the run's timings include its workers' contention, else ''."""
    workers = info.get("workers")
    if not isinstance(workers, int) or workers < 2:
        return ""
    return (f" {workers} cases ran at a time on {info.get('cpu_count')} cores: each wall time and RTF includes "
            "their contention (`--workers 1` for clean timings).")


def markdown(doc: dict, notes=()) -> str:
    """The whole report: manifest summary, then a table per scenario; `notes` (plots left out, ...) last."""
    from trhbench.outputs import plots

    info = doc["manifest"]
    out = ["# trhbench comparison", "", *partial_note(doc),
           f"- command: `{info.get('command')}`",
           f"- commit: `{info.get('commit')}`{' (dirty)' if info.get('dirty') else ''}, date {info.get('date_utc')}",
           f"- machine: {info.get('cpu')} ({info.get('cpu_count')} cores), {info.get('platform')}, Python {info.get('python')}",
           "- versions: " + ", ".join(f"{k} {v}" for k, v in info.get("versions", {}).items() if v), "",
           "Final-state errors are against the planar elastica at the final load, trajectory errors (traj, "
           "max dev, peak) against the dynamic reference (see docs/metrics.md). "
           "RTF = simulated time / stepping wall time; setup (model build, JIT, meshing) is apart."
           + concurrency_note(info), ""]
    for scenario in plots.scenario_order(doc):
        records, ref = plots.records_of(doc, scenario), plots.reference_of(doc, scenario)
        out += [f"## {scenario}", ""]
        if ref.get("problem"):
            out += [f"No reference: {ref['problem']}", "", spread(records), ""]
        elif ref.get("contact") not in (None, "none"):
            out += [f"Reference contact: {ref['contact']}.", ""]
        out += [scenario_table(records), ""]
    if notes:
        out += ["## Notes", "", *[f"- {md_cell(n)}" for n in notes], ""]
    return "\n".join(out)

