"""Settings sweeps: a grid of per-backend engine settings run as cases, then per scenario and
backend the convergence curve (error against resolution, observed order p), the speed–accuracy
front (error against real-time factor, Pareto-optimal points) and the cheapest setting that
reaches a target error.

Accuracy is against the analytic reference where the scenario has one; otherwise it is
self-consistency: the difference from the same engine at its finest swept setting (labelled so).
"""
from __future__ import annotations

import itertools
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from trhbench.backends import registry
from trhbench.outputs.report import md_cell
from trhbench.run.runner import Case

SWEEP_SCHEMA_VERSION = 1
# metric name -> (what it is, the reference value in the record's metrics, error vs reference [%])
METRICS = {
    "tip_angle": ("tip angle", "tip_angle_ref_deg", lambda m: _abs(m.get("tip_angle_error_pct"))),
    "tip_position": ("tip position (share of L)", "tip_angle_ref_deg", lambda m: _pct(m.get("tip_position_error_rel"))),
    "curvature": ("curvature profile (RMS over mean |kappa|)", "tip_angle_ref_deg",
                  lambda m: _pct(m.get("curvature_error_rel"))),
    "contact_force": ("contact force", "contact_force_ref_n", lambda m: _abs(m.get("contact_force_error_pct"))),
    "trajectory": ("tip-angle trajectory (RMS against the dynamic reference, % of the largest angle)",
                   "traj_rms_error_pct", lambda m: m.get("traj_rms_error_pct")),
}


def _abs(x):
    return None if x is None else abs(x)


def _pct(x):
    return None if x is None else 100.0 * x


@dataclass
class Plan:
    """What a sweep runs: scenarios x backends x each backend's settings grid (raw TOML values)."""

    scenarios: list[str]
    backends: list[str]
    grid: dict[str, dict[str, list]] = field(default_factory=dict)
    fixed: dict[str, dict] = field(default_factory=dict)
    resolution: dict[str, str] = field(default_factory=dict)
    quick: bool = False
    timeout_s: float = 600.0
    target_error_pct: float | None = None
    metric: str = "tip_angle"

    def cases(self) -> list[Case]:
        """Every grid point, in a fixed order: scenario, backend, then the grid (first key slowest)."""
        out = []
        for scenario in self.scenarios:
            for backend in self.backends:
                keys = list(self.grid.get(backend, {}))
                for values in itertools.product(*(self.grid[backend][k] for k in keys)):
                    settings = {**self.fixed.get(backend, {}), **dict(zip(keys, values))}
                    out.append(Case(scenario, backend, settings, self.quick, self.timeout_s))
        return out

    def to_dict(self) -> dict:
        return asdict(self)


def parse_target(text) -> float:
    """A target error in percent: "2%", "2 %" or 2 (a number is taken as percent)."""
    value = float(str(text).strip().rstrip("%").strip())
    if not value > 0:
        raise ValueError(f"target error {text!r}: expected a percentage > 0")
    return value


def finer_is_larger(backend: str, key: str) -> bool | None:
    """Whether a larger value of a setting is finer: integers are counts (elements, links, points),
    quantities are steps or tolerances (dt, rtol); None for other settings (choices, text)."""
    from trhbench.spec.fields import Integer, Quantity

    try:
        spec_field = registry.load_class(backend).settings_schema.get(key)
    except Exception:  # not installed or not importable: its cases did not run anyway
        return None
    if isinstance(spec_field, Integer):
        return True
    return False if isinstance(spec_field, Quantity) else None


