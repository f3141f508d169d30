"""Design: the supply pressure that gives a target tip angle [deg] or grasp contact force [N].

The supply ramps to P over the scenario's own ramp time and is held (constant after the ramp) to
the end. The pressure is found by root finding (`brentq`) on the static reference (the elastica
followed along the load path, `model.equilibrium`), then each requested backend is run at that
pressure; where one simulation is cheap, a secant iteration also finds the pressure that engine
would need. The spread of those pressures is the design uncertainty a simulator choice carries.
"""
from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field

import numpy as np

from trhbench import spec
from trhbench.physics.torque import ModelRangeError

QUANTITIES = {"tip_angle_deg": "tip angle [deg]", "contact_force_n": "contact force [N]"}
# brentq stops within this fraction of the scenario's own peak pressure: 0.01 % is far below the
# static reference's own error estimate (its load-path difference).
PRESSURE_XTOL = 1e-4
MAX_BRACKET_DOUBLINGS = 12  # bracket growth by doubling: 2^12 x the scenario's peak at most
SECANT_ITERATIONS = 8  # a secant on a smooth monotone response converges in 3-5; more means it does not
SLOPE_STEP = 0.01  # relative pressure step of the reference's slope (the secant's first step)
MAX_STEP = 0.5  # a secant step changes the pressure by at most this fraction: a flat response must not fling it


class DesignError(ValueError):
    """The target cannot be met (or bad input); the message says why."""


@dataclass
class Design:
    """The reference's answer and each engine's: pressures [Pa], quantities at them, rows."""

    scenario: str
    quantity: str
    target: float
    conditions: dict
    pressure_pa: float
    reference: dict
    engines: list = field(default_factory=list)
    reference_evaluations: int = 0

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def design_data(data: dict, depth=None, medium=None, supply=None) -> dict:
    """Raw scenario data with the working conditions replaced (None keeps the scenario's)."""
    out = copy.deepcopy(data)
    env, act = out.setdefault("environment", {}), out.setdefault("actuator", {})
    for table, key, value in ((env, "depth", depth), (env, "medium", medium), (act, "supply", supply)):
        if value is not None:
            table[key] = value
    return out


def ramp_time(scenario: spec.Scenario) -> float:
    """Time [s] the scenario's supply first reaches its peak: the design's ramp time."""
    times, values = scenario.actuator.pressure
    return float(times[int(np.argmax(values))]) or scenario.simulation.duration


def at_pressure(data: dict, source: str, pressure_pa: float) -> spec.Scenario:
    """The scenario with the supply ramped to `pressure_pa` [Pa] and held; SpecError if invalid."""
    base = spec.from_dict(data, source)
    if base.actuator.model not in ("flexor", "extensor"):
        raise DesignError(f"{base.id}: actuator model {base.actuator.model!r} has no supply pressure to design")
    out = copy.deepcopy(data)
    ramp, end = ramp_time(base), base.simulation.duration
    p = float(pressure_pa)
    held = ramp < end  # a ramp to the end has no hold
    out["actuator"]["pressure"] = {"times": [0.0, ramp, end] if held else [0.0, end],
                                   "values": [0.0, p, p] if held else [0.0, p]}
    return spec.from_dict(out, source)


def static_quantity(scenario: spec.Scenario, quantity: str) -> float:
    """The static reference's final tip angle [deg] or net contact force [N]."""
    from trhbench.reference import model

    shape = model.equilibrium(scenario, scenario.simulation.duration)
    return math.degrees(shape.tip_angle) if quantity == "tip_angle_deg" else float(np.linalg.norm(shape.contact_force))


