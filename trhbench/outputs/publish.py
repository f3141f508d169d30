"""Publish a run into results/: per-scenario tables, a summary, plots, the run's data and manifest,
an offline HTML page, and the summary embedded in the README between markers."""
from __future__ import annotations

import base64
import html
import json
import re
import shutil
from pathlib import Path

from trhbench.metrics import registry
from trhbench.outputs import report
from trhbench.run import results
from trhbench.run.results import atomic_write

README_START, README_END = "<!-- results:start -->", "<!-- results:end -->"


def _name(scenario_id: str) -> str:
    return scenario_id.rsplit("-v", 1)[0]


def _by_scenario(doc: dict) -> dict[str, list]:
    out: dict[str, list] = {}
    for r in doc["records"]:
        out.setdefault(r["scenario"], []).append(r)
    return out


def _err(record: dict | None, key: str, fmt: str = "{:+.2f}") -> str:
    if record is None:
        return "—"
    if record["status"] != "ok":
        return record["status"]
    value = record["metrics"].get(key)
    if value is None:
        return registry.cell(record, key)  # "not reported" where the engine had no force to give
    return fmt.format(value)


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]


def _backend_rows(doc: dict) -> list[tuple[str, dict]]:
    """(backend, {scenario id: its record or None}) in run order."""
    groups = _by_scenario(doc)
    backends = list(dict.fromkeys(r["backend"] for r in doc["records"]))
    return [(b, {s: next((r for r in rs if r["backend"] == b), None) for s, rs in groups.items()}) for b in backends]


def _extreme(rows: dict, key: str, pick) -> str:
    values = [r["metrics"][key] for r in rows.values() if r and r["status"] == "ok" and r["metrics"].get(key)]
    return f"{pick(values):.3g}" if values else "—"


def summary_table(doc: dict) -> str:
    """Two tables, backends as rows. Rest state: final tip-angle error per scenario and contact-force
    error where there is contact. Motion: trajectory RMS error and first-peak error per scenario with a
    dynamic reference, and the slowest real-time factor (and the lowest engine share, where measured)."""
    groups = _by_scenario(doc)
    ref = {s: results.reference(doc, s, rs[0].get("spec_hash")) for s, rs in groups.items()}
    contact = [s for s in groups if ref[s].get("contact") not in (None, "none")]
    moving = [s for s in groups if (ref[s].get("dynamic") or {}).get("t_s")]
    peaks = [s for s in moving if any(r["metrics"].get("peak_error_deg") is not None for r in groups[s] if r["metrics"])]
    rest_head = ["backend"] + [f"{_name(s)} tip err [%]" for s in groups] + [f"{_name(s)} force err [%]" for s in contact]
    shares = any(r["metrics"].get("engine_share") is not None for r in doc["records"] if r.get("metrics"))
    motion_head = (["backend"] + [f"{_name(s)} traj RMS err [%]" for s in moving]
                   + [f"{_name(s)} peak err [deg]" for s in peaks] + ["slowest RTF"] + (["lowest engine share"] if shares else []))
    rest, motion = [], []
    for b, rows in _backend_rows(doc):
        rest.append([b] + [_err(rows[s], "tip_angle_error_pct") for s in groups]
                    + [_err(rows[s], "contact_force_error_pct") for s in contact])
        motion.append([b] + [_err(rows[s], "traj_rms_error_pct", "{:.2f}") for s in moving]
                      + [_err(rows[s], "peak_error_deg") for s in peaks] + [_extreme(rows, "realtime_factor", min)]
                      + ([_extreme(rows, "engine_share", min)] if shares else []))
    return "\n".join(["**Rest state** (against the static reference)", "", *_table(rest_head, rest), "",
                      "**Motion** (against the dynamic reference)", "", *_table(motion_head, motion)])


def _commit(info: dict) -> str:
    """The commit line; an installed trhbench (no git checkout) has none."""
    if not info.get("commit"):
        return "no git commit (trhbench installed from a package)"
    return f"commit `{info['commit']}`{' (with uncommitted changes)' if info.get('dirty') else ''}"


def _manifest_lines(doc: dict) -> list[str]:
    info = doc["manifest"]
    versions = ", ".join(f"{k} {v}" for k, v in info.get("versions", {}).items() if v)
    return [f"- produced by: `{info.get('command')}`",
            f"- {_commit(info)}, {info.get('date_utc')}",
            f"- machine: {info.get('cpu')}, {info.get('cpu_count')} cores, Python {info.get('python')}"
            + report.concurrency_note(info),
            f"- versions: {versions}"]


LISTING = ".published.json"  # the files a publish wrote into its directory: the only ones it replaces or removes
FIXED = ("README.md", "summary.md", "manifest.json", "results.json", "results.csv", "index.html")
# what a run directory holds besides the names above: another run's data is never published over
RUN_MARKERS = ("report.md", "records.partial.jsonl", "sweep.json", "sweep_plan.json", "validation.json")


class PublishError(ValueError):
    """A directory that cannot be published into as asked (exit status 2)."""


