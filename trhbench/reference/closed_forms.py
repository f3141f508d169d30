"""Closed-form solutions that the references and engines are checked against.

`tip_loaded_cantilever`: the inextensible elastica of a cantilever under a dead tip force P normal
to its undeformed axis, in elliptic integrals (Mattiasson 1981, Int. J. Numer. Meth. Eng. 17,
145-153, whose Table 1 tabulates it for P L^2 / EI = 1 ... 10). With the tip angle theta_0,
m = (1 + sin theta_0) / 2 and phi_1 = asin(1 / sqrt(2 m)):
    sqrt(P L^2 / EI) = K(m) - F(phi_1, m),
    x_tip / L = sqrt(2 sin theta_0 / (P L^2 / EI)),
    y_tip / L = 1 - 2 (E(m) - E(phi_1, m)) / sqrt(P L^2 / EI).
"""
from __future__ import annotations

import math

from scipy.optimize import brentq
from scipy.special import ellipe, ellipeinc, ellipk, ellipkinc

# Mattiasson's Table 1 as quoted in the literature, P L^2 / EI -> (1 - x/L, y/L, theta_0 [rad]):
# the digits the closed form below must reproduce (tests/reference/test_point_loads.py)
MATTIASSON_QUOTED = {1: (0.05643, 0.30172, 0.46135), 2: (0.16064, 0.49346, 0.78175), 3: (0.25442, 0.60325, 0.98602),
                     4: (0.32894, 0.66996, 1.12124), 5: (0.38763, 0.71379, 1.21537)}


def tip_loaded_cantilever(load: float) -> tuple[float, float, float]:
    """(1 - x_tip / L, y_tip / L, theta_0 [rad]) of the cantilever under the dead tip force of
    P L^2 / EI = load (> 0), y along the force."""
    if not load > 0:
        raise ValueError(f"load {load!r}: expected P L^2 / EI > 0")
    root = math.sqrt(load)

    def residual(theta):
        m = (1 + math.sin(theta)) / 2
        return ellipk(m) - ellipkinc(math.asin(1 / math.sqrt(2 * m)), m) - root

    theta = brentq(residual, 1e-12, math.pi / 2 - 1e-12, xtol=1e-15)
    m = (1 + math.sin(theta)) / 2
    phi1 = math.asin(1 / math.sqrt(2 * m))
    x = math.sqrt(2 * math.sin(theta) / load)
    y = 1 - 2 * (ellipe(m) - ellipeinc(phi1, m)) / root
    return 1 - x, float(y), theta
