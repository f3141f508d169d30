"""`bench validate`'s tables: each backend's error distribution on each seeded family (trhbench.studies.families).

For each family and backend: how many cases ran, were unsupported, failed (or timed out) or were
not settled, and of each scored metric's |error| the median, the 90th percentile and the maximum,
against the backend's declared claim on the 90th percentile (`Backend.validation_claims`). A case
beyond ten times its claim is listed by name: a blow-up is never an outlier.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from trhbench import spec
from trhbench.backends import registry
from trhbench.metrics.registry import METRICS
from trhbench.studies import families
from trhbench.run import simulate

BLOW_UP = 10.0  # a case beyond this many times its claim is a defect to fix or explain
ANGLE_ONLY = "tip_angle_error_deg"  # where a family's reference angle is near zero (no percentage)


def family_of(record: dict) -> str | None:
    """The family a record's scenario was drawn from (its id is FAMILY_SEED_CASE-v1), else None."""
    stem = record["scenario"].rsplit("-v", 1)[0]
    name = stem.rsplit("_", 2)[0]
    return name if name in families.FAMILIES else None


def claim(backend: str, family: str, metric: str) -> float | None:
    """The backend's declared bound on the 90th percentile of |metric| on the family, or None."""
    try:
        claims = getattr(registry.load_class(backend), "validation_claims", {})
    except Exception:  # an unregistered or broken backend declares nothing
        return None
    return (claims.get(family) or {}).get(metric)


def declared_unsupported(backend: str, family: str) -> str | None:
    """The backend's measured reason for declaring the family unsupported, or None."""
    try:
        return (getattr(registry.load_class(backend), "validation_unsupported", {}) or {}).get(family)
    except Exception:
        return None


def summarise(records: list[dict]) -> dict:
    """{family: {backend: row}}, each row with counts and, per scored metric, the |error| statistics."""
    out: dict = {}
    for r in records:
        fam = family_of(r)
        if fam is None:
            continue
        row = out.setdefault(fam, {}).setdefault(r["backend"], {"cases": 0, "ok": 0, "unsupported": 0, "failed": 0,
                                                                 "skipped": 0, "not_settled": 0, "values": {},
                                                                 "worst": {}, "reasons": set()})
        row["cases"] += 1
        status = r["status"]
        if status in ("failed", "timeout"):
            row["failed"] += 1
            row["reasons"].add(f"{status}: {r.get('message', '')[:80]}")
            continue
        if status in ("unsupported", "skipped"):
            row[status] += 1
            row["reasons"].add(r.get("message", "")[:120])
            continue
        row["ok"] += 1
        m = r.get("metrics") or {}
        if m.get("not_settled"):
            row["not_settled"] += 1
        for name in families.FAMILIES[fam].scored:
            value = m.get(name)
            if value is None and name == "tip_angle_error_pct" and m.get(ANGLE_ONLY) is not None:
                continue  # a near-zero reference angle: scored in degrees only
            if value is None or not math.isfinite(value):
                continue
            row["values"].setdefault(name, []).append(abs(value))
            worst = row["worst"].get(name)
            if worst is None or abs(value) > worst[0]:
                row["worst"][name] = (abs(value), r["scenario"])
    for fam, rows in out.items():
        for backend, row in rows.items():
            row["stats"] = {name: _stats(v) for name, v in row.pop("values").items()}
            row["reasons"] = sorted(x for x in row["reasons"] if x)
            row["claims"] = {name: claim(backend, fam, name) for name in families.FAMILIES[fam].scored}
            row["declared_unsupported"] = declared_unsupported(backend, fam)
    # the families' and the registry's order, whatever order the records were merged in
    backends, fams = list(registry.BACKENDS), list(families.FAMILIES)
    return {fam: dict(sorted(out[fam].items(), key=lambda kv: _rank(backends, kv[0])))
            for fam in sorted(out, key=lambda f: _rank(fams, f))}


def _rank(order: list[str], name: str) -> tuple:
    """Sort key: the name's place in order, names not in it after, alphabetically."""
    return (order.index(name), "") if name in order else (len(order), name)


def _stats(values: list[float]) -> dict:
    a = np.asarray(values, float)
    return {"n": int(a.size), "median": float(np.median(a)), "p90": float(np.percentile(a, 90)), "max": float(a.max())}


def verdict(row: dict, metric: str) -> str:
    """'meets', 'misses' or 'no claim' for the row's 90th percentile of metric."""
    bound, st = row["claims"].get(metric), row["stats"].get(metric)
    if row.get("declared_unsupported"):
        return "unsupported"
    if st is None:
        return "—"
    if bound is None:
        return "no claim"
    return "meets" if st["p90"] <= bound else "misses"


def blow_ups(summary: dict) -> list[str]:
    """Cases beyond BLOW_UP times their claim: 'family backend metric: value (scenario)'."""
    out = []
    for fam, rows in summary.items():
        for backend, row in rows.items():
            for metric, (value, scenario) in row["worst"].items():
                bound = row["claims"].get(metric)
                if bound is not None and not row.get("declared_unsupported") and value > BLOW_UP * bound:
                    out.append(f"{fam} {backend} {metric}: {value:.3g} > {BLOW_UP:g} x {bound:g} ({scenario})")
    return out


