"""Convergence studies: what a benchmark publishes about one engine, declared once and run by one loop.

A benchmark script lists its parts and calls `main(doc, parts)`:

- `Table`: backends x scenarios x a settings grid, run as the sweep's isolated cases
  (`trhbench.studies.sweep.Plan`, `trhbench.run.runner`), scored by the metric registry
  (metrics/registry.py: the one definition of every error), with observed orders along a
  resolution setting (`sweep.local_orders`);
- `Bare`: the adapter's step rate against the engine's own bare step on the same model
  (`Backend.bare_step`);
- `Block`: a bespoke measurement that returns its own Markdown.

Each part's Markdown goes into the doc between `<!-- name -->` and `<!-- /name -->` (`splice`), the
one splice convention of the project's generated docs; the prose around the blocks is hand-written.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import re
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from trhbench import spec
from trhbench.metrics import registry as metrics
from trhbench.outputs.report import md_cell
from trhbench.run import runner
from trhbench.run.simulate import Session
from trhbench.studies import sweep


def splice(path, name: str, body: str) -> None:
    """Put `body` between the lines `<!-- name -->` and `<!-- /name -->` of the Markdown file `path`
    (each marker alone on its line), replacing what was there; a block the file does not have yet is
    appended at its end."""
    path = Path(path)
    text = path.read_text(encoding="utf-8") if path.exists() else ""
    head, tail = f"<!-- {name} -->", f"<!-- /{name} -->"
    block = f"{head}\n\n{body.strip()}\n\n{tail}"
    start = re.search(rf"^{re.escape(head)}[ \t]*$", text, re.M)
    end = start and re.compile(rf"^{re.escape(tail)}[ \t]*$", re.M).search(text, start.end())
    if end:
        text = text[:start.start()] + block + text[end.end():]
    else:
        text = (text.rstrip() + "\n\n" if text.strip() else "") + block + "\n"
    path.write_text(text, encoding="utf-8")


def variant(name: str, new_id: str, **changes) -> dict:
    """A shipped scenario's data with `changes` ("section__key" or "section__key__subkey" = value) and a new id."""
    data = tomllib.loads(spec.resolve(name).read_text(encoding="utf-8"))
    data["id"] = new_id
    for dotted, value in changes.items():
        *path, last = dotted.split("__")
        table = data
        for key in path:
            table = table.setdefault(key, {})
        table[last] = value
    return data


def scenario_file(entry, folder: Path) -> str:
    """A scenario as the cases read it: a shipped name or file as given, TOML text or data written to `folder`."""
    if isinstance(entry, str) and "\n" not in entry:
        return entry
    data = tomllib.loads(entry) if isinstance(entry, str) else entry
    path, text = Path(folder) / f"{data['id']}.toml", spec.dump_toml(data)
    if path.exists() and path.read_text(encoding="utf-8") != text:  # one file per id: a second one would replace it
        raise ValueError(f"two different scenarios have the id {data['id']!r}: give each its own")
    path.write_text(text, encoding="utf-8")
    return str(path)


@dataclass(frozen=True)
class Column:
    """A bespoke column: its header and `cell(record) -> str`."""

    header: str
    cell: Callable


# derived from registry metrics: name -> (header, value of a record's metrics, format)
DERIVED = {
    "steps_per_s": ("steps/s", lambda m: m["steps"] / m["wall_s"] if m.get("wall_s") else None, "{:,.0f}"),
    "us_per_step": ("us/step", lambda m: 1e6 * m["wall_s"] / m["steps"] if m.get("steps") else None, "{:.3g}"),
}