def analyse(records: list[dict], plan: Plan) -> dict:
    """The sweep.json document: one group per scenario x backend."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["scenario"], r["spec_hash"], r["backend"]), []).append(r)
    out = []
    for (scenario, spec_hash, backend), rows in groups.items():
        swept = [k for k, v in plan.grid.get(backend, {}).items() if len(v) > 1]
        group = analyse_group(rows, backend, swept, plan.metric, plan.target_error_pct,
                              plan.resolution.get(backend))
        out.append({"scenario": scenario, "spec_hash": spec_hash, "backend": backend, **group})
    return {"schema_version": SWEEP_SCHEMA_VERSION, "metric": plan.metric, "metric_label": METRICS[plan.metric][0],
            "target_error_pct": plan.target_error_pct, "plan": plan.to_dict(), "groups": out}


def analyse_group(rows: list[dict], backend: str, swept: list[str], metric: str, target: float | None,
                  resolution: str | None) -> dict:
    """Errors, convergence curves, front and cheapest setting of one scenario x backend."""
    ok = [r for r in rows if r["status"] == "ok"]
    directions = {k: finer_is_larger(backend, k) for k in swept}
    finest = _finest(ok, directions)
    ref_key = METRICS[metric][1]
    basis = "reference" if ok and all(r["metrics"].get(ref_key) is not None for r in ok) else "self-consistency"
    cases = [_case_row(r, swept, finest, metric, basis) for r in rows]
    resolution_keys = [k for k in swept if directions[k] is not None]
    primary = resolution if resolution in resolution_keys else (resolution_keys[0] if resolution_keys else None)
    curves = [_curve(cases, k, directions[k], finest, swept) for k in resolution_keys]
    _mark_pareto(cases)
    return {"accuracy": basis,
            "accuracy_label": _basis_label(basis, finest, swept),
            "finest_settings": None if finest is None else {k: finest["settings"].get(k) for k in swept},
            "swept": swept, "resolution_setting": primary, "cases": cases, "convergence": curves,
            "cheapest": _cheapest(cases, target)}


def _basis_label(basis: str, finest: dict | None, swept: list[str]) -> str:
    if basis == "reference":
        return "error against the analytic reference"
    where = ", ".join(f"{k}={finest['settings'].get(k)}" for k in swept) if finest else "none ran"
    return f"self-consistency: difference from the same engine at its finest setting ({where}); no analytic reference"


def _finest(ok: list[dict], directions: dict) -> dict | None:
    """The ok record finest in every resolution setting (fewest rank steps from the finest value)."""
    keys = [k for k, d in directions.items() if d is not None]
    if not ok:
        return None

    def rank(record):
        steps = []
        for k in keys:
            values = sorted({r["settings"].get(k) for r in ok}, reverse=directions[k])
            steps.append(values.index(record["settings"].get(k)))
        return sum(steps), steps

    return min(ok, key=rank)


def _case_row(record: dict, swept: list[str], finest: dict | None, metric: str, basis: str) -> dict:
    m = record.get("metrics") or {}
    ok = record["status"] == "ok"
    is_reference = basis == "self-consistency" and record is finest
    error = None
    if ok and not is_reference:
        error = METRICS[metric][2](m) if basis == "reference" else self_error(record, finest, metric)
    return {"settings": record.get("settings", {}), "swept": {k: record.get("settings", {}).get(k) for k in swept},
            "status": record["status"], "message": record.get("message", ""), "error_pct": error,
            "is_reference": is_reference, "realtime_factor": m.get("realtime_factor"),
            "wall_s": m.get("wall_s"), "setup_s": m.get("setup_s"), "pareto": False}


def self_error(record: dict, finest: dict, metric: str) -> float | None:
    """Difference [%] of a record from the finest record of the same engine."""
    m, f = record["metrics"], finest["metrics"]
    if metric == "tip_angle":
        return _rel(m.get("tip_angle_deg"), f.get("tip_angle_deg"))
    if metric == "contact_force":
        return _rel(m.get("contact_force_n"), f.get("contact_force_n"))
    if metric == "trajectory":
        return _series_difference(record.get("series") or {}, finest.get("series") or {})
    a, b = record.get("shape"), finest.get("shape")
    if not a or not b:
        return None
    if metric == "tip_position":
        length = b["s_m"][-1]
        return 100.0 * math.hypot(a["x_m"][-1] - b["x_m"][-1], a["z_m"][-1] - b["z_m"][-1]) / length
    kf = np.asarray(b["curvature_1pm"])
    scale = float(np.mean(np.abs(kf))) if kf.size else 0.0
    if scale < 1e-9 or not a["curvature_1pm"]:
        return None
    k = np.interp(b["curvature_s_m"], a["curvature_s_m"], a["curvature_1pm"])
    return 100.0 * float(np.sqrt(np.mean((k - kf) ** 2))) / scale


def _series_difference(a: dict, b: dict) -> float | None:
    """RMS difference [%] of two tip-angle histories (b's times), over b's largest |angle|."""
    from trhbench.metrics.series import rms_error_pct

    if not a.get("t_s") or not b.get("t_s"):
        return None
    t = np.asarray(b["t_s"], float)
    theta = np.interp(t, a["t_s"], a["tip_angle_deg"])
    return rms_error_pct(t, theta, np.asarray(b["tip_angle_deg"], float))


def _rel(value, ref):
    if value is None or ref is None or abs(ref) < 1e-12:
        return None
    return 100.0 * abs(value - ref) / abs(ref)


def _curve(cases: list[dict], key: str, larger_finer: bool, finest: dict | None, swept: list[str]) -> dict:
    """Error against one resolution setting, the others held at their finest value; log-log fit.

    The observed order p is the slope of log(error) against log(h), h = 1/value for counts and
    h = value for steps, so error ~ h^p.
    """
    others = {k: finest["settings"].get(k) for k in swept if k != key} if finest else {}
    line = [c for c in cases if c["status"] == "ok" and all(c["swept"][k] == v for k, v in others.items())]
    line.sort(key=lambda c: c["swept"][key], reverse=not larger_finer)  # coarse to fine
    points = [{"value": c["swept"][key], "error_pct": c["error_pct"], "is_reference": c["is_reference"]} for c in line]
    usable = [(p["value"], p["error_pct"]) for p in points if p["error_pct"] and p["error_pct"] > 0]
    values, errors = [v for v, _ in usable], [e for _, e in usable]
    order = fitted_order(values, errors, larger_finer)
    local = local_orders(values, errors, larger_finer) if order is not None else []  # where a floor starts
    return {"setting": key, "finer": "larger" if larger_finer else "smaller", "held": others,
            "points": points, "order_p": order, "local_orders": local, "fit_points": len(usable)}


def _log_h(value: float, larger_finer: bool) -> float:
    """log of the mesh width h: 1/value for a count (larger is finer), value for a step."""
    return -math.log(value) if larger_finer else math.log(value)


def local_orders(values, errors, larger_finer: bool = True) -> list[float | None]:
    """The observed order p of error ~ h^p between each pair of neighbours, log(e1/e0) / log(h1/h0),
    with h = 1/value for counts and h = value for steps; None where an error is zero or missing."""
    out = []
    for (v0, e0), (v1, e1) in zip(zip(values, errors), zip(values[1:], errors[1:])):
        ok = e0 and e1 and v0 != v1
        out.append(float(math.log(abs(e1) / abs(e0)) / (_log_h(v1, larger_finer) - _log_h(v0, larger_finer)))
                   if ok else None)
    return out


def fitted_order(values, errors, larger_finer: bool = True) -> float | None:
    """The least-squares slope of log|error| on log h over the points with a nonzero error (h as in
    local_orders); None with fewer than two distinct such values."""
    pts = [(v, abs(e)) for v, e in zip(values, errors) if e]
    if len({v for v, _ in pts}) < 2:
        return None
    h = [_log_h(v, larger_finer) for v, _ in pts]
    return float(np.polyfit(h, np.log([e for _, e in pts]), 1)[0])


def _mark_pareto(cases: list[dict]) -> None:
    """Mark the cases no other case beats in both error (lower) and real-time factor (higher)."""
    scored = [c for c in cases if c["error_pct"] is not None and c["realtime_factor"] is not None]
    for c in scored:
        c["pareto"] = not any(o is not c and o["error_pct"] <= c["error_pct"] and o["realtime_factor"] >= c["realtime_factor"]
                              and (o["error_pct"] < c["error_pct"] or o["realtime_factor"] > c["realtime_factor"])
                              for o in scored)


def _cheapest(cases: list[dict], target: float | None) -> dict | None:
    """The fastest (highest real-time factor) case whose error is within the target [%]."""
    if target is None:
        return None
    scored = [c for c in cases if c["error_pct"] is not None and c["realtime_factor"] is not None]
    within = [c for c in scored if c["error_pct"] <= target]
    if not within:
        best = min((c["error_pct"] for c in scored), default=None)
        return {"reached": False, "target_error_pct": target, "best_error_pct": best}
    c = max(within, key=lambda c: c["realtime_factor"])
    return {"reached": True, "target_error_pct": target, "settings": c["settings"], "swept": c["swept"],
            "error_pct": c["error_pct"], "realtime_factor": c["realtime_factor"], "wall_s": c["wall_s"]}


def write(run_dir: Path, doc: dict, manifest: dict | None = None) -> list[Path]:
    """sweep.json, sweep.md and the PNG plots into run_dir; returns the paths written."""
    from trhbench.run.results import atomic_write

    run_dir = Path(run_dir)
    plots = [p for g in doc["groups"] for p in _plot_group(run_dir, g, doc)]
    atomic_write(run_dir / "sweep.json", json.dumps(doc, indent=1))
    atomic_write(run_dir / "sweep.md", markdown(doc, manifest or {}))
    return [run_dir / "sweep.json", run_dir / "sweep.md", *plots]


def _slug(group: dict) -> str:
    return f"{group['scenario']}__{group['backend']}".replace("/", "_")


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _settings_text(swept: dict) -> str:
    return ", ".join(f"{k}={_fmt(v)}" for k, v in swept.items()) or "defaults"


def markdown(doc: dict, manifest: dict) -> str:
    """The sweep report: per scenario x backend, the table of cases, convergence and cheapest setting."""
    out = ["# trhbench settings sweep", "",
           f"- command: `{manifest.get('command', '')}`",
           f"- commit: `{manifest.get('commit')}`, date {manifest.get('date_utc')}, "
           f"machine: {manifest.get('cpu')} ({manifest.get('cpu_count')} cores)",
           f"- execution: {_execution(manifest)}",
           f"- error measure: {doc['metric_label']} [%]"
           + (f"; target {doc['target_error_pct']:g} %" if doc.get("target_error_pct") else ""), ""]
    if not manifest.get("complete", True):
        out += [f"**Incomplete**: {manifest.get('cases_done')} of {manifest.get('cases_total')} cases; "
                "finish with `bench sweep --resume DIR`.", ""]
    for g in doc["groups"]:
        out += _group_markdown(g)
    return "\n".join(out)


def _execution(manifest: dict) -> str:
    if manifest.get("scheduler"):
        return f"Dask scheduler {manifest['scheduler']} (timings measured on the cluster's workers)"
    workers = manifest.get("workers") or 1
    note = " (cases ran concurrently, so wall times include contention)" if workers > 1 else ""
    return f"{workers} local worker(s){note}"


def _group_markdown(g: dict) -> list[str]:
    out = [f"## {g['scenario']} x {g['backend']}", "", f"Accuracy: {g['accuracy_label']}.", ""]
    out += ["| settings | status | error [%] | RTF | wall [s] | Pareto |", "|---|---|---|---|---|---|"]
    for c in g["cases"]:
        err = "reference" if c["is_reference"] else ("—" if c["error_pct"] is None else f"{c['error_pct']:.3g}")
        rtf = "—" if c["realtime_factor"] is None else f"{c['realtime_factor']:.3g}"
        wall = "—" if c["wall_s"] is None else f"{c['wall_s']:.3g}"
        status = c["status"] if c["status"] == "ok" else md_cell(f"{c['status']}: {c['message'][:80]}")
        out.append(f"| {md_cell(_settings_text(c['swept']))} | {status} | {err} | {rtf} | {wall} | {'yes' if c['pareto'] else ''} |")
    out.append("")
    for curve in g["convergence"]:
        p = "n/a (fewer than two points with a nonzero error)" if curve["order_p"] is None else f"{curve['order_p']:.2f}"
        held = f", with {_settings_text(curve['held'])}" if curve["held"] else ""
        out.append(f"- convergence in `{curve['setting']}` (finer when {curve['finer']}{held}): "
                   f"observed order p = {p} from {curve['fit_points']} points"
                   + (f" (between neighbours, coarse to fine: {', '.join(f'{x:.2f}' for x in curve['local_orders'])})"
                      if len(curve["local_orders"]) > 1 else "")
                   + (" (the resolution setting)" if curve["setting"] == g["resolution_setting"] else ""))
    out += _cheapest_markdown(g.get("cheapest"))
    slug = _slug(g)
    out += ["", f"![convergence](plots/{slug}_convergence.png) ![front](plots/{slug}_front.png)", ""]
    return out


def _cheapest_markdown(cheap: dict | None) -> list[str]:
    if cheap is None:
        return []
    if not cheap["reached"]:
        best = "no case had a measured error" if cheap["best_error_pct"] is None else f"best {cheap['best_error_pct']:.3g} %"
        return [f"- cheapest setting within {cheap['target_error_pct']:g} %: none ({best})"]
    return [f"- cheapest setting within {cheap['target_error_pct']:g} %: {_settings_text(cheap['swept'])} "
            f"(error {cheap['error_pct']:.3g} %, RTF {cheap['realtime_factor']:.3g})"]


def _figure(ncols: int = 1):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.2 * ncols, 3.4), layout="constrained")
    FigureCanvasAgg(fig)  # Agg, whatever backend pyplot may have chosen
    return fig, fig.subplots(1, ncols, squeeze=False)[0]


def _plain_minor_ticks(ax) -> None:
    """Log axes readable at any span: under a decade, short labels at 2 and 5; else decades only."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    short = FuncFormatter(lambda v, _: f"{v:g}")
    for axis, (lo, hi) in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
        if lo > 0 and hi / lo < 10:
            axis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
            axis.set_minor_formatter(short)
            axis.set_major_formatter(short)
        else:
            axis.set_minor_formatter(NullFormatter())


def _plot_group(run_dir: Path, g: dict, doc: dict) -> list[Path]:
    folder = run_dir / "plots"
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / f"{_slug(g)}_convergence.png", folder / f"{_slug(g)}_front.png"]
    _plot_convergence(g, doc, paths[0])
    _plot_front(g, doc, paths[1])
    return paths


