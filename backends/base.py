"""The backend protocol: build from a scenario, advance in time, observe, close.

A backend reports raw observations only (centreline, contact force, step count); every metric is
computed in `trhbench.metrics` the same way for all backends.
"""
from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import numpy as np

from trhbench import physics
from trhbench.spec import Scenario


class Unsupported(Exception):
    """The scenario needs physics this backend cannot model; the message says what and why."""


@dataclass
class Centreline:
    """A finger's centreline: rest arclength s_m and world x_m, z_m, shape (n,) [m], and its tip angle [rad] or None."""

    s_m: np.ndarray
    x_m: np.ndarray
    z_m: np.ndarray
    tip_angle_rad: float | None = None


@dataclass
class Observation(Centreline):
    """One sample of the simulated finger.

    s_m : ndarray, shape (n,) — rest arclength of the centreline points [m]
    x_m, z_m : ndarray, shape (n,) — centreline position in the world x–z plane [m]
    tip_angle_rad : float or None — tip tangent angle from +x, positive toward -z, when the engine
        has it (rigid links, rod frames); else metrics derive it from the centreline
    contact_force_n : ndarray, shape (3,), or None — net force of the finger on all obstacles,
        world frame [N]; None when the backend cannot measure it
    curvature_s_m, curvature_1pm : ndarray, shape (m,), or None — the engine's own discrete
        curvature where it has one (a chain: joint angle / spring length at each joint) [1/m];
        else metrics differentiate the centreline
    """

    contact_force_n: np.ndarray | None = None
    curvature_s_m: np.ndarray | None = None
    curvature_1pm: np.ndarray | None = None
    fingers: list | None = None  # FingerState per finger of Scenario.all_fingers: only with [[fingers]] or [[bodies]]
    bodies: list | None = None  # BodyState per [[bodies]]: only with [[fingers]] or [[bodies]]


@dataclass
class FingerState(Centreline):
    """One finger of a scenario with [[fingers]] or [[bodies]] (issue 30), world frame.

    s_m, x_m, z_m : ndarray, shape (n,) — rest arclength and centreline in the x–z plane [m]
    tip_angle_rad : float or None — from the finger's own direction to its tip tangent, positive
        toward its curl (metrics otherwise derive nothing for it)
    normal_force_n, tangential_force_n : ndarray, shape (3,), or None — net force of this finger on
        the free bodies, split at each contact point into its part along the contact normal and its
        friction part, each summed over the contacts [N], mean over the last advance(); None when the
        engine cannot measure it
    """

    normal_force_n: np.ndarray | None = None
    tangential_force_n: np.ndarray | None = None


@dataclass
class BodyState:
    """One free body ([[bodies]]), world frame.

    position_m : ndarray, shape (3,) — centre [m]
    rotation : ndarray, shape (3,) — orientation from the world axes as a rotation vector (axis times
        angle [rad]), as the spec gives it at t = 0
    velocity_m_s : ndarray, shape (3,), or None — centre velocity [m/s]; None for a quasi-static engine
    """

    position_m: np.ndarray
    rotation: np.ndarray
    velocity_m_s: np.ndarray | None = None


class EngineClock:
    """Wall time spent inside the engine's own calls [s] (perf_counter): `with clock:` around each.

    `with clock.outside():` inside a timed call (a Python callback the engine makes, e.g. Exudyn's
    pre-step function) takes that part back out. A `with` costs about 1 us, so per-step loops of
    fast engines time each call with a perf_counter pair in locals (~0.3 us) and add the sum to `s`.
    """

    __slots__ = ("s", "_t0")

    def __init__(self):
        self.s, self._t0 = 0.0, 0.0

    def __enter__(self) -> "EngineClock":
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc) -> None:
        self.s += time.perf_counter() - self._t0

    def outside(self) -> "_Outside":
        """A new reusable context whose wall time is subtracted from `s` (adapter code called from the engine)."""
        return _Outside(self)


class _Outside:
    """Subtracts its own wall time from an EngineClock (reusable, not re-entrant)."""

    __slots__ = ("clock", "_t0")

    def __init__(self, clock: EngineClock):
        self.clock, self._t0 = clock, 0.0

    def __enter__(self) -> "_Outside":
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc) -> None:
        self.clock.s -= time.perf_counter() - self._t0



