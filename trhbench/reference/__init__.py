"""References: what every engine is scored against, each with its own error estimate.

A scenario has two references, each offering the final state and the state at any output time:
- `static`: the planar elastica at the load of time t, followed along the load path
  (`model.equilibrium`); scores the state the finger comes to rest in;
- `dynamic`: the converged planar Kirchhoff rod in time (`trhbench.reference.dynamics`), with inertia,
  damping, drag and added mass; scores the motion.

A scenario with [[fingers]] or [[bodies]] has the pinch reference as its static part
(`trhbench.reference.pinch`: two mirrored fingers holding a box; anything else is a `problem`, its
rows a cross-engine comparison) and no dynamic part yet.

Both are plain dicts once computed (`static(scenario)`, `dynamic(scenario)`), so that each is
computed once per scenario in an isolated process with a timeout (`trhbench.run.runner.reference_for`
joins them), cached on disk by spec hash, stored in results.json and read back without
recomputation.
"""
from __future__ import annotations

import math

import numpy as np

from trhbench import physics
from trhbench.physics.torque import ModelRangeError
from trhbench.reference import model
from trhbench.spec import Scenario

VERSION = 5  # bump when a reference's numerics change: cached references of older versions are recomputed
STATIC_MODEL = "planar elastica (solve_bvp), load-path continuation"
DISCRETE_MODEL = "discrete elastica with unilateral contact (trhbench.reference.contact), load-path continuation"
COARSE_PATH = 20  # load steps of the coarser continuation that bounds the static reference's path error


def static(scenario: Scenario) -> dict:
    """The static reference as a dict: final state, contact, and the error estimate [deg, N]."""
    if scenario.fingers or scenario.bodies:
        from trhbench.reference import pinch

        return pinch.static(scenario)
    t_end = scenario.simulation.duration
    try:
        fine, contacts = _final_with_contacts(scenario, t_end)
        coarse = model.equilibrium(scenario, t_end, n_path=COARSE_PATH)
    except ModelRangeError as exc:
        return {"problem": str(exc)}
    force = float(np.linalg.norm(fine.contact_force))
    error = {"tip_angle_deg": abs(math.degrees(fine.tip_angle - coarse.tip_angle)),
             "contact_force_n": abs(force - float(np.linalg.norm(coarse.contact_force))),
             "how": f"difference from a {COARSE_PATH}-step load path (the reference uses 40); solve_bvp tol 1e-8"}
    discrete = "(discrete elastica" in fine.contact or bool(scenario.loads)  # contact, or point loads
    if discrete:  # the two error sources add: load path, and segments
        extra = _discretisation_error(scenario, t_end)
        error = {k: error[k] + extra[k] if k != "how" else extra[k] for k in error}
    return {"tip_angle_deg": math.degrees(fine.tip_angle), "contact_force_n": force, "contact": fine.contact,
            "model": DISCRETE_MODEL if discrete else STATIC_MODEL, "error": error,
            **components(fine.contact_force, contacts),
            "shape": {"s_m": fine.s.tolist(), "x_m": fine.x.tolist(), "z_m": fine.z.tolist(),
                      "curvature_1pm": fine.curvature.tolist()}}


def _final_with_contacts(scenario: Scenario, t_end: float):
    """model.equilibrium's load path, keeping the final contacts' forces (QuasiStatic.contacts)."""
    knots = [k for k in physics.schedule_knots(scenario) if k < t_end]
    path = model.QuasiStatic(scenario)
    for t in np.union1d(np.linspace(0.0, t_end, 41), knots):
        shape = path.step(float(t))
    return shape, path.contacts()


def components(net, contacts: list[dict]) -> dict:
    """The net force on the obstacles [N] split along the contact normal: the force-weighted mean
    of the contacts' unit normals into the obstacles, sum N_i n_i / |sum N_i n_i| (world frame);
    the tangent is that normal turned +90 deg about +y, (n_z, 0, -n_x). Also each contact's forces."""
    pushed = sum((c["normal_force_n"] * np.asarray(c["normal"]) for c in contacts), np.zeros(3))
    if not np.linalg.norm(pushed) > 0:
        return {"contact_normal": None, "contact_normal_force_n": None, "contact_tangential_force_n": None,
                "contacts": contacts}
    n = pushed / np.linalg.norm(pushed)
    net = np.asarray(net, float)
    return {"contact_normal": n.tolist(), "contact_normal_force_n": float(net @ n),
            "contact_tangential_force_n": float(net @ np.array([n[2], 0.0, -n[0]])), "contacts": contacts}


