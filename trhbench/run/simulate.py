"""The one way to run a case in-process: `simulate(scenario, backend) -> Trace`.

The worker (each case's child process), the tests and every benchmark script go through here, so
the time grid, the clock and the closing of engines are the same everywhere. One clock:
`time.perf_counter` (wall time); `setup_s` is the time of `build()` (model creation, engine import,
JIT), `wall_s` the time inside the `advance()` calls only, observations excluded, and `engine_s` the
part of it inside the engine's own step calls (each backend's `engine` clock).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from trhbench import spec


@dataclass
class Trace:
    """What one simulated case produced.

    frames : list of dict, one per output time — t_s [s], s_m, x_m, z_m [m], tip_angle_rad [rad] or
        None, contact_force_n (3,) [N] or None, and curvature_s_m [m] / curvature_1pm [1/m] where the
        engine reports its own curvature; with [[fingers]] or [[bodies]] also `fingers` (per finger:
        FINGER_KEYS) and `bodies` (per body: BODY_KEYS), the top-level fields then being finger 0's
        (docs/results-format.md)
    setup_s, wall_s : build time and stepping time [s] (perf_counter)
    engine_s : the part of wall_s inside the engine's own step calls [s]; the rest is adapter time
    steps : engine steps taken; notes : modelling choices the result must carry
    """

    backend: str
    settings: dict
    backend_version: str | None = None
    frames: list = field(default_factory=list)
    setup_s: float = 0.0
    wall_s: float = 0.0
    engine_s: float = 0.0
    steps: int = 0
    notes: list = field(default_factory=list)
    extra_metrics: dict = field(default_factory=dict)

    @property
    def t_s(self) -> np.ndarray:
        """Output times [s], shape (n,)."""
        return np.array([f["t_s"] for f in self.frames])

    @property
    def final(self) -> dict:
        """The last frame."""
        return self.frames[-1]

    @property
    def sim_time_s(self) -> float:
        """Simulated time covered [s]."""
        return float(self.frames[-1]["t_s"]) if self.frames else 0.0

    def timing(self) -> dict:
        """{wall_s, setup_s, sim_time_s, steps, engine_s}, the runtime inputs of the metrics."""
        return {"wall_s": self.wall_s, "setup_s": self.setup_s, "sim_time_s": self.sim_time_s, "steps": self.steps,
                "engine_s": self.engine_s}

    def to_dict(self) -> dict:
        return {"backend": self.backend, "settings": self.settings, "backend_version": self.backend_version,
                "frames": self.frames, **self.timing(), "notes": list(self.notes),
                "extra_metrics": self.extra_metrics}



def load(path) -> spec.Scenario:
    """A scenario file as a run reads it: `spec.load`, then each `[backends.NAME]` table checked
    against that backend's settings. SpecError names the file, field and expectation of each problem."""
    scenario = spec.load(path)
    check_backend_tables(scenario)
    return scenario


def check_backend_tables(scenario: spec.Scenario) -> None:
    """SpecError for a `[backends.NAME]` table of an unknown backend or with a bad setting."""
    from trhbench.backends import registry
    from trhbench.spec.fields import REQUIRED, Problems

    problems = Problems(scenario.source)
    for name, settings in scenario.backends.items():
        if name not in registry.BACKENDS:
            problems.add(f"backends.{name}", REQUIRED, f"unknown backend; expected one of {', '.join(registry.BACKENDS)}")
        else:
            registry.check_settings(name, settings, problems)
    if problems.lines:
        raise spec.SpecError(problems.lines)


def engine_settings(scenario: spec.Scenario, name: str, overrides: dict | None = None, quick: bool = False,
                    cls=None) -> dict:
    """Parsed settings: defaults < scenario's [backends.NAME] < quick settings < `overrides`.

    Raises ValueError naming each bad setting.
    """
    from trhbench.backends import registry
    from trhbench.spec.fields import Problems, parse_table

    cls = cls or registry.load_class(name)
    raw = dict(scenario.backends.get(name, {}))
    if quick:
        raw.update(cls.quick_settings)
    raw.update(overrides or {})
    problems = Problems(f"settings of {name}")
    settings = parse_table(raw, cls.settings_schema, f"backends.{name}", problems)
    if problems.lines:
        raise ValueError("; ".join(problems.lines))
    return settings