# the metrics a validation claim may bound, by the short names `claims` takes
CLAIM_METRICS = {"tip": ("tip_angle_error_pct",), "force": ("contact_force_error_pct",),
                 "traj": ("traj_rms_error_pct", "traj_max_dev_deg")}


def claims(**by_metric: dict) -> dict:
    """`validation_claims` ({family: {metric: bound}}) from {short metric: {family: bound}}: tip and
    force [%]; traj a pair (trajectory RMS [%], largest deviation [deg])."""
    unknown = sorted(set(by_metric) - set(CLAIM_METRICS))
    if unknown:
        raise TypeError(f"claims: unknown metric {', '.join(unknown)}; expected one of {', '.join(CLAIM_METRICS)}")
    out: dict = {}
    for short, bounds in by_metric.items():
        for family, bound in bounds.items():
            bound = bound if isinstance(bound, tuple) else (bound,)
            if len(bound) != len(CLAIM_METRICS[short]):
                raise TypeError(f"claims: {short}={family} takes {len(CLAIM_METRICS[short])} bound(s), got {bound}")
            out.setdefault(family, {}).update(zip(CLAIM_METRICS[short], bound))
    return out


def fit_step(dt_s: float, interval_s: float) -> float:
    """The step to take [s]: `dt_s` where it divides the output interval `interval_s` (to 1e-9),
    else interval_s / n, the largest such step below dt_s, so that every output time is a step."""
    n = interval_s / dt_s
    if abs(n - round(n)) <= 1e-9 * n and round(n) >= 1:
        return dt_s  # unchanged to the bit: results of fitting steps stay identical
    return interval_s / math.ceil(n - 1e-9)