class ReferenceRoot:
    """f(P) = static quantity at supply P [Pa] - target, bracketed and solved by brentq."""

    def __init__(self, data: dict, source: str, quantity: str, target: float):
        self.data, self.source, self.quantity, self.target = data, source, quantity, target
        self.evaluations = 0
        base = spec.from_dict(data, source)
        self.peak = max(abs(v) for v in base.actuator.pressure[1]) or 1e5
        from trhbench.physics.actuation import Actuation

        # below this supply the membrane sees no positive pressure: the finger does not move
        self.start = max(0.0, -Actuation(base).pressure_offset)

    def __call__(self, p: float) -> float:
        self.evaluations += 1
        return static_quantity(at_pressure(self.data, self.source, p), self.quantity) - self.target

    def bracket(self) -> tuple[float, float]:
        """[lo, hi] with f(lo) < 0 <= f(hi); the upper end grows by doubling, and is bisected back
        where the reference cannot resolve (ModelRangeError)."""
        lo, step = self.start, self.peak
        for _ in range(MAX_BRACKET_DOUBLINGS):
            hi = lo + step
            try:
                if self(hi) >= 0:
                    return lo, hi
                lo, step = hi, 2 * step
            except ModelRangeError as exc:
                return lo, self._resolvable(lo, hi, exc)
        raise DesignError(f"the static reference stays below {self.target:g} up to {lo / 1e3:.4g} kPa")

    def _resolvable(self, lo: float, hi: float, exc: Exception) -> float:
        """The lowest pressure in (lo, hi] found reaching the target before the reference fails."""
        for _ in range(MAX_BRACKET_DOUBLINGS):
            mid = (lo + hi) / 2
            try:
                if self(mid) >= 0:
                    return mid
                lo = mid
            except ModelRangeError:
                hi = mid
        raise DesignError(f"the static reference cannot resolve the load above {lo / 1e3:.4g} kPa "
                          f"before reaching {self.target:g}: {exc}")

    def solve(self) -> float:
        from scipy.optimize import brentq

        lo, hi = self.bracket()
        return float(brentq(self, lo, hi, xtol=PRESSURE_XTOL * self.peak))

    def slope(self, p: float) -> float:
        """d(quantity)/dP of the reference at p [unit/Pa] (forward difference)."""
        dp = SLOPE_STEP * max(p, self.peak)
        return (self(p + dp) - self(p)) / dp


def engine_quantity(scenario: spec.Scenario, backend: str, quantity: str, quick: bool) -> tuple[float | None, float]:
    """The backend's final tip angle [deg] or contact force [N] (None if it reports none), wall [s]."""
    from trhbench.metrics.core import tip_angle_series
    from trhbench.run.simulate import simulate

    t0 = time.perf_counter()
    trace = simulate(scenario, backend, quick=quick, times=[scenario.simulation.duration])
    last = trace.final
    if quantity == "tip_angle_deg":
        value = tip_angle_series([last])[0]
    else:
        value = None if last["contact_force_n"] is None else float(np.linalg.norm(last["contact_force_n"]))
    return value, time.perf_counter() - t0


def engine_row(root: ReferenceRoot, p_ref: float, backend: str, quick: bool, secant_budget_s: float,
               tol: float) -> dict:
    """One engine at the reference's pressure, and the pressure it needs (secant) when cheap."""
    from trhbench.backends import registry
    from trhbench.backends.base import Unsupported

    missing = registry.missing(backend)
    if missing:
        return {"backend": backend, "status": "skipped", "why": f"not installed: {', '.join(missing)}"}
    try:
        value, wall = engine_quantity(at_pressure(root.data, root.source, p_ref), backend, root.quantity, quick)
    except (Unsupported, FloatingPointError, ValueError, ModelRangeError) as exc:
        return {"backend": backend, "status": "unsupported" if isinstance(exc, Unsupported) else "failed",
                "why": str(exc)[:200]}
    row = {"backend": backend, "status": "ok", "quick": quick, "at_reference_pressure": value, "wall_s": wall,
           "simulations": 1, "pressure_pa": None, "why": ""}
    if value is None:
        return {**row, "status": "no_output", "why": "reports no contact force"}
    if wall > secant_budget_s:
        return {**row, "why": f"one simulation took {wall:.1f} s (> {secant_budget_s:g} s): no secant"}
    return {**row, **_secant(root, p_ref, value, backend, quick, tol)}


def _limited(p0: float, p1: float) -> float:
    """p1 [Pa] kept within MAX_STEP of p0 (a trust region on the secant step)."""
    return min(max(p1, p0 * (1 - MAX_STEP)), p0 * (1 + MAX_STEP))


