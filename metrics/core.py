"""Geometry of recorded centrelines: tip angle, curvature, circle fit, and final-state shape errors.

Every metric built on these is declared in `metrics/registry.py`.
"""
from __future__ import annotations

import math

import numpy as np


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


def final_curvature(frame: dict) -> tuple[np.ndarray, np.ndarray]:
    """(arclength [m], curvature [1/m]) of a recorded frame: the engine's own discrete curvature
    when it reported one, else differentiated from the centreline."""
    if frame.get("curvature_1pm") is not None:
        return np.asarray(frame["curvature_s_m"], float), np.asarray(frame["curvature_1pm"], float)
    return curvature_profile(frame["x_m"], frame["z_m"])


def shape_metrics(ref, final: dict, length: float) -> dict:
    """Tip angle, curvature and tip position of a final frame against the static reference.

    ref : a `trhbench.reference.Reference`; final : a recorded frame; length : finger length [m]
    """
    x, z = final["x_m"], final["z_m"]
    tip = final.get("tip_angle_rad")
    tip = tip if tip is not None else tip_angle_from_centreline(x, z)
    out = {"tip_angle_deg": math.degrees(tip), "curvature_error_rel": None, "tip_position_error_rel": None}
    ref_tip = ref.tip_angle_deg
    out["tip_angle_error_deg"] = None if ref_tip is None else out["tip_angle_deg"] - ref_tip
    scale = angle_scale_deg(ref)
    out["tip_angle_error_pct"] = None if scale is None else 100.0 * out["tip_angle_error_deg"] / scale
    shape = ref.shape
    if shape is None or len(x) < 3:
        return out
    s, kappa = final_curvature(final)
    scale = float(np.mean(np.abs(shape["curvature_1pm"])))
    if scale > 1e-9:
        kappa_ref = np.interp(s, shape["s_m"], shape["curvature_1pm"])
        out["curvature_error_rel"] = float(np.sqrt(np.mean((kappa - kappa_ref) ** 2)) / scale)
    out["tip_position_error_rel"] = math.hypot(x[-1] - shape["x_m"][-1], z[-1] - shape["z_m"][-1]) / length
    return out


NEAR_ZERO_DEG = 1.0  # a largest reference angle below this has no meaningful percentage (degrees only)
SETTLE_WINDOW = 0.1  # the final window: this fraction of the run, after the load's last change
SETTLE_TIP = 0.25  # [% of the largest reference angle] half-range of the tip angle a settled window may have
SETTLE_FORCE = 1.0  # [% of the reference (or the engine's own) force] half-range of the force it may have
SETTLE_CREEP = 1.0  # [% of the force per second] drift a held frictional contact may have (5 % over a 5 s hold)


def angle_scale_deg(ref) -> float | None:
    """What a tip-angle error is a percentage of [deg]: the largest |reference angle| of the run (the
    static final one, and the dynamic reference's history where there is one), or None below
    NEAR_ZERO_DEG, where only the error in degrees means something."""
    values = [abs(ref.tip_angle_deg)] if ref.tip_angle_deg is not None else []
    if getattr(ref, "has_dynamic", False):
        values.append(ref.largest_tip_angle_deg)
    scale = max(values, default=0.0)
    return scale if scale >= NEAR_ZERO_DEG else None


def final_window(frames: list[dict], last_change_s: float) -> list[dict]:
    """The frames of the final window: the last SETTLE_WINDOW of the run, not before the load's last
    change [s]; the last frame alone where the load changes until the end."""
    t_end = frames[-1]["t_s"]
    start = max(t_end * (1 - SETTLE_WINDOW), last_change_s)
    return [f for f in frames if f["t_s"] >= start - 1e-12] or frames[-1:]


def window_amplitudes(window: list[dict]) -> tuple[float, float | None]:
    """Half-ranges over the final window of the tip angle [deg] and of the contact force's magnitude
    [N] (None where the engine reports no force)."""
    tips = tip_angle_series(window)
    forces = [f.get("contact_force_n") for f in window]
    force = None if any(f is None for f in forces) else np.ptp([np.linalg.norm(f) for f in forces]) / 2
    return float(np.ptp(tips) / 2), None if force is None else float(force)


def tip_angle_series(frames: list[dict]) -> list[float]:
    """Tip angle [deg] of each recorded observation."""
    return [math.degrees(f["tip_angle_rad"] if f.get("tip_angle_rad") is not None
                         else tip_angle_from_centreline(f["x_m"], f["z_m"])) for f in frames]


def hold_window(frames: list[dict], last_change_s: float) -> list[dict]:
    """The frames of the hold's second half: after the load's last change [s], once the first half
    has let the loading transient pass; empty where the load changes until the end."""
    t_end = frames[-1]["t_s"]
    if t_end - last_change_s <= 1e-9:
        return []
    start = last_change_s + 0.5 * (t_end - last_change_s)
    return [f for f in frames if f["t_s"] >= start - 1e-12]


def force_creep_pct_per_s(window: list[dict], scale_n: float) -> float | None:
    """Least-squares slope of the contact force's magnitude over `window`, in % of scale_n [N] per
    second; None with fewer than 3 frames, a frame without a force, or no force scale."""
    forces = [f.get("contact_force_n") for f in window]
    if len(window) < 3 or any(f is None for f in forces) or not scale_n > 0:
        return None
    t = np.array([f["t_s"] for f in window])
    slope = np.polyfit(t - t.mean(), [np.linalg.norm(f) for f in forces], 1)[0]
    return float(100.0 * slope / scale_n)
