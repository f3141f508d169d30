"""Time-series metrics of a tip-angle history against the dynamic reference.

All take t [s], theta [deg] (the engine) and theta_ref [deg] (the reference at the same times),
arrays of shape (n,), and return a float or None where the measure is not defined.
"""
from __future__ import annotations

import numpy as np

OVERSHOOT = 0.01  # a peak counts only if it exceeds the final angle by 1 % of it
RISE = (0.1, 0.9)  # rise-time band, as fractions of the final angle
SETTLE = 0.02  # settling band, fraction of the final angle


def rms_error_pct(t, theta, ref) -> float | None:
    """100 RMS(theta - ref) / max |ref|."""
    scale = float(np.max(np.abs(ref)))
    if scale < 1e-9:
        return None
    return 100.0 * float(np.sqrt(np.mean((theta - ref) ** 2))) / scale


def max_deviation_deg(t, theta, ref) -> float:
    """Largest |theta - ref| [deg]."""
    return float(np.max(np.abs(theta - ref)))


def peak(t, theta) -> tuple[float, float] | None:
    """(time [s], angle [deg]) of the largest angle (in the direction of the final one) if it
    overshoots the final angle, else None."""
    final = theta[-1]
    if abs(final) < 1e-9:
        return None
    signed = theta * np.sign(final)
    i = int(np.argmax(signed))
    if signed[i] <= abs(final) * (1 + OVERSHOOT):
        return None
    return float(t[i]), float(theta[i])


def _peaks(t, theta, ref):
    """Engine peak (its largest angle, overshoot or not) and the reference peak, or None."""
    p_ref = peak(t, ref)
    if p_ref is None:
        return None
    signed = theta * np.sign(ref[-1])
    i = int(np.argmax(signed))
    return (float(t[i]), float(theta[i])), p_ref


def peak_error_deg(t, theta, ref) -> float | None:
    """Peak angle minus the reference's peak [deg]."""
    p = _peaks(t, theta, ref)
    return None if p is None else p[0][1] - p[1][1]


def peak_error_pct(t, theta, ref) -> float | None:
    """Peak error as a percentage of the reference overshoot (peak - final)."""
    p = _peaks(t, theta, ref)
    if p is None:
        return None
    return 100.0 * (p[0][1] - p[1][1]) / abs(p[1][1] - ref[-1])


def peak_time_error_s(t, theta, ref) -> float | None:
    """Time-to-peak minus the reference's [s]."""
    p = _peaks(t, theta, ref)
    return None if p is None else p[0][0] - p[1][0]


def crossing_time(t, theta, level: float) -> float | None:
    """First time [s] the angle reaches `level` (same sign as level), linear between samples."""
    signed, target = theta * np.sign(level), abs(level)
    above = np.nonzero(signed >= target)[0]
    if above.size == 0:
        return None
    i = int(above[0])
    if i == 0:
        return float(t[0])
    w = (target - signed[i - 1]) / (signed[i] - signed[i - 1])
    return float(t[i - 1] + w * (t[i] - t[i - 1]))


def rise_time(t, theta) -> float | None:
    """10-90 % rise time [s] toward the curve's own final angle."""
    final = theta[-1]
    if abs(final) < 1e-9 or abs(theta[0]) > RISE[0] * abs(final):
        return None  # no rise: a release, or a start already beyond 10 %
    lo, hi = crossing_time(t, theta, RISE[0] * final), crossing_time(t, theta, RISE[1] * final)
    return None if lo is None or hi is None else hi - lo


def settling_time(t, theta) -> float | None:
    """Time [s] after which the angle stays within 2 % of the curve's own final angle (of the
    largest |angle| when the final one is near zero, as for a release)."""
    scale = abs(theta[-1]) if abs(theta[-1]) > SETTLE * np.max(np.abs(theta)) else np.max(np.abs(theta))
    outside = np.nonzero(np.abs(theta - theta[-1]) > SETTLE * scale)[0]
    if scale < 1e-9:
        return None
    return float(t[0]) if outside.size == 0 else float(t[min(outside[-1] + 1, t.size - 1)])


def rise_time_error_s(t, theta, ref) -> float | None:
    a, b = rise_time(t, theta), rise_time(t, ref)
    return None if a is None or b is None else a - b


def settling_time_error_s(t, theta, ref) -> float | None:
    a, b = settling_time(t, theta), settling_time(t, ref)
    return None if a is None or b is None else a - b