def _plot_convergence(g: dict, doc: dict, path: Path) -> None:
    curves = g["convergence"] or [None]
    fig, axes = _figure(len(curves))
    for ax, curve in zip(axes, curves):
        if curve is None:
            ax.text(0.5, 0.5, "no resolution setting swept", ha="center", va="center", transform=ax.transAxes)
            continue
        pts = [(p["value"], p["error_pct"]) for p in curve["points"] if p["error_pct"] and p["error_pct"] > 0]
        if pts:
            ax.loglog(*zip(*pts), "o-", label=f"p = {curve['order_p']:.2f}" if curve["order_p"] is not None else None)
            _plain_minor_ticks(ax)
        ax.set_xlabel(f"{curve['setting']} (finer when {curve['finer']})")
        ax.set_ylabel(f"{doc['metric']} error [%]")
        if curve["order_p"] is not None:
            ax.legend()
    fig.suptitle(f"{g['scenario']} x {g['backend']}: {g['accuracy']}", fontsize=9)
    fig.savefig(path, dpi=110)


def _plot_front(g: dict, doc: dict, path: Path) -> None:
    fig, (ax,) = _figure()
    scored = [c for c in g["cases"] if c["error_pct"] is not None and c["realtime_factor"] is not None]
    if scored:
        ax.scatter([c["realtime_factor"] for c in scored], [max(c["error_pct"], 1e-12) for c in scored],
                   color="0.6", label="case")
        front = sorted((c for c in scored if c["pareto"]), key=lambda c: c["realtime_factor"])
        ax.plot([c["realtime_factor"] for c in front], [max(c["error_pct"], 1e-12) for c in front], "o-",
                color="C3", label="Pareto-optimal")
        ax.set_xscale("log")
        ax.set_yscale("log")
        _plain_minor_ticks(ax)
    if doc.get("target_error_pct"):
        ax.axhline(doc["target_error_pct"], color="C2", ls="--", label=f"target {doc['target_error_pct']:g} %")
    cheap = g.get("cheapest")
    if cheap and cheap["reached"]:
        ax.plot([cheap["realtime_factor"]], [max(cheap["error_pct"], 1e-12)], "*", ms=16, mfc="none", color="C2",
                label="cheapest")
    ax.set_xlabel("real-time factor (sim time / wall time)")
    ax.set_ylabel(f"{doc['metric']} error [%]")
    ax.set_title(f"{g['scenario']} x {g['backend']}: {g['accuracy']}", fontsize=9)
    if scored:
        ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
