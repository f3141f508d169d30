"""Dynamic friction, closed form: |T/N| against mu while the tip slides (friction_slide).

The pressed tip sticks while the tip load rises from 0.5 s (the friction reverses, |T/N| < mu),
then slides outward; while it slides Coulomb's law gives |T/N| = mu, whatever the engine's force
level. Each engine that models friction and point loads runs the shipped scenario at its
defaults; its T/N series is read from the contact force on the cube's top face (T = F_x,
N = -F_z). The reference's quasi-static T/N is solved at a few times along the load path.

Run: .venv/bin/python benchmarks/friction_slide.py [--publish] [BACKEND ...]
--publish writes results/sliding_friction.md and results/plots/sliding_friction.png.
"""
from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from trhbench import reference, spec
from trhbench.backends import registry
from trhbench.backends.base import unsupported_reason
from trhbench.run.simulate import simulate

SLIDING = (1.2, 1.5)  # [s] the window where the reference slides (it starts at about 1.0 s)
REF_TIMES = (0.4, 0.6, 0.8, 0.9, 1.0, 1.1, 1.2, 1.35, 1.5)
ROOT = Path(__file__).resolve().parents[1] / "results"


def ratio_series(frames) -> tuple[np.ndarray, np.ndarray]:
    """Times [s] and T/N (signed: + away from the clamp) of the frames in contact."""
    t, r = [], []
    for f in frames:
        force = f.get("contact_force_n")
        if force is not None and -force[2] > 1e-6:
            t.append(f["t_s"])
            r.append(-force[0] / -force[2])  # the finger's force on the cube: friction on the tip is -F_x
    return np.array(t), np.array(r)


def reference_ratios(sc) -> list[tuple[float, float | None]]:
    """(t, T/N) of the static reference along the load path (None where the tip is off the face)."""
    out = []
    for t in REF_TIMES:
        ref = reference.static(dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, duration=t)))
        c = ref.get("contacts") or []
        out.append((t, -c[0]["tangential_force"][0] / c[0]["normal_force_n"] if c else None))
    return out


def engines() -> list[str]:
    sc = spec.load("friction_slide")
    return [n for n in registry.BACKENDS if n != "analytic" and not registry.missing(n)
            and not unsupported_reason(registry.load_class(n), sc)]


def main(args: list[str]) -> None:
    publish = "--publish" in args
    names = [a for a in args if a != "--publish"] or engines()
    sc = spec.load("friction_slide")
    mu = sc.obstacles[0].friction
    refs = reference_ratios(sc)
    rows, series = [], {}
    head = ["| backend | \\|T/N\\| while sliding (1.2-1.5 s): mean | min | max | error against mu | wall [s] |",
            "|---|---|---|---|---|---|"]
    print("\n".join(head), flush=True)
    for name in names:
        t0 = time.perf_counter()
        try:
            trace = simulate(sc, name)
        except Exception as exc:  # a row, not the end of the study
            rows.append(f"| {name} | failed: {type(exc).__name__}: {exc} | | | | |")
            print(rows[-1], flush=True)
            continue
        wall = time.perf_counter() - t0
        t, r = ratio_series(trace.frames)
        series[name] = (t, r)
        window = np.abs(r[(t >= SLIDING[0] - 1e-9) & (t <= SLIDING[1] + 1e-9)])
        if window.size == 0:
            rows.append(f"| {name} | no contact while sliding | | | | {wall:.1f} |")
        else:
            rows.append(f"| {name} | {window.mean():.3f} | {window.min():.3f} | {window.max():.3f} | "
                        f"{100 * (window.mean() / mu - 1):+.1f} % | {wall:.1f} |")
        print(rows[-1], flush=True)
    if publish:
        _plot(series, refs, mu, ROOT / "plots" / "sliding_friction.png")
        ref_line = ", ".join(f"{t:g} s: {'off' if r is None else f'{r:+.3f}'}" for t, r in refs)
        (ROOT / "sliding_friction.md").write_text("\n".join([
            "# Dynamic friction: |T/N| against mu while the tip slides", "",
            "- produced by: `.venv/bin/python benchmarks/friction_slide.py --publish`, every engine at its defaults "
            "on the shipped `friction_slide` (mu = 0.3)",
            "- the tip load ramps from 0.5 s to 1.5 s; the reference sticks until about 1.0 s, then slides outward",
            f"- the reference's quasi-static T/N along the load path (+ away from the clamp): {ref_line}",
            "- engines without point loads or friction are not in the table (`bench run --scenario friction_slide` "
            "gives their `unsupported` rows)", "",
            "![friction_slide](plots/sliding_friction.png)", "", *head, *rows, ""]), encoding="utf-8")
        print(f"wrote {ROOT / 'sliding_friction.md'}")


def _plot(series, refs, mu, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, (t, r) in series.items():
        ax.plot(t, r, label=name, lw=1.2)
    rt = [t for t, r in refs if r is not None]
    ax.plot(rt, [r for _, r in refs if r is not None], "ko", label="reference (quasi-static)")
    for level in (mu, -mu):
        ax.axhline(level, color="0.4", ls="--", lw=0.8)
    ax.axvline(0.5, color="0.7", lw=0.8)
    ax.text(0.51, -mu * 0.9, "tip load starts", fontsize=8, color="0.4")
    ax.set(xlabel="t [s]", ylabel="T / N (+: friction away from the clamp)", title="friction_slide: stick, then sliding at |T/N| = mu",
           xlim=(0.3, 1.5), ylim=(-1.6 * mu, 1.6 * mu))
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main(sys.argv[1:])
