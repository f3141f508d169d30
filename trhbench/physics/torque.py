"""The seed's torque model of the pneumatic textile actuator (seed §3.1, eqs 1–9), vectorised.

Symbols follow the seed: `n` segments, `w` segment width [m], `r` tube radius [m], `l` tube
length [m], `r_c` contact radius [m], `P` membrane (differential) pressure [Pa], `theta` the
finger's tip bending angle [rad] (eq 4's actuator angle), `rho` the extensor deflection [rad].
"""
from __future__ import annotations

import numpy as np


class ModelRangeError(ValueError):
    """The torque model is used outside the range where it holds."""


def flexor_half_width(theta, n, w, r):
    """Eq 4: contact half-width `a` [m] of two pressed flexor segments at actuator angle theta [rad]."""
    theta = np.asarray(theta, dtype=float)
    if np.any(theta >= 2 * np.pi):
        raise ModelRangeError("flexor model (eq 4) holds only for a bending angle below 360 deg")
    span = 2 * np.pi - theta
    return (r + n * w / span) * np.sin(span / (2 * n))


def flexor_contact_angle(a, r, r_c):
    """Eq 3: contact angle beta [rad] between the contact normal and the line of centres."""
    return np.arcsin(np.asarray(a) / (r + r_c))


def _check_contact(a, r):
    if np.any(np.asarray(a) >= r):
        raise ModelRangeError(
            f"flexor model needs a < r (eq 4 gives a = {np.max(a) * 1e3:.3g} mm >= r = {r * 1e3:.3g} mm): "
            "the segments no longer press on each other")


def flexor_contact_force(P, a, r, l):
    """Eq 1: contact force F [N] between two segments; zero for P <= 0 (collapsed tubes)."""
    _check_contact(a, r)
    return np.pi * l * np.maximum(P, 0.0) * (r**2 - np.asarray(a) ** 2) / (2 * r)


def flexor_torque(P, a, r, l):
    """Eq 2: flexor torque tau [N*m] = F r; zero for P <= 0 since a textile tube cannot pull."""
    _check_contact(a, r)
    return np.pi * l * np.maximum(P, 0.0) * (r**2 - np.asarray(a) ** 2) / 2


def extensor_limit_angle(r, l):
    """Deflection [rad] at which eq 5 diverges: rho = 2 atan(l / 2r)."""
    return 2 * np.arctan(l / (2 * r))


def extensor_torque(P, rho, r, l):
    """Eq 5 (the source form, with l and tan^2(rho/2)): extensor torque [N*m]; zero for P <= 0.

    Eqs 12, 18 and 20 of the seed drop `l` and write tan^2(rho); they are treated as
    transcription slips of this formula (see docs/physics.md).
    """
    rho = np.abs(np.asarray(rho, dtype=float))
    if np.any(rho >= extensor_limit_angle(r, l)):
        raise ModelRangeError(
            f"extensor model (eq 5) diverges at rho = {np.degrees(extensor_limit_angle(r, l)):.1f} deg")
    half = np.tan(rho / 2)
    return np.pi * r**3 * np.maximum(P, 0.0) * l / (l - 2 * r * half) * (half**2 + 1)


def friction_torque(mu, normal_force, r):
    """Eqs 8–9: Coulomb friction torque [N*m] = mu F_N r."""
    return mu * np.asarray(normal_force) * r