class Backend:
    """Base class: subclasses set `requires`, `settings_schema`, `quick_settings`, their capabilities
    (`models_*`, `reports_contact_force`, `quasi_static`), the `contract` they claim, and override
    the hooks.

    `settings` arrive parsed (SI floats) with defaults filled in. `steps` counts engine steps;
    `notes` collects modelling choices and estimates that the result must carry. `engine` (an
    EngineClock) times the engine's own step calls, which each backend wraps: `with self.engine:`;
    `engine_s` is its total [s], the rest of `advance()` is adapter time. `step_s` is the fixed
    step a time-stepping backend takes [s] (None otherwise); `fitted_step` sets it.

    Capabilities: True (modelled), False (not modelled: a scenario that needs it is `unsupported`,
    see `unsupported_reason`), None (not declared: the backend decides in build()). `why_not` maps a
    capability name to the engine's reason, appended to the uniform message. A `models_*` or
    `reports_*` attribute or a `why_not` key outside DECLARED is a TypeError when the class is made.
    """

    requires: tuple[str, ...] = ()
    settings_schema: dict = {}
    quick_settings: dict = {}

    quasi_static: bool | None = None  # equilibria only: drag and added mass vanish and are not needed
    models_drag: bool | None = None  # quadratic normal drag in a dense medium
    models_added_mass: bool | None = None  # added mass of normal motion in a dense medium
    models_buoyancy: bool | None = None  # weight minus the displaced fluid's
    models_obstacles: bool | None = None  # contact with box obstacles
    models_friction: bool | None = None  # Coulomb friction on the obstacles
    models_out_of_plane_gravity: bool | None = None  # gravity with a y component (3-D bending)
    # Contact geometry from [finger]: declared False here, so a backend that has not been taught the
    # field refuses it rather than silently modelling the default (a rounded end, the own thickness).
    models_square_tip: bool = False
    models_contact_thickness: bool = False
    models_point_loads: bool = False  # [[loads]]: dead and follower forces at an arclength
    # [[fingers]] and [[bodies]] (issue 30): False here, so that no backend simulates the single
    # [finger] for a scenario of placed fingers or free bodies; an adapter that builds them says True.
    models_several_fingers: bool = False
    models_free_bodies: bool = False
    reports_contact_force: bool | None = None  # net force on the obstacles (else None: no force metrics)
    # no process-wide engine state: several cases may run one after another in one worker process
    # (`bench run/sweep --batch`, default batches for such backends); False keeps one process per case
    batch_safe: bool = False
    why_not: dict = {}
    # `bench validate` (trhbench.studies.families): the declared bound on the 90th percentile of each scored
    # |metric| per family, {family: {metric: bound}}, measured at the defaults and stated where the
    # claim was measured; and, for an engine too slow for every case, the cases it runs per family
    validation_claims: dict = {}
    validation_unsupported: dict = {}  # {family: the measured reason it cannot meet a useful claim}
    validation_subset: int | None = None
    # the engine's measured limit on held Coulomb friction, a note on every row with a frictional
    # obstacle ("" where its held grasp keeps the reference's force: benchmarks/friction_creep.py)
    friction_caveat: str = ""
    # the physics contract the class claims, {check: [case, ...]}: the cases and bounds that
    # trhbench.testing.check_backend runs it on (the terms: trhbench.backends.contract_cases)
    contract: dict = {}

    def __init_subclass__(cls, **kwargs):
        """TypeError for a capability declared under a name the harness does not know (a misspelt
        `models_frction = True` would otherwise be an attribute nobody reads)."""
        super().__init_subclass__(**kwargs)
        unknown = [name for name in vars(cls) if name.startswith(("models_", "reports_")) and name not in DECLARED]
        unknown += [f"why_not[{name!r}]" for name in vars(cls).get("why_not", {}) if name not in DECLARED]
        if unknown:
            raise TypeError(f"{cls.__qualname__} declares unknown capabilities: {', '.join(unknown)}; "
                            f"the known ones are {', '.join(DECLARED)}")

    def __init__(self, scenario: Scenario, settings: dict):
        self.scenario = scenario
        self.settings = settings
        self.steps = 0
        self.notes: list[str] = []
        self.engine = EngineClock()
        self.step_s: float | None = None

    @property
    def engine_s(self) -> float:
        """Wall time inside the engine's own calls so far [s]."""
        return self.engine.s

    def note_adapter_physics(self, what: str) -> None:
        """The one note saying which physics trhbench computes itself because the engine lacks it."""
        self.notes.append(f"computed by trhbench, not the engine: {what} (adapter time, outside engine_s)")

    def adapter_callback(self, fn):
        """`fn` for the engine to call back (user functions inside its solve), its time counted as adapter."""
        outside = self.engine.outside()

        @functools.wraps(fn)
        def timed(*args):
            with outside:
                return fn(*args)

        return timed

    def fitted_step(self, dt_s: float, what: str = "dt") -> float:
        """`fit_step(dt_s, output interval)` [s], kept as `step_s`; a changed step gets a note."""
        interval = self.scenario.simulation.output_interval
        self.step_s = fit_step(dt_s, interval)
        if self.step_s != dt_s:
            self.notes.append(f"{what} shortened from {dt_s:.4g} s to {self.step_s:.4g} s: a whole number of "
                              f"steps per output interval ({interval:g} s)")
        return self.step_s

    @classmethod
    def version(cls) -> str:
        """Version of the engine behind this backend."""
        return "n/a"

    @classmethod
    def missing(cls) -> list[str]:
        """What the machine lacks beyond the `requires` packages (a solver executable), for `bench list`."""
        return []

    def extra_metrics(self) -> dict:
        """Backend-specific figures of a built model that join the record's metrics, {name: value}."""
        return {}

    def build(self) -> None:
        """Create the model (timed as setup); raise Unsupported for physics it cannot model."""

    def advance(self, t_s: float) -> None:
        """Advance the simulation to time t_s [s] (a static backend solves at the load of t_s)."""
        raise NotImplementedError

    def observe(self) -> Observation:
        """The current state."""
        raise NotImplementedError

    def close(self) -> None:
        """Release engine resources."""

    def bare_step(self):
        """A function that takes one of the engine's own steps on the built model with none of the
        adapter's per-step work (actuator, fluid loads, state reads), for timing the adapter against
        the engine (`trhbench.studies.convergence.adapter_vs_bare`); None where the engine offers none.

        Preparing it may change the model's state: call it after the run, not between steps."""
        return None