@dataclass(frozen=True)
class Table:
    """One published table: each backend on each scenario at each grid point, one row per case.

    scenarios : shipped names, scenario files, TOML text or scenario data (written to files for the cases)
    grid : {setting: values} (every combination, first key slowest, as `sweep.Plan`) or settings dicts;
        a dict with "quick": True starts from the backend's quick settings. Values of `order` are
        declared coarse to fine.
    columns : "scenario", "backend", "settings", a setting, a registry metric, an engine's own metric
        (`extra_metrics`), a DERIVED name,
        "self:M" (sweep's self-consistency error [%] of M against the group's finest row),
        "order:X" (observed order of |X| along `order` from the previous row), "change:X"
        (100 |X / X_previous - 1|, the previous row of the line), or a Column
    order : the resolution setting: rows equal in every other setting form one convergence line
    along : settings refined together with `order` (a mesh's other directions), left out of that comparison
    stop : (X, pct): refine each line only until change:X falls below pct (its cases run one at a time)
    """

    name: str
    backends: tuple
    scenarios: tuple
    columns: tuple
    grid: object = ()
    order: str | None = None
    along: tuple = ()
    text: str = ""
    timeout_s: float = 600.0
    stop: tuple | None = None

    def settings(self) -> list[dict]:
        """The grid points, in order."""
        if isinstance(self.grid, dict):
            plan = sweep.Plan(["-"], ["-"], grid={"-": self.grid})
            return [c.settings for c in plan.cases()]
        return [dict(s) for s in self.grid] or [{}]

    def cases(self, folder: Path) -> list[runner.Case]:
        """The cases: scenario, then backend, then the grid."""
        out = []
        for entry in self.scenarios:
            path = scenario_file(entry, folder)
            for backend in self.backends:
                for s in self.settings():
                    quick = bool(s.pop("quick", False))
                    out.append(runner.Case(path, backend, s, quick, self.timeout_s))
        return out

    def reduced(self) -> "Table":
        """The smallest table that still shows an order: first scenario and backend, two values of
        `order`, the first of every other setting."""
        if isinstance(self.grid, dict):
            grid = {k: list(v)[:2] if k == self.order else list(v)[:1] for k, v in self.grid.items()}
        else:
            grid = tuple(self.grid)[:2 if self.order else 1]
        return dataclasses.replace(self, scenarios=self.scenarios[:1], backends=self.backends[:1], grid=grid)

    def run(self, ctx: "Context") -> tuple[str, list[dict]]:
        """(the block's Markdown, the records)."""
        cases = self.cases(ctx.folder)
        if self.stop is None:
            records = runner.run_cases(cases, workers=ctx.workers, progress=ctx.progress)
        else:
            records = self._refined(cases, ctx)
        return markdown(self, records, ctx), records

    def _refined(self, cases: list, ctx: "Context") -> list[dict]:
        """The cases one at a time, skipping the rest of a line once its last change is below `stop`."""
        records, done = [], set()
        for case in cases:
            key = (case.scenario, case.backend, tuple(sorted((k, repr(v)) for k, v in case.settings.items()
                                                              if k != self.order and k not in self.along)))
            if key in done:
                continue
            records += runner.run_cases([case], progress=ctx.progress)
            change = change_at(self.stop[0], self, records, len(records) - 1)
            if records[-1]["status"] != "ok" or (change is not None and change < self.stop[1]):
                done.add(key)
        return records


def _group(table: Table, record: dict) -> tuple:
    """What a row shares with the other rows of its convergence line."""
    others = tuple(sorted((k, repr(v)) for k, v in (record.get("settings") or {}).items()
                          if k != table.order and k not in table.along))
    return record["scenario"], record["backend"], record.get("quick"), others


def _line(table: Table, records: list[dict], i: int) -> list[int]:
    """Indices of the rows on record i's convergence line, in table order."""
    key = _group(table, records[i])
    return [j for j, r in enumerate(records) if _group(table, r) == key]


def value(name: str, table: Table, records: list[dict], i: int) -> float | None:
    """The number behind a column for row i: a registry metric, a DERIVED one or a self-consistency error."""
    r = records[i]
    if r["status"] != "ok":
        return None
    m = r.get("metrics") or {}
    if name in DERIVED:
        return DERIVED[name][1](m)
    if name.startswith("self:"):
        finest = _finest(table, records, i)
        return None if finest == i else sweep.self_error(r, records[finest], name[5:])
    return m.get(name)


def _previous(table: Table, records: list[dict], i: int) -> int | None:
    """The ok row before row i on its convergence line (a failed row in between is passed over)."""
    before = [j for j in _line(table, records, i) if j < i and records[j]["status"] == "ok"]
    return before[-1] if before and records[i]["status"] == "ok" else None


def order_at(name: str, table: Table, records: list[dict], i: int) -> float | None:
    """Observed order of |name| between row i and the previous ok row of its convergence line."""
    j = _previous(table, records, i)
    if j is None or table.order is None:
        return None
    line = [records[k]["settings"].get(table.order) for k in _line(table, records, i)]
    values = [records[k]["settings"].get(table.order) for k in (j, i)]
    if not all(isinstance(v, (int, float)) and v > 0 for v in line):
        return None
    errors = [value(name, table, records, k) for k in (j, i)]
    return sweep.local_orders(values, errors, line[-1] > line[0])[0]


def change_at(name: str, table: Table, records: list[dict], i: int) -> float | None:
    """100 |X_i / X_previous - 1| [%] of X = name, against the previous ok row of row i's line."""
    j = _previous(table, records, i)
    a, b = (None, None) if j is None else (value(name, table, records, j), value(name, table, records, i))
    return None if not a or b is None else 100 * abs(b / a - 1)