def _discretisation_error(scenario: Scenario, t_end: float) -> dict:
    """The contact solver's N vs 2N Richardson estimate, added to the load-path difference."""
    from trhbench.reference import contact

    est = contact.discretisation_error(scenario, t_end)
    return {"tip_angle_deg": abs(math.degrees(est["tip_angle"]["error_N"])),
            "contact_force_n": abs(est["force"]["error_N"]),
            "how": "Richardson estimate from N and 2N segments (second order), and the load-path difference"}


def dynamic(scenario: Scenario) -> dict:
    """The dynamic reference as a dict: tip-angle history at the output times, its error [deg]."""
    from trhbench.reference.dynamics import dynamic_reference
    from trhbench.spec import output_times

    if scenario.fingers or scenario.bodies:
        return {"problem": "no dynamic reference for placed fingers or free bodies yet (issue 30: the pinch "
                           "has a static reference only); the transient is a cross-engine comparison"}
    times = np.concatenate([[0.0], output_times(scenario)])
    try:
        sol = dynamic_reference(scenario, times)
    except ModelRangeError as exc:
        return {"problem": str(exc)}
    return {"t_s": times.tolist(), "tip_angle_deg": np.degrees(sol.tip_angle_rad).tolist(),
            "error_deg": float(sol.error_deg), "info": _plain(sol.info)}


def _plain(info: dict) -> dict:
    """JSON-safe copy of a solver info dict (numbers, strings, lists)."""
    out = {}
    for k, v in info.items():
        if isinstance(v, (np.floating, np.integer)):
            v = v.item()
        out[k] = v if isinstance(v, (int, float, str, bool, list, type(None))) else str(v)
    return out


def _stored(key: str, doc: str) -> property:
    """A read-only property: the reference dict's value at `key` (None where it has none)."""
    return property(lambda self: self.data.get(key), doc=doc)


class Reference:
    """Read access to a computed reference dict (as stored in results.json)."""

    tip_angle_deg = _stored("tip_angle_deg", "Final tip angle of the static reference [deg].")
    contact_force_n = _stored("contact_force_n", "Final net contact force of the static reference [N].")
    contact_normal_force_n = _stored("contact_normal_force_n", "Final net contact force along the contact normal [N].")
    contact_tangential_force_n = _stored("contact_tangential_force_n",
                                         "Final net contact force along the contact tangent (n_z, 0, -n_x) [N].")
    pinch = _stored("pinch", "The pinch reference's own figures (trhbench.reference.pinch: held, drop_m, "
                             "fingers, the holding limits), or None.")

    def __init__(self, data: dict | None):
        self.data = data or {"problem": "no reference computed"}
        self.problem = self.data.get("problem", "")
        dyn = self.data.get("dynamic") or {"problem": "no dynamic reference computed"}
        self.dynamic_problem = dyn.get("problem", "")
        self._dyn = None if self.dynamic_problem else dyn

    @property
    def contact_normal(self) -> np.ndarray | None:
        """Unit contact normal into the obstacles, world (x, y, z) (force-weighted mean; `components`)."""
        n = self.data.get("contact_normal")
        return None if n is None else np.asarray(n, float)

    @property
    def shape(self) -> dict | None:
        """Final centreline {s_m, x_m, z_m, curvature_1pm} of the static reference, as arrays."""
        sh = self.data.get("shape")
        return None if sh is None else {k: np.asarray(v, float) for k, v in sh.items()}

    @property
    def has_dynamic(self) -> bool:
        return self._dyn is not None

    @property
    def largest_tip_angle_deg(self) -> float:
        """Largest |tip angle| of the dynamic reference over the run [deg]."""
        if self._dyn is None:
            raise LookupError(f"no dynamic reference: {self.dynamic_problem}")
        values = [abs(v) for v in self._dyn["tip_angle_deg"] if v is not None and math.isfinite(v)]
        return max(values, default=0.0)

    def tip_angle_at(self, t_s) -> np.ndarray:
        """Dynamic reference tip angle [deg] at times t_s [s] (linear between output times)."""
        if self._dyn is None:
            raise LookupError(f"no dynamic reference: {self.dynamic_problem}")
        return np.interp(np.asarray(t_s, float), self._dyn["t_s"], self._dyn["tip_angle_deg"])