CAPABILITIES = {  # attribute: what the scenario needs, in the uniform message
    "models_drag": "fluid drag",
    "models_added_mass": "added mass",
    "models_buoyancy": "buoyancy",
    "models_obstacles": "obstacles",
    "models_friction": "friction on the obstacles",
    "models_out_of_plane_gravity": "gravity out of the x–z plane",
    "models_square_tip": "a square tip (finger.tip)",
    "models_contact_thickness": "a contact thickness other than the finger's thickness",
    "models_point_loads": "point loads ([[loads]])",
    "models_several_fingers": "placed fingers ([[fingers]])",
    "models_free_bodies": "free bodies ([[bodies]])",
}
# The reason of a capability no adapter has yet, where a class gives none of its own in `why_not`.
NOT_BUILT_YET = dict.fromkeys(("models_several_fingers", "models_free_bodies"),
                              "its adapter builds one [finger], no bodies")
DECLARED = ("quasi_static", *CAPABILITIES, "reports_contact_force")  # every capability a class may declare


class RodEngine(Backend):
    """The capabilities the dynamic rod, beam and chain engines share: drag, added mass and
    buoyancy; box obstacles with Coulomb friction and their net contact force; the contact envelope
    (finger.contact_thickness); point loads. Planar (no out-of-plane gravity) unless a subclass says
    otherwise; each subclass's docstring says how its engine models them."""

    quasi_static = models_out_of_plane_gravity = False
    models_drag = models_added_mass = models_buoyancy = True
    models_obstacles = models_friction = reports_contact_force = True
    models_contact_thickness = models_point_loads = True



def needed_capabilities(cls, scenario: Scenario) -> list[str]:
    """The capability attributes (CAPABILITIES keys) that `scenario` needs of backend class `cls`."""
    env, boxes = scenario.environment, physics.in_plane_boxes(scenario)
    needs = {"models_buoyancy": env.fluid_density > 0, "models_obstacles": bool(boxes),
             "models_friction": any(b.friction > 0 for b in boxes),
             "models_out_of_plane_gravity": physics.has_out_of_plane_gravity(scenario),
             "models_square_tip": bool(boxes) and scenario.finger.tip == "square",
             "models_contact_thickness": bool(boxes) and not scenario.finger.own_contact_thickness,
             "models_point_loads": bool(scenario.loads),
             "models_several_fingers": bool(scenario.fingers), "models_free_bodies": bool(scenario.bodies)}
    dense = scenario.fluid_loads_matter and cls.quasi_static is not True  # they vanish at equilibrium
    needs["models_drag"] = needs["models_added_mass"] = dense
    return [name for name in CAPABILITIES if needs[name]]


def unsupported_reason(cls, scenario: Scenario) -> str | None:
    """Why backend class `cls` cannot run `scenario` (a capability it declares False), else None."""
    if not any(getattr(cls, name, None) is False for name in CAPABILITIES):
        return None  # nothing declared missing: the scenario need not be read
    lacking = [name for name in needed_capabilities(cls, scenario) if getattr(cls, name, None) is False]
    if not lacking:
        return None
    names = [CAPABILITIES[name] for name in lacking]
    what = " and ".join([", ".join(names[:-1]), names[-1]] if len(names) > 1 else names)
    why = [cls.why_not.get(name, NOT_BUILT_YET.get(name)) for name in lacking]
    why = [w for w in why if w]
    return f"the scenario needs {what}, which this backend does not model" + "".join(f" ({w})" for w in dict.fromkeys(why))


def check_supported(cls, scenario: Scenario) -> None:
    """Raise Unsupported when backend class `cls` lacks a capability `scenario` needs."""
    reason = unsupported_reason(cls, scenario)
    if reason:
        raise Unsupported(reason)


def capability_table(classes: dict) -> str:
    """Markdown table of the declared capabilities of {name: backend class} (yes / no / -)."""
    cols = DECLARED
    mark = {True: "yes", False: "no", None: "-"}
    lines = ["| backend | " + " | ".join(c.replace("models_", "").replace("_", " ") for c in cols) + " |",
             "|---" * (len(cols) + 1) + "|"]
    lines += [f"| {name} | " + " | ".join(mark[getattr(cls, c, None)] for c in cols) + " |"
              for name, cls in classes.items()]
    return "\n".join(lines)