class Session:
    """A built backend being driven: `step_to(t)` advances and records a frame.

    `with Session(...) as run:` builds and, on exit, closes the engine. For benchmarks that need the
    live backend between steps (`run.backend`); `simulate` covers everything else.
    """

    def __init__(self, scenario, backend: str, settings: dict | None = None, *, quick: bool = False,
                 backend_class=None, record: str = "all"):
        from trhbench.backends import registry

        if record not in ("all", "final"):
            raise ValueError(f"record {record!r}: expected 'all' or 'final'")
        self.scenario = scenario if isinstance(scenario, spec.Scenario) else load(scenario)
        cls = backend_class or registry.load_class(backend)
        parsed = engine_settings(self.scenario, backend, settings, quick, cls)
        self.trace = Trace(backend, parsed)
        self.record, self.t = record, 0.0
        self.cls, self.backend = cls, cls(self.scenario, parsed)

    def build(self) -> "Session":
        """Build the engine's model (timed as setup) and record the t = 0 frame.

        Raises Unsupported first where the scenario needs physics the backend declares it lacks."""
        from trhbench.backends.base import check_supported

        check_supported(self.cls, self.scenario)
        t0 = time.perf_counter()
        self.backend.build()
        self.trace.setup_s = time.perf_counter() - t0
        if self.cls.friction_caveat and self.scenario.frictional:
            self.backend.notes.append(f"held friction: {self.cls.friction_caveat}")
        self.trace.backend_version = self.cls.version()  # after build: the engine's import counts as setup
        first = frame(0.0, self.backend.observe())
        _check_grasp_keys(self.scenario, first, self.trace.backend)
        self.trace.frames.append(first)
        return self

    def step_to(self, t_s: float, observe: bool = True) -> dict | None:
        """Advance to t_s [s]; returns the recorded frame (None with observe=False)."""
        e0 = self.backend.engine_s  # engine time spent in build() is setup, not stepping
        t0 = time.perf_counter()
        self.backend.advance(float(t_s))
        self.trace.wall_s += time.perf_counter() - t0
        self.trace.engine_s += self.backend.engine_s - e0
        self.t, self.trace.steps = float(t_s), self.backend.steps
        if not observe:
            return None
        f = frame(self.t, self.backend.observe())
        if self.record == "final" and len(self.trace.frames) > 1:
            self.trace.frames[-1] = f
        else:
            self.trace.frames.append(f)
        return f

    def close(self) -> Trace:
        """Close the engine; returns the trace with the backend's notes and extra metrics."""
        self.trace.notes = list(self.backend.notes)
        if self.trace.frames:  # only a built model has them
            try:
                self.trace.extra_metrics = dict(self.backend.extra_metrics())
            except Exception:  # a metric the engine cannot give must not hide the case's own outcome
                pass
        try:
            self.backend.close()
        except Exception:  # an engine that cannot close cleanly must not lose the trace
            pass
        return self.trace

    def __enter__(self) -> "Session":
        try:
            return self.build()
        except BaseException:
            self.close()  # a model that failed to build may still hold engine resources
            raise

    def __exit__(self, *exc) -> None:
        self.close()


def _check_grasp_keys(scenario: spec.Scenario, first: dict, backend: str) -> None:
    """TypeError unless a backend that took [[fingers]] or [[bodies]] reports every finger and body
    (Observation.fingers, .bodies), and one that did not reports neither."""
    placed = bool(scenario.fingers or scenario.bodies)
    want = {"fingers": len(scenario.all_fingers), "bodies": len(scenario.bodies)} if placed else {}
    got = {key: len(first[key]) for key in ("fingers", "bodies") if key in first}
    if got != want:
        raise TypeError(f"{backend}: observed {got or 'no fingers or bodies'}, expected {want or 'neither'} "
                        "(Observation.fingers and .bodies are given exactly for scenarios with [[fingers]] or [[bodies]])")


def simulate(scenario, backend: str, settings: dict | None = None, *, quick: bool = False,
             times=None, until: float | None = None, record: str = "all", backend_class=None) -> Trace:
    """Run one case in this process and return its Trace.

    scenario : a Scenario or a scenario file (name or path)
    backend : registry name; `backend_class` runs another class under that name (tests, plugins)
    settings : engine setting overrides (raw values, validated); quick : the backend's coarse settings
    times : output times [s] (default `spec.output_times(scenario, until)`); record : "all" frames, or
        "final" (t = 0 and the last, for long convergence runs)
    Raises `Unsupported` for physics the backend cannot model, ValueError for bad settings,
    FloatingPointError for a non-finite state; the engine is closed in every case.
    """
    with Session(scenario, backend, settings, quick=quick, backend_class=backend_class, record=record) as run:
        grid = spec.output_times(run.scenario, until) if times is None else np.asarray(times, float)
        for t in grid:
            run.step_to(float(t))
    return run.trace


def frame(t: float, obs) -> dict:
    """One observation as a plain record (lists of floats); raises FloatingPointError if not finite."""
    values = [np.asarray(a, float) for a in (obs.s_m, obs.x_m, obs.z_m)]
    force = None if obs.contact_force_n is None else np.asarray(obs.contact_force_n, float)
    finite = all(np.all(np.isfinite(v)) for v in values) and (force is None or np.all(np.isfinite(force)))
    if not finite or (obs.tip_angle_rad is not None and not np.isfinite(obs.tip_angle_rad)):
        raise FloatingPointError(f"non-finite state at t = {t:g} s")
    out = {"t_s": t, "s_m": values[0].tolist(), "x_m": values[1].tolist(), "z_m": values[2].tolist(),
           "tip_angle_rad": None if obs.tip_angle_rad is None else float(obs.tip_angle_rad),
           "contact_force_n": None if force is None else force.tolist()}
    if obs.curvature_1pm is not None:
        kappa = np.asarray(obs.curvature_1pm, float)
        if not np.all(np.isfinite(kappa)):
            raise FloatingPointError(f"non-finite curvature at t = {t:g} s")
        out["curvature_s_m"] = np.asarray(obs.curvature_s_m, float).tolist()
        out["curvature_1pm"] = kappa.tolist()
    if obs.fingers is not None:  # only with [[fingers]] or [[bodies]]: other frames keep their keys
        out["fingers"] = [_plain(t, f, FINGER_KEYS) for f in obs.fingers]
    if obs.bodies is not None:
        out["bodies"] = [_plain(t, b, BODY_KEYS) for b in obs.bodies]
    return out


FINGER_KEYS = ("s_m", "x_m", "z_m", "tip_angle_rad", "normal_force_n", "tangential_force_n")
BODY_KEYS = ("position_m", "rotation", "velocity_m_s")


def _plain(t: float, state, keys: tuple) -> dict:
    """A FingerState or BodyState as {key: list of floats, a float, or None}; FloatingPointError if not finite."""
    out = {}
    for key in keys:
        value = getattr(state, key)
        if value is None:
            out[key] = None
            continue
        array = np.asarray(value, float)
        if not np.all(np.isfinite(array)):
            raise FloatingPointError(f"non-finite {key} at t = {t:g} s")
        out[key] = float(array) if array.ndim == 0 else array.tolist()
    return out