def _secant(root: ReferenceRoot, p0: float, q0: float, backend: str, quick: bool, tol: float) -> dict:
    """Secant iteration on the engine's quantity - target, first step along the reference's slope."""
    f0 = q0 - root.target
    slope = root.slope(p0)
    if slope <= 0:
        return {"why": "the reference does not increase with pressure here: no secant"}
    p1, used, why = _limited(p0, p0 - f0 / slope), 1, ""
    for _ in range(SECANT_ITERATIONS):
        if abs(f0) <= tol:
            return {"pressure_pa": p0, "simulations": used, "converged": True}
        try:
            q1, _ = engine_quantity(at_pressure(root.data, root.source, p1), backend, root.quantity, quick)
        except (FloatingPointError, ValueError, ModelRangeError) as exc:
            # a step past what the engine (or the actuator model) can take: halve it and try again
            why, p1, used = f"secant step to {p1 / 1e3:.4g} kPa failed: {str(exc)[:120]}", (p0 + p1) / 2, used + 1
            continue
        used += 1
        f1 = (q1 or 0.0) - root.target
        if f1 == f0:
            break
        p0, f0, p1 = p1, f1, _limited(p1, p1 - f1 * (p1 - p0) / (f1 - f0))
    done = abs(f0) <= tol
    return {"pressure_pa": p0 if done else None, "simulations": used, "converged": done,
            "why": "" if done else why or f"secant did not reach {tol:g} in {SECANT_ITERATIONS} steps (last {f0:+.3g})"}


def design(scenario, quantity: str, target: float, *, depth=None, medium=None, supply=None, backends=(),
           quick: bool = False, secant_budget_s: float = 10.0, tol: float | None = None, progress=None) -> Design:
    """Supply pressure [Pa] giving `target` of `quantity` on the static reference, and each backend's answer.

    tol : accepted |quantity - target| of an engine's secant (default 1 % of the target)
    """
    from trhbench import reference
    from trhbench.studies.calibrate import load_raw

    if quantity not in QUANTITIES:
        raise DesignError(f"quantity {quantity!r}: expected one of {', '.join(QUANTITIES)}")
    if not (math.isfinite(target) and target > 0):
        raise DesignError(f"target {target!r}: expected a finite number > 0")
    raw, source = load_raw(scenario)
    data = design_data(raw, depth, medium, supply)
    root = ReferenceRoot(data, source, quantity, target)
    p_ref = root.solve()
    ref = reference.static(at_pressure(data, source, p_ref))
    base = spec.from_dict(data, source)
    out = Design(base.id, quantity, target, {"depth_m": base.environment.depth, "medium": base.environment.medium,
                 "supply": base.actuator.supply, "ramp_s": ramp_time(base), "duration_s": base.simulation.duration},
                 p_ref, {"value": ref.get(quantity), "error": (ref.get("error") or {}).get(quantity),
                         "contact": ref.get("contact"), "model": ref.get("model")})
    for name in backends:
        if progress:
            progress(f"{name}: at {p_ref / 1e3:.4g} kPa")
        out.engines.append(engine_row(root, p_ref, name, quick, secant_budget_s, tol or 0.01 * target))
    out.reference_evaluations = root.evaluations
    return out


def summary_lines(d: Design) -> list[str]:
    """The design as a readable table: the reference, then one line per engine."""
    unit = QUANTITIES[d.quantity]
    c = d.conditions
    out = [f"{d.scenario} at {c['depth_m']:g} m in {c['medium']}, {c['supply']} supply (ramp {c['ramp_s']:g} s, "
           f"held to {c['duration_s']:g} s): target {unit} = {d.target:g}",
           f"  static reference: {d.pressure_pa / 1e3:.4g} kPa gives {d.reference['value']:.4g}"
           + (f" (its error estimate {d.reference['error']:.2g})" if d.reference.get("error") is not None else ""),
           f"  {'backend':<15} {'at ' + format(d.pressure_pa / 1e3, '.4g') + ' kPa':>14} {'needs [kPa]':>12} {'vs ref':>8}  notes"]
    for r in d.engines:
        if r["status"] not in ("ok", "no_output"):
            out.append(f"  {r['backend']:<15} {r['status']}: {r['why']}")
            continue
        value = "—" if r["at_reference_pressure"] is None else f"{r['at_reference_pressure']:.4g}"
        need = r.get("pressure_pa")
        shown = "—" if need is None else f"{need / 1e3:.4g}"
        rel = "" if need is None else f"{100 * (need - d.pressure_pa) / d.pressure_pa:+.1f} %"
        out.append(f"  {r['backend']:<15} {value:>14} {shown:>12} {rel:>8}  {r.get('why', '')}")
    needs = [r["pressure_pa"] for r in d.engines if r.get("pressure_pa") is not None]
    if needs:
        out.append(f"  engines' pressures span {min(needs) / 1e3:.4g}–{max(needs) / 1e3:.4g} kPa "
                   f"(reference {d.pressure_pa / 1e3:.4g} kPa)")
    return out