def markdown(summary: dict, *, command: str, seed: int, n: int, plots: dict | None = None) -> str:
    """validation.md: per family its ranges, then each backend's distribution and claim."""
    lines = ["# Validation on seeded families", "",
             f"- produced by: `{command}`", f"- seed {seed}, {n} cases per family (a slow backend may run a "
             "declared subset: its `cases` column says how many)",
             "- |error| of each scored metric over the family's cases: median, 90th percentile, maximum; "
             "`claim` is the backend's declared bound on the 90th percentile (`validation_claims`), `verdict` "
             "whether it holds", "- `tip err [%]` is a percentage of each case's largest reference angle "
             "(`docs/metrics.md`); cases whose reference angle is below 1 deg are scored in degrees only", ""]
    for fam, rows in summary.items():
        f = families.FAMILIES[fam]
        lines += [f"## {fam}", "", f"{f.physics}. Drawn over:", ""]
        lines += [f"- `{k}`: {_range(v)}" for k, v in f.ranges.items()]
        lines.append("")
        if plots and fam in plots:
            lines += [f"![{fam}]({plots[fam]})", ""]
        head = ["backend", "cases", "ok", "unsupported", "failed", "not settled"]
        for metric in f.scored:
            label = METRICS[metric].label or metric
            head += [f"{label} median", "p90", "max", "claim", "verdict"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for backend in sorted(rows, key=lambda b: list(registry.BACKENDS).index(b) if b in registry.BACKENDS else 99):
            row = rows[backend]
            cells = [backend, str(row["cases"]), str(row["ok"]), str(row["unsupported"] + row["skipped"]),
                     str(row["failed"]), str(row["not_settled"])]
            for metric in f.scored:
                st = row["stats"].get(metric)
                bound = row["claims"].get(metric)
                cells += ([f"{st['median']:.3g}", f"{st['p90']:.3g}", f"{st['max']:.3g}"] if st else ["—"] * 3)
                cells += ["—" if bound is None else f"{bound:g}", verdict(row, metric)]
            lines.append("| " + " | ".join(cells) + " |")
        missing = [b for b in registry.BACKENDS if b not in rows]
        if missing:
            lines += ["", f"Not run in this validation: {', '.join(missing)}."]
        declared = [(b, row["declared_unsupported"]) for b, row in rows.items() if row.get("declared_unsupported")]
        if declared:
            lines += ["", "Declared unsupported (the numbers are shown all the same):", ""] + [f"- {b}: {r}" for b, r in declared]
        reasons = [(b, r) for b, row in rows.items() for r in row["reasons"]]
        if reasons:
            lines += ["", "Not scored:", ""] + [f"- {b}: {r}" for b, r in reasons]
        lines.append("")
    bad = blow_ups(summary)
    lines += ["## Cases beyond ten times their claim", ""] + ([f"- {b}" for b in bad] or ["none"]) + [""]
    return "\n".join(lines)


def _range(entry) -> str:
    unit, *bounds = entry
    if isinstance(bounds[0], list):
        return f"one of {', '.join(map(str, bounds[0]))} ({unit})"
    return f"{bounds[0]:g} to {bounds[1]:g} {unit}"


def plot(summary: dict, fam: str, path: Path) -> Path | None:
    """Strip plot of each backend's |error| per scored metric on one family (log scale), with claims."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summary.get(fam) or {}
    metrics = families.FAMILIES[fam].scored
    fig, axes = plt.subplots(1, len(metrics), figsize=(5.5 * len(metrics), 0.45 * max(len(rows), 4) + 1.2), squeeze=False)
    for ax, metric in zip(axes[0], metrics):
        for i, (backend, row) in enumerate(rows.items()):
            values = row.get("_values", {}).get(metric, [])
            if values:
                ax.scatter(np.maximum(values, 1e-4), np.full(len(values), i) + np.linspace(-0.15, 0.15, len(values)),
                           s=12, alpha=0.7)
            bound = row["claims"].get(metric)
            if bound is not None:
                ax.plot([bound, bound], [i - 0.35, i + 0.35], color="k", lw=1.5)
        ax.set_yticks(range(len(rows)), list(rows))
        ax.set_xscale("log")
        ax.set_xlabel(f"|{METRICS[metric].label or metric}| (bar: claim on the 90th percentile; below 1e-4 drawn at 1e-4)")
        ax.grid(True, axis="x", alpha=0.3)
    fig.suptitle(f"{fam}: every case, every backend")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def values_by_case(records: list[dict], summary: dict) -> None:
    """Attach each row's raw |error| values (for the strip plots) as row['_values']."""
    for r in records:
        fam = family_of(r)
        if fam is None or r["status"] != "ok" or r["backend"] not in summary.get(fam, {}):
            continue
        row = summary[fam][r["backend"]]
        for metric in families.FAMILIES[fam].scored:
            v = (r.get("metrics") or {}).get(metric)
            if v is not None and math.isfinite(v):
                row.setdefault("_values", {}).setdefault(metric, []).append(abs(v))


def write_scenarios(fam: str, seed: int, n: int, folder: Path) -> list[Path]:
    """The family's drawn scenarios as TOML files in folder (where they came from, to rerun one)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for data in families.draw_data(fam, seed, n):
        path = folder / f"{data['id'].rsplit('-v', 1)[0]}.toml"
        path.write_text(spec.dump_toml(data), encoding="utf-8")
        simulate.load(path)  # what the workers will read must validate
        paths.append(path)
    return paths