def planned_files(doc: dict, run_dir: Path, pages=()) -> list[str]:
    """The files (paths relative to the target) publishing `doc` from run_dir writes; `pages`: extra names."""
    plots = sorted(p.name for p in (Path(run_dir) / "plots").glob("*.png")) if (Path(run_dir) / "plots").is_dir() else []
    return [f"{_name(s)}.md" for s in _by_scenario(doc)] + list(FIXED) + [f"plots/{n}" for n in plots] + list(pages)


def own_files(out_dir: Path) -> set[str]:
    """The files an earlier publish wrote into out_dir: its listing; for a directory published before
    listings existed, the fixed names and what its README.md and index.html link."""
    import re

    out_dir = Path(out_dir)
    try:
        listed = json.loads((out_dir / LISTING).read_text(encoding="utf-8")).get("files", [])
        return {f for f in listed if isinstance(f, str)}
    except (OSError, ValueError, AttributeError):
        pass
    try:
        readme = (out_dir / "README.md").read_text(encoding="utf-8")
        page = (out_dir / "index.html").read_text(encoding="utf-8") if (out_dir / "index.html").exists() else ""
    except (OSError, UnicodeDecodeError):
        return set()
    if not readme.startswith("# Published comparison"):
        return set()
    linked = re.findall(r"\]\(((?:plots/)?[\w.-]+\.(?:md|png))\)", readme) + re.findall(r"href='(viewer_[\w.-]+\.html)'", page)
    return {*FIXED[:-2], "index.html", *linked}


def check_target(run_dir: Path, out_dir: Path, planned: list[str], force: bool = False) -> None:
    """PublishError unless out_dir may receive the planned files: not the run directory itself, and
    (unless `force`) holding none of them, nor another run, that an earlier publish did not write."""
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise PublishError(f"--publish {out_dir}: exists and is not a directory")
    if out_dir.resolve() == run_dir.resolve():
        raise PublishError(f"--publish {out_dir}: is the run directory itself; publish into another directory")
    own = own_files(out_dir)
    foreign = [n for n in [*planned, *RUN_MARKERS] if (out_dir / n).exists() and n not in own]
    if foreign and not force:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise PublishError(f"--publish {out_dir}: holds files that no publish wrote ({shown}); publish into another "
                           "directory, or add --force to replace those (other files are never touched)")


def publish(doc: dict, run_dir: Path, out_dir: Path, readme: Path | None = None, pages: dict | None = None,
            force: bool = False) -> list[Path]:
    """Write the published comparison of `doc` (from `run_dir`) into `out_dir`; returns the files.

    pages : more files to publish, name -> text (the viewer pages). Refused as `check_target` says;
    removes only files an earlier publish wrote (`own_files`) that this one does not write again.
    """
    pages = pages or {}
    planned = planned_files(doc, run_dir, pages)
    check_target(run_dir, out_dir, planned, force)
    out_dir.mkdir(parents=True, exist_ok=True)
    old = own_files(out_dir)
    _write_listing(out_dir, old | set(planned))  # first: an interrupted publish still knows what it wrote
    written = []
    summary = summary_table(doc)
    for scenario, records in _by_scenario(doc).items():
        path = out_dir / f"{_name(scenario)}.md"
        atomic_write(path, f"# {scenario}\n\n{report.scenario_table(records)}\n")
        written.append(path)
    plots = _copy_plots(run_dir, out_dir)
    for name, text in pages.items():
        atomic_write(out_dir / name, text)
    index = ["# Published comparison", "", *_manifest_lines(doc), "",
             "Errors in percent against the analytic reference (planar elastica at the final load); "
             "RTF = simulated / wall time of stepping, on the machine above. Regenerate with `make bench` "
             "then `.venv/bin/bench report runs/latest --publish`.", "",
             "How to read it: `analytic` is the reference itself (it checks the pipeline, not physics); "
             "`lagrangian` is the seed's own constant-curvature dynamic model, scored like an engine. "
             "Each row's settings, notes and modelling choices are in the scenario tables and in "
             "`results.json`; each backend's convergence and speed studies are in `docs/backends/`.",
             "", "## Summary", "", summary, "",
             "## Scenarios", ""]
    index += [f"- [{_name(s)}]({_name(s)}.md)" for s in _by_scenario(doc)]
    index += ["", "## Plots", ""] + [f"![{p.stem}](plots/{p.name})" for p in plots]
    atomic_write(out_dir / "README.md", "\n".join(index) + "\n")
    atomic_write(out_dir / "summary.md", summary + "\n")
    atomic_write(out_dir / "manifest.json", results.dumps(doc["manifest"], indent=1) + "\n")
    atomic_write(out_dir / "results.json", results.dumps(doc))
    atomic_write(out_dir / "results.csv", results.to_csv(doc["records"]))
    atomic_write(out_dir / "index.html", html_page(doc, plots, out_dir, list(pages)))
    written += [out_dir / n for n in FIXED] + [out_dir / n for n in pages]
    for stale in sorted(old - set(planned)):  # an earlier publish's plot or page that this one has not
        if (out_dir / stale).is_file():
            (out_dir / stale).unlink()
    _write_listing(out_dir, set(planned))
    if readme is not None and readme.exists():
        embed_in_readme(readme, summary, doc)
    return written + plots


