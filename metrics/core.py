"""Final-state metrics against the analytic reference, and runtime metrics.

The reference is the planar elastica at the final load, followed along the load path
(`trhbench.model.equilibrium`): a static equilibrium, so scenarios hold their final load long
enough for dynamic engines to settle.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from trhbench import model
from trhbench.spec import Scenario
from trhbench.torque import ModelRangeError

METRIC_NAMES = (
    "tip_angle_deg", "tip_angle_ref_deg", "tip_angle_error_pct", "curvature_error_rel",
    "tip_position_error_rel", "contact_force_n", "contact_force_ref_n", "contact_force_error_pct",
    "wall_s", "setup_s", "sim_time_s", "steps", "realtime_factor",
)


@dataclass(frozen=True)
class Reference:
    """Reference final state of a scenario, or why there is none (`problem`)."""

    shape: model.Shape | None
    problem: str = ""

    @property
    def tip_angle_deg(self):
        return None if self.shape is None else math.degrees(self.shape.tip_angle)

    @property
    def contact_force_n(self):
        return None if self.shape is None else float(np.linalg.norm(self.shape.contact_force))

    def to_dict(self) -> dict:
        if self.shape is None:
            return {"problem": self.problem}
        sh = self.shape
        return {"tip_angle_deg": self.tip_angle_deg, "contact_force_n": self.contact_force_n,
                "contact": sh.contact, "model": "planar elastica (solve_bvp), load-path continuation",
                "shape": {"s_m": sh.s.tolist(), "x_m": sh.x.tolist(), "z_m": sh.z.tolist(),
                          "curvature_1pm": sh.curvature.tolist()}}


@functools.lru_cache(maxsize=64)
def _reference_cached(scenario: Scenario) -> Reference:
    try:
        return Reference(model.equilibrium(scenario, scenario.simulation.duration))
    except ModelRangeError as exc:
        return Reference(None, str(exc))


def reference(scenario: Scenario) -> Reference:
    """The scenario's reference final state (cached per scenario)."""
    return _reference_cached(scenario)


def _segment_angles(x, z) -> np.ndarray:
    """Unwrapped tangent angles of the centreline segments [rad], positive toward -z."""
    return np.unwrap(np.arctan2(-np.diff(z), np.diff(x)))


def tip_angle_from_centreline(x, z) -> float:
    """Tip tangent angle [rad] from centreline points, second order in the spacing.

    Extrapolates the last two segment angles (taken at segment midpoints) to the tip.
    """
    phi = _segment_angles(np.asarray(x, float), np.asarray(z, float))
    if phi.size < 2:
        return float(phi[-1])
    ds = np.hypot(np.diff(x), np.diff(z))
    slope = (phi[-1] - phi[-2]) / ((ds[-1] + ds[-2]) / 2)
    return float(phi[-1] + slope * ds[-1] / 2)


def curvature_profile(x, z) -> tuple[np.ndarray, np.ndarray]:
    """Curvature at interior centreline points: (arclength [m], kappa [1/m])."""
    x, z = np.asarray(x, float), np.asarray(z, float)
    phi = _segment_angles(x, z)
    ds = np.hypot(np.diff(x), np.diff(z))
    s = np.concatenate([[0.0], np.cumsum(ds)])
    kappa = np.diff(phi) / ((ds[1:] + ds[:-1]) / 2)
    return s[1:-1], kappa


def circle_fit(x, z) -> tuple[float, float]:
    """Least-squares circle through centreline points (Kasa fit): radius [m] and the largest distance
    of a point from it [m]."""
    x, z = np.asarray(x, float), np.asarray(z, float)
    cx, cz, c = np.linalg.lstsq(np.column_stack([x, z, np.ones_like(x)]), x**2 + z**2, rcond=None)[0]
    r = math.sqrt(c + cx**2 / 4 + cz**2 / 4)
    return r, float(np.abs(np.hypot(x - cx / 2, z - cz / 2) - r).max())


def _pct(value, ref):
    if value is None or ref is None or abs(ref) < 1e-12:
        return None
    return 100.0 * (value - ref) / abs(ref)


def final_curvature(frame: dict) -> tuple[np.ndarray, np.ndarray]:
    """(arclength [m], curvature [1/m]) of a recorded frame: the engine's own discrete curvature
    when it reported one, else differentiated from the centreline."""
    if frame.get("curvature_1pm") is not None:
        return np.asarray(frame["curvature_s_m"], float), np.asarray(frame["curvature_1pm"], float)
    return curvature_profile(frame["x_m"], frame["z_m"])


def shape_metrics(ref: Reference, x, z, tip_angle_rad, length: float, curvature=None) -> dict:
    """Tip angle, curvature and tip position of a final centreline against the reference.

    curvature : (s [m], kappa [1/m]) or None to differentiate the centreline
    """
    tip = tip_angle_rad if tip_angle_rad is not None else tip_angle_from_centreline(x, z)
    out = {"tip_angle_deg": math.degrees(tip), "tip_angle_ref_deg": ref.tip_angle_deg}
    out["tip_angle_error_pct"] = _pct(out["tip_angle_deg"], ref.tip_angle_deg)
    out["curvature_error_rel"] = out["tip_position_error_rel"] = None
    if ref.shape is None or len(x) < 3:
        return out
    s, kappa = curvature if curvature is not None else curvature_profile(x, z)
    kappa_ref = np.interp(s, ref.shape.s, ref.shape.curvature)
    scale = float(np.mean(np.abs(ref.shape.curvature)))
    if scale > 1e-9:
        out["curvature_error_rel"] = float(np.sqrt(np.mean((kappa - kappa_ref) ** 2)) / scale)
    dtip = math.hypot(x[-1] - ref.shape.x[-1], z[-1] - ref.shape.z[-1])
    out["tip_position_error_rel"] = dtip / length
    return out


def compute(scenario: Scenario, final: dict, timing: dict) -> dict:
    """All metrics of a finished case.

    final : the last observation as recorded ({x_m, z_m, tip_angle_rad, contact_force_n})
    timing : {wall_s, setup_s, sim_time_s, steps}
    """
    ref = reference(scenario)
    out = shape_metrics(ref, final["x_m"], final["z_m"], final.get("tip_angle_rad"), scenario.finger.length,
                        final_curvature(final))
    force = final.get("contact_force_n")
    out["contact_force_n"] = None if force is None else float(np.linalg.norm(force))
    out["contact_force_ref_n"] = ref.contact_force_n if scenario.obstacles else None
    out["contact_force_error_pct"] = _pct(out["contact_force_n"], out["contact_force_ref_n"])
    out.update(timing)
    wall = timing.get("wall_s") or 0.0
    out["realtime_factor"] = timing["sim_time_s"] / wall if wall > 0 else None
    return out


def tip_angle_series(frames: list[dict]) -> list[float]:
    """Tip angle [deg] of each recorded observation."""
    return [math.degrees(f["tip_angle_rad"] if f.get("tip_angle_rad") is not None
                         else tip_angle_from_centreline(f["x_m"], f["z_m"])) for f in frames]
