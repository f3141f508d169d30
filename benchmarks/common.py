"""Pieces the convergence benchmarks share: run a backend through trhbench.simulate, score it, format numbers.

Clock: the Trace's perf_counter times (setup = build, wall = inside advance only).
"""
from __future__ import annotations

import math

import numpy as np

from trhbench.simulate import Session, output_times


def session(name: str, sc, settings: dict, cls=None) -> Session:
    """A Session on backend `name` (or `cls`) for scenario `sc`: `with session(...) as run:`."""
    return Session(sc, name, settings, backend_class=cls, record="final")


def simulate(name: str, sc, settings: dict, until=None, cls=None):
    """Run in output intervals to `until` (default: the duration); returns the (closed) backend, its
    last observation, setup [s] and wall [s] from the Trace."""
    with session(name, sc, settings, cls) as run:
        for t in output_times(sc, until):
            run.step_to(float(t), observe=False)  # observed once, at the end, as the tables always were
        obs = run.backend.observe()
    return run.backend, obs, run.trace.setup_s, run.trace.wall_s


def errors(sc, obs, ref):
    """Tip-angle error [%], tip-position error [% of L], contact-force error [% of |F_ref|] or None."""
    tip = 100 * (obs.tip_angle_rad - ref.tip_angle) / abs(ref.tip_angle)
    pos = 100 * math.hypot(obs.x_m[-1] - ref.x[-1], obs.z_m[-1] - ref.z[-1]) / sc.finger.length
    force = None
    if sc.obstacles and np.linalg.norm(ref.contact_force) > 0:
        force = 100 * np.linalg.norm(obs.contact_force_n - ref.contact_force) / np.linalg.norm(ref.contact_force)
    return tip, pos, force


def order(h, e):
    """Observed orders log(e_i / e_{i+1}) / log(h_i / h_{i+1}) between successive resolutions."""
    return [math.log(abs(e[i]) / abs(e[i + 1])) / math.log(h[i] / h[i + 1]) if e[i] and e[i + 1] else float("nan")
            for i in range(len(e) - 1)]


def fmt(x, digits=3):
    """A number for a Markdown table; an em dash for None or NaN."""
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"