def _write_listing(out_dir: Path, files: set[str]) -> None:
    atomic_write(out_dir / LISTING, json.dumps({"files": sorted(files)}, indent=1) + "\n")


def _copy_plots(run_dir: Path, out_dir: Path) -> list[Path]:
    """The run's PNGs copied into out_dir/plots (nothing else there is touched)."""
    source = run_dir / "plots"
    if not source.is_dir():
        return []
    target = out_dir / "plots"
    target.mkdir(exist_ok=True)
    copied = []
    for png in sorted(source.glob("*.png")):
        shutil.copyfile(png, target / png.name)
        copied.append(target / png.name)
    return copied


def embed_in_readme(readme: Path, summary: str, doc: dict) -> None:
    """Replace the README's section between the results markers with the summary table."""
    text = readme.read_text(encoding="utf-8")
    if README_START not in text or README_END not in text:
        return
    head, rest = text.split(README_START, 1)
    tail = rest.split(README_END, 1)[1]
    body = "\n".join(["", *_manifest_lines(doc), "", summary, ""])
    atomic_write(readme, head + README_START + body + README_END + tail)


PLOT_KINDS = ("shape", "tip_angle", "contact_force", "trajectory_error")  # a scenario's own plots, in page order
_SEPARATOR = re.compile(r"^\|[\s:|-]+\|$")


def _cells(line: str) -> list[str]:
    # the Markdown cells are HTML-escaped already (`report.md_cell`): unescaped once, escaped once
    return [html.escape(html.unescape(c.strip())) for c in line.strip().strip("|").split(" | ")]


def markdown_html(text: str) -> str:
    """The Markdown that report and summary_table write, as HTML: each block of table lines a
    <table> (its first line the header, its |---| separator dropped), every other block a
    paragraph (**bold** kept)."""
    out = []
    for block in re.split(r"\n\s*\n", text.strip()):
        lines = [line for line in block.splitlines() if line.strip()]
        if lines and all(line.lstrip().startswith("|") for line in lines):
            body = [line for line in lines[1:] if not _SEPARATOR.match(line.strip())]
            rows = ["<tr>" + "".join(f"<th>{c}</th>" for c in _cells(lines[0])) + "</tr>"]
            rows += ["<tr>" + "".join(f"<td>{c}</td>" for c in _cells(line)) + "</tr>" for line in body]
            out.append("<div class='wide'><table>" + "\n".join(rows) + "</table></div>")
        elif lines:
            text_html = html.escape(html.unescape(" ".join(lines)))
            out.append("<p>" + re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", text_html) + "</p>")
    return "\n".join(out)


def _figure(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    return (f"<figure><img alt='{html.escape(path.stem)}' src='data:image/png;base64,{data}'>"
            f"<figcaption>{html.escape(path.stem)}</figcaption></figure>")


def html_page(doc: dict, plots: list[Path], out_dir: Path, pages=None) -> str:
    """One self-contained static page: manifest, tables, plots (inlined) and the viewer if present."""
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>trhbench comparison</title>",
             "<style>body{font-family:sans-serif;margin:2em;max-width:1400px}table{border-collapse:collapse;"
             "font-size:13px}td,th{border:1px solid #ccc;padding:3px 6px}th{background:#eee}img{max-width:100%}"
             ".wide{overflow-x:auto}figure{display:inline-block;vertical-align:top;margin:0 1em 1em 0;max-width:48%}"
             "</style>",
             "</head><body><h1>trhbench comparison</h1><ul>"]
    parts += [f"<li>{html.escape(line[2:])}</li>" for line in _manifest_lines(doc)]
    parts += ["</ul><h2>Summary</h2>", markdown_html(summary_table(doc))]
    by_stem, placed = {Path(p).stem: Path(p) for p in plots}, set()
    for scenario, records in _by_scenario(doc).items():
        own = [f"{kind}_{_name(scenario)}" for kind in PLOT_KINDS if f"{kind}_{_name(scenario)}" in by_stem]
        placed.update(own)
        # each scenario leads with its plots: people look before they read the table
        parts += [f"<h2 id='{html.escape(_name(scenario))}'>{html.escape(scenario)}</h2>",
                  *(_figure(by_stem[stem]) for stem in own), markdown_html(report.scenario_table(records))]
    rest = [p for stem, p in by_stem.items() if stem not in placed]
    if rest:
        parts.append("<h2>Across scenarios</h2>")
    parts += [_figure(p) for p in rest]
    viewers = sorted(Path(p) for p in (pages if pages is not None else out_dir.glob("viewer_*.html"))
                     if Path(p).name.startswith("viewer_"))
    if viewers:
        links = ", ".join(f"<a href='{v.name}'>{html.escape(v.stem[7:])}</a>" for v in viewers)
        parts.append(f"<h2>Side-by-side viewer</h2><p>Animated 3-D view of every backend's finger, one "
                     f"self-contained page per scenario (works offline): {links}.</p>")
    parts.append("</body></html>")
    return "\n".join(parts)
