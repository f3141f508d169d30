"""Dynamic friction, closed form: |T/N| against mu while the tip slides (friction_slide); the
measured block of results/sliding_friction.md and results/plots/sliding_friction.png.

The pressed tip sticks while the tip load rises from 0.5 s (the friction reverses, |T/N| < mu),
then slides outward; while it slides Coulomb's law gives |T/N| = mu, whatever the engine's force
level. Each engine that models friction and point loads runs the shipped scenario at its
defaults; its T/N series is read from the contact force on the cube's top face (T = F_x,
N = -F_z). The reference's quasi-static T/N is solved at a few times along the load path.

    .venv/bin/python benchmarks/friction_slide.py [--quick | --dry] [BACKEND ...]
"""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

from trhbench import reference, spec
from trhbench.backends import registry
from trhbench.backends.base import unsupported_reason
from trhbench.run.simulate import simulate
from trhbench.studies.convergence import Block, main

SLIDING = (1.2, 1.5)  # [s] the window where the reference slides (it starts at about 1.0 s)
REF_TIMES = (0.4, 0.6, 0.8, 0.9, 1.0, 1.1, 1.2, 1.35, 1.5)
ROOT = Path(__file__).resolve().parents[1] / "results"


def ratio_series(frames) -> tuple[np.ndarray, np.ndarray]:
    """Times [s] and T/N (signed: + away from the clamp) of the frames in contact."""
    pairs = [(f["t_s"], -f["contact_force_n"][0] / -f["contact_force_n"][2]) for f in frames
             if f.get("contact_force_n") is not None and -f["contact_force_n"][2] > 1e-6]  # the force on the cube
    return np.array([t for t, _ in pairs]), np.array([r for _, r in pairs])


def reference_ratios(sc, times) -> list[tuple[float, float | None]]:
    """(t, T/N) of the static reference along the load path (None where the tip is off the face)."""
    out = []
    for t in times:
        ref = reference.static(dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, duration=t)))
        c = ref.get("contacts") or []
        out.append((t, -c[0]["tangential_force"][0] / c[0]["normal_force_n"] if c else None))
    return out


def engines() -> list[str]:
    sc = spec.load("friction_slide")
    return [n for n in registry.BACKENDS if n != "analytic" and not registry.missing(n)
            and not unsupported_reason(registry.load_class(n), sc)]


def row(name: str, sc, mu: float, series: dict) -> str:
    try:
        trace = simulate(sc, name)
    except Exception as exc:  # a row, not the end of the study
        return f"| {name} | failed: {type(exc).__name__}: {exc} | | | | |"
    t, r = series[name] = ratio_series(trace.frames)
    window = np.abs(r[(t >= SLIDING[0] - 1e-9) & (t <= SLIDING[1] + 1e-9)])
    if window.size == 0:
        return f"| {name} | no contact while sliding | | | | {trace.wall_s:.1f} |"
    return (f"| {name} | {window.mean():.3f} | {window.min():.3f} | {window.max():.3f} | "
            f"{100 * (window.mean() / mu - 1):+.1f} % | {trace.wall_s:.1f} |")


def sliding(names):
    def make(ctx) -> str:
        sc = spec.load("friction_slide")
        mu, series = sc.obstacles[0].friction, {}
        refs = reference_ratios(sc, REF_TIMES[::4] if ctx.quick else REF_TIMES)
        rows = [row(name, sc, mu, series) for name in (names[:1] if ctx.quick else names)]
        if not ctx.quick:
            _plot(series, refs, mu, ROOT / "plots" / "sliding_friction.png")
        line = ", ".join(f"{t:g} s: {'off' if r is None else f'{r:+.3f}'}" for t, r in refs)
        return "\n".join([f"The reference's quasi-static T/N along the load path (+ away from the clamp): {line}.", "",
                          "| backend | \\|T/N\\| while sliding (1.2-1.5 s): mean | min | max | error against mu "
                          "| wall [s] |", "|---|---|---|---|---|---|", *rows])
    return make


def _plot(series, refs, mu, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for name, (t, r) in series.items():
        ax.plot(t, r, label=name, lw=1.2)
    known = [(t, r) for t, r in refs if r is not None]
    ax.plot([t for t, _ in known], [r for _, r in known], "ko", label="reference (quasi-static)")
    for level in (mu, -mu):
        ax.axhline(level, color="0.4", ls="--", lw=0.8)
    ax.axvline(0.5, color="0.7", lw=0.8)
    ax.text(0.51, -mu * 0.9, "tip load starts", fontsize=8, color="0.4")
    ax.set(xlabel="t [s]", ylabel="T / N (+: friction away from the clamp)", xlim=(0.3, 1.5), ylim=(-1.6 * mu, 1.6 * mu),
           title="friction_slide: stick, then sliding at |T/N| = mu")
    ax.legend(fontsize=8, ncol=2)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    names = [a for a in sys.argv[1:] if not a.startswith("-")] or engines()
    sys.exit(main(ROOT / "sliding_friction.md", [Block("sliding", sliding(names))],
                  [a for a in sys.argv[1:] if a.startswith("-")]))