def header(col) -> str:
    """A column's header: the registry's label (or name and unit) for a metric."""
    if isinstance(col, Column):
        return col.header
    if col in DERIVED:
        return DERIVED[col][0]
    if col.startswith("order:"):
        return f"order ({header(col[6:]).split(' [')[0]})"
    if col.startswith("change:"):
        return f"{header(col[7:]).split(' [')[0]} change from the coarser [%]"
    if col.startswith("self:"):
        return f"{col[5:]} vs finest [%]"
    m = metrics.METRICS.get(col)
    if m is None:
        return col
    return m.label or (m.name if m.unit in ("1", "text") else f"{m.name} [{m.unit}]")


def cell(col, table: Table, records: list[dict], i: int) -> str:
    """One cell of row i."""
    r = records[i]
    if isinstance(col, Column):
        return col.cell(r) if r["status"] == "ok" else ""
    if col in ("scenario", "backend"):
        return md_cell(r[col])
    if col == "settings":
        shown = ", ".join(f"{k}={_fmt(v)}" for k, v in (r.get("settings") or {}).items() if k in _swept(table))
        return md_cell((shown or "defaults") + (" (quick)" if r.get("quick") else ""))
    if col.startswith("order:"):
        p = order_at(col[6:], table, records, i)
        return "" if p is None else f"{p:.2f}"
    if col.startswith("change:"):
        c = change_at(col[7:], table, records, i)
        return "" if c is None else f"{c:.2f}"
    if col.startswith("self:") and r["status"] == "ok" and i == _finest(table, records, i):
        return "(finest)"
    if col in metrics.METRICS:
        return _metric_cell(r, col) if r["status"] == "ok" else ""
    if col in DERIVED or col.startswith("self:"):
        v = value(col, table, records, i)
        return "—" if v is None else (DERIVED[col][2] if col in DERIVED else "{:.3g}").format(v)
    settings, extra = r.get("settings") or {}, r.get("metrics") or {}
    return md_cell(_fmt(settings[col] if col in settings else extra.get(col, "—")))  # a setting, or an engine's own metric


def _metric_cell(record: dict, name: str) -> str:
    """A registry metric: an error to 3 significant digits (a convergence table's errors span
    decades), anything else in the registry's format; the registry's words where it has no value."""
    m, v = metrics.METRICS[name], (record.get("metrics") or {}).get(name)
    if v is None or not isinstance(v, float) or m.better is None or m.kind == metrics.TIMING:
        return metrics.cell(record, name)
    return f"{v:+.3g}" if m.better == "zero" else f"{v:.3g}"


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _finest(table: Table, records: list[dict], i: int) -> int:
    """The last ok row of row i's convergence line: the reference of its self-consistency errors."""
    return [j for j in _line(table, records, i) if records[j]["status"] == "ok"][-1]


def _swept(table: Table) -> set:
    keys = set(table.grid) if isinstance(table.grid, dict) else {k for s in table.grid for k in s}
    return keys - {"quick"}


def markdown(table: Table, records: list[dict], ctx: "Context") -> str:
    """The block: the table's text, the table (a failed row says why), its fitted orders and the stamp."""
    cols = list(table.columns)
    out = [table.text, ""] if table.text else []
    out += ["| " + " | ".join(header(c) for c in cols) + " |", "|" + "---|" * len(cols)]
    for i, r in enumerate(records):
        cells = [cell(c, table, records, i) for c in cols]
        if r["status"] != "ok":
            first = next((k for k, c in enumerate(cols) if c not in ("scenario", "backend", "settings")
                          and c not in _swept(table)), len(cols) - 1)
            cells[first] = md_cell(f"{r['status']}: {r.get('message', '')[:100]}")
        out.append("| " + " | ".join(cells) + " |")
    out += [""] + fitted_orders(table, records) + [stamp(records, ctx)]
    return "\n".join(out)


def fitted_orders(table: Table, records: list[dict]) -> list[str]:
    """One line per convergence line and order column: the least-squares order over all its points."""
    out = []
    for col in (c for c in table.columns if isinstance(c, str) and c.startswith("order:")):
        seen = []
        for i in range(len(records)):
            line = _line(table, records, i)
            if line[0] != i or len(line) < 3:
                continue
            values = [records[j]["settings"].get(table.order) for j in line]
            p = sweep.fitted_order(values, [value(col[6:], table, records, j) for j in line], values[-1] > values[0])
            if p is not None:
                held = ", ".join(f"{k}={v}" for k, v in _group(table, records[i])[3] if k in _swept(table))
                seen.append(f"{records[i]['scenario']} x {records[i]['backend']}" + (f" ({held})" if held else "")
                            + f": {p:.2f}")
        if seen:
            out.append(f"Least-squares order of |{header(col[6:])}| in `{table.order}`: " + "; ".join(seen) + ".")
            out.append("")
    return out


