"""drake_fem: mesh refinement and time step on the arc, the adapter against Drake's bare step, and the
cost of each shipped scenario at the defaults. Prints the Markdown tables of docs/backends/drake.md.

    .venv/bin/python benchmarks/drake_convergence.py     # about 3 minutes on 2 cores
"""
from __future__ import annotations

import math
import time

from trhbench import spec
from trhbench.backends import registry
from trhbench.backends.base import Unsupported
from trhbench.reference import model
from trhbench.run.simulate import Session, simulate

SHAPES = ((10, 1, 1), (20, 1, 2), (40, 1, 2), (40, 1, 4), (40, 2, 4), (80, 1, 4), (40, 1, 6))
STEPS = (1e-3, 2e-3, 5e-3, 1e-2, 2e-2)
SHIPPED = ("fold_inflation", "grasp_cube", "grasp_cube_friction", "wrap_edge", "underwater_drag",
           "underwater_release", "grasp_cube_underwater")


def arc_scenario():
    """5 mN*m from t = 0, gravity off, critically damped, 0.6 s (settled)."""
    return spec.from_dict({"id": "drake_arc-v1", "finger": {"damping_ratio": 1.0},
                           "actuator": {"model": "constant_moment", "moment": "5 mN*m"},
                           "environment": {"gravity": [0, 0, 0]},
                           "simulation": {"duration": "0.6 s", "output_interval": "0.1 s"}})


def arc(settings: dict):
    """(tip angle / (M L / EI), stepping wall [s], engine share) for `settings`."""
    sc = arc_scenario()
    trace = simulate(sc, "drake_fem", settings)
    ratio = trace.final["tip_angle_rad"] / model.uniform_moment_tip_angle(sc, sc.simulation.duration)
    return ratio, trace.wall_s, trace.engine_s / trace.wall_s


def shape_settings(shape) -> dict:
    return dict(zip(("elements_length", "elements_width", "elements_thickness"), shape))


def refinement() -> str:
    lines = ["| mesh | tets | θ / (M L/EI) | wall for 0.6 s [s] |", "|---|---|---|---|"]
    for shape in SHAPES:
        ratio, wall, _ = arc(shape_settings(shape))
        lines.append(f"| {'x'.join(map(str, shape))} | {6 * math.prod(shape)} | {ratio:.3f} | {wall:.1f} |")
    return "\n".join(lines)


def time_steps() -> str:
    lines = ["| dt [ms] | θ / (M L/EI) on 20x1x2 | vs dt = 1 ms | wall [s] |", "|---|---|---|---|"]
    first = None
    for dt in STEPS:
        ratio, wall, _ = arc({**shape_settings((20, 1, 2)), "dt": dt})
        first = first or ratio
        lines.append(f"| {dt * 1e3:g} | {ratio:.4f} | {100 * (ratio / first - 1):+.1f} % | {wall:.1f} |")
    return "\n".join(lines)


def bare_step(settings: dict, duration: float = 0.6) -> tuple[float, float]:
    """(adapter advance wall [s], bare AdvanceTo-loop wall [s]) on the same model and steps."""
    cls, sc = registry.load_class("drake_fem"), arc_scenario()
    parsed = registry.check_settings("drake_fem", settings, [])
    with Session(sc, "drake_fem", settings) as run:  # the adapter: one advance() to the end, timed by the Session
        run.step_to(duration, observe=False)
        adapter, steps = run.trace.wall_s, run.backend.steps
    bare = cls(sc, parsed)
    bare.build()
    bare._apply_couple(0.0)  # fixed once: the constant moment needs no update
    t0 = time.perf_counter()
    for k in range(1, steps + 1):
        bare.simulator.AdvanceTo(k * bare.dt)
    return adapter, time.perf_counter() - t0


def overhead() -> str:
    lines = ["| mesh | steps | adapter advance [s] | bare AdvanceTo loop [s] | overhead |", "|---|---|---|---|---|"]
    for shape in ((20, 1, 2), (40, 1, 4)):
        adapter, bare = bare_step(shape_settings(shape))
        lines.append(f"| {'x'.join(map(str, shape))} | 120 | {adapter:.2f} | {bare:.2f} | {100 * (adapter / bare - 1):+.0f} % |")
    return "\n".join(lines)


def shipped() -> str:
    lines = ["| scenario | tip [deg] | contact force [N] | setup [s] | stepping [s] | steps |", "|---|---|---|---|---|---|"]
    for name in SHIPPED:
        sc = spec.load(spec.resolve(name))
        try:
            trace = simulate(sc, "drake_fem", {})
        except Unsupported as exc:
            lines.append(f"| {name} | unsupported: {exc} | | | | |")
            continue
        f = trace.final
        force = "—" if f["contact_force_n"] is None else ", ".join(f"{v:.3g}" for v in f["contact_force_n"])
        lines.append(f"| {name} | {math.degrees(f['tip_angle_rad']):.1f} | {force} | {trace.setup_s:.1f} | "
                     f"{trace.wall_s:.1f} | {trace.steps} |")
    return "\n".join(lines)


if __name__ == "__main__":
    for title, fn in (("refinement", refinement), ("time step", time_steps), ("adapter", overhead),
                      ("shipped", shipped)):
        print(f"\n### {title}\n\n{fn()}", flush=True)