def stamp(records: list[dict], ctx: "Context") -> str:
    """Where the numbers came from: date, command, engines, machine."""
    versions = sorted({f"{r['backend']}: {r.get('backend_version')}" for r in records if r.get("backend_version")})
    return (f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} by `{ctx.command}` "
            f"({', '.join(versions) or 'no engine ran'}; {platform.machine()}, {os.cpu_count()} cores, 1-min load "
            f"{os.getloadavg()[0]:.1f}); errors as metrics/registry.py defines them (docs/metrics.md).")


def score(trace, scenario) -> dict:
    """The record of an in-process run (`simulate`) of `scenario`, a Scenario read from a file (its
    reference is computed from the file), scored like a case's: for what must run here (a backend
    class of the benchmark's own)."""
    case = runner.Case(scenario.source, trace.backend, trace.settings)
    return runner.record(scenario, case, {"status": "ok", **trace.to_dict()}, runner.reference_for(scenario))


def bare_rate(step: Callable, n: int) -> float:
    """Calls per second of `step()` over n calls [1/s]."""
    t0 = time.perf_counter()
    for _ in range(n):
        step()
    return n / (time.perf_counter() - t0)


def adapter_vs_bare(scenario, backend: str, settings: dict | None = None, repeats: int = 3,
                    backend_class=None) -> dict:
    """The adapter's stepping over the scenario's output times (the fastest of `repeats` fresh runs:
    steps, wall_s, engine_s [s], adapter steps/s) and the engine's bare step on the same built model
    as many times (`Backend.bare_step`, the best rate [1/s]; None where the backend has none)."""
    best, bare = None, None
    for _ in range(repeats):
        with Session(scenario, backend, settings, backend_class=backend_class, record="final") as run:
            for t in spec.output_times(run.scenario):
                run.step_to(float(t), observe=False)
            step = run.backend.bare_step()
            rate = None if step is None else bare_rate(step, run.trace.steps)
        if best is None or run.trace.wall_s < best.wall_s:
            best = run.trace
        bare = max(filter(None, (bare, rate)), default=None)
    return {"steps": best.steps, "wall_s": best.wall_s, "engine_s": best.engine_s,
            "adapter": best.steps / best.wall_s, "bare": bare}


@dataclass(frozen=True)
class Bare:
    """The adapter against the engine's bare step (`adapter_vs_bare`), one row per backend x scenario x settings."""

    name: str
    backends: tuple
    scenarios: tuple
    grid: tuple = ({},)
    repeats: int = 3
    text: str = ""

    def reduced(self) -> "Bare":
        return dataclasses.replace(self, backends=self.backends[:1], scenarios=self.scenarios[:1],
                                   grid=self.grid[:1], repeats=1)

    def run(self, ctx: "Context") -> tuple[str, list[dict]]:
        rows = []
        for backend in self.backends:
            for entry in self.scenarios:
                path = scenario_file(entry, ctx.folder)
                for s in self.grid:
                    rows.append({"backend": backend, "scenario": Path(path).stem, "settings": s,
                                 **adapter_vs_bare(path, backend, s, self.repeats)})
                    ctx.progress(len(rows), None, rows[-1])
        out = [self.text, ""] if self.text else []
        out += ["| backend | scenario | settings | steps | adapter steps/s | bare steps/s | adapter / bare "
                "| engine share |", "|---|---|---|---|---|---|---|---|"]
        for r in rows:
            bare = "—" if r["bare"] is None else f"{r['bare']:,.0f}"
            ratio = "—" if r["bare"] is None else f"{r['adapter'] / r['bare']:.2f}"
            out.append(f"| {r['backend']} | {r['scenario']} | {_text(r['settings'])} | {r['steps']} | "
                       f"{r['adapter']:,.0f} | {bare} | {ratio} | {r['engine_s'] / r['wall_s']:.2f} |")
        out += ["", f"Best of {self.repeats} fresh runs each, bare steps as many as the adapter's on the built "
                    f"model; measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} by `{ctx.command}` "
                    f"(1-min load {os.getloadavg()[0]:.1f})."]
        return "\n".join(out), rows


def _text(settings: dict) -> str:
    return md_cell(", ".join(f"{k}={v}" for k, v in settings.items()) or "defaults")


@dataclass(frozen=True)
class Block:
    """A bespoke measurement: `make(ctx) -> Markdown` (`ctx.quick`: the smallest version)."""

    name: str
    make: Callable

    def reduced(self) -> "Block":
        return self

    def run(self, ctx: "Context") -> tuple[str, list]:
        return self.make(ctx), []


@dataclass(frozen=True)
class Plot:
    """|metric| against the real-time factor, one line per Table already run ("name", or
    "name:scenario" for that scenario's rows; annotated with its `order` setting), saved as `path`
    (a PNG); its block is the image link."""

    name: str
    path: Path
    tables: tuple
    metric: str = "tip_angle_error_pct"
    title: str = ""

    def reduced(self) -> "Plot":
        return self

    def run(self, ctx: "Context") -> tuple[str, list]:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(7, 4.5), layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.subplots()
        for name in self.tables:
            part, _, scenario = name.partition(":")
            table, records = ctx.done.get(part, (None, []))
            ok = [r for r in records if r["status"] == "ok" and r["metrics"].get(self.metric) is not None
                  and r["metrics"].get("realtime_factor") and r["scenario"].startswith(scenario)]
            pts = [(r["metrics"]["realtime_factor"], max(abs(r["metrics"][self.metric]), 1e-6), r) for r in ok]
            if pts:
                ax.loglog([x for x, _, _ in pts], [y for _, y, _ in pts], "o-", label=name)
            for x, y, r in pts if table is not None and table.order else ():
                ax.annotate(_fmt(r["settings"].get(table.order)), (x, y), textcoords="offset points", xytext=(4, 4),
                            fontsize=7)
        ax.set(xlabel="real-time factor (simulated s per wall s)", ylabel=f"|{header(self.metric)}|",
               title=self.title)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        if not ctx.quick:
            fig.savefig(self.path, dpi=110)
        return f"![|{header(self.metric)}| against the real-time factor]({Path(self.path).name})", []


@dataclass
class Context:
    """What the parts of one benchmark run share: the scenario folder, the command, the finished tables."""

    folder: Path
    command: str
    workers: int = 1
    verbose: bool = True
    quick: bool = False
    done: dict = dataclasses.field(default_factory=dict)

    def progress(self, done, total, record) -> None:
        if self.verbose:
            what = record.get("status", "ok") if isinstance(record, dict) else ""
            print(f"  {done}/{total or '?'} {record.get('backend', '')} {record.get('settings', '')} {what}",
                  file=sys.stderr, flush=True)


def main(doc, parts: list, argv: list[str] | None = None) -> int:
    """Run a benchmark's parts and splice each into `doc` (a path): `--quick` runs each part reduced
    and prints it (the doc untouched), `--dry` lists the parts, `--only NAME` picks parts."""
    ap = argparse.ArgumentParser(description=f"measure the tables of {Path(doc).name}")
    ap.add_argument("--quick", action="store_true", help="reduced grids, printed; the doc is not written")
    ap.add_argument("--dry", action="store_true", help="list the parts and their cases, run nothing")
    ap.add_argument("--only", action="append", default=[], metavar="NAME", help="this part only (repeatable)")
    ap.add_argument("--workers", type=int, default=1, help="cases at once (timings are cleaner with 1)")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    unknown = set(args.only) - {p.name for p in parts}
    if unknown:
        ap.error(f"no part {', '.join(sorted(unknown))}; the parts: {', '.join(p.name for p in parts)}")
    command = " ".join([".venv/bin/python", os.path.relpath(sys.argv[0]), *(argv or sys.argv[1:])])
    with tempfile.TemporaryDirectory(prefix="trhbench-study-") as tmp:
        ctx = Context(Path(tmp), command, args.workers, quick=args.quick)
        for part in (p for p in parts if not args.only or p.name in args.only):
            part = part.reduced() if args.quick else part
            if args.dry:
                cases = part.cases(ctx.folder) if isinstance(part, Table) else []
                print(f"{part.name}: {type(part).__name__}" + (f", {len(cases)} cases" if cases else ""))
                continue
            print(f"{part.name} ...", file=sys.stderr, flush=True)
            body, records = part.run(ctx)
            ctx.done[part.name] = (part, records)
            if args.quick:
                print(f"<!-- {part.name} -->\n\n{body}\n\n<!-- /{part.name} -->\n", flush=True)
            else:
                splice(doc, part.name, body)
    if not args.quick and not args.dry:
        print(f"wrote {doc}", file=sys.stderr)
    return 0
