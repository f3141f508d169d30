"""The physical check of a grasp without a reference (issue 30): the first body's force balance,
(m + m_a) dv/dt = the fingers' forces + net weight (1 - support share) + drag, over every output
interval, from the recorded frames alone."""
from __future__ import annotations

import numpy as np

from trhbench.physics import bodies as solids

SHARE_SAMPLES = 201  # points of the trapezoid rule over an interval for the support's mean share


def force_balance_residual(frames: list[dict], scenario) -> float:
    """Worst |(m + m_a) dv/dt - forces| [N] over the frames' intervals, any axis: the fingers' forces at
    the interval's end (the engine's last step), the support's share averaged over it, drag at the
    mean of the two ends' velocities (added mass and drag only where the fluid's loads matter)."""
    body = scenario.bodies[0]
    fluid = scenario.fluid_loads_matter
    mass = body.mass + (solids.added_mass(body, scenario) if fluid else 0.0)
    weight = solids.net_weight(body, scenario)
    t = np.array([f["t_s"] for f in frames])
    v = np.array([f["bodies"][0]["velocity_m_s"] for f in frames])
    push = np.array([np.sum([np.add(g["normal_force_n"], g["tangential_force_n"]) for g in f["fingers"]], axis=0)
                     for f in frames])
    worst = 0.0
    for k in range(len(t) - 1):
        s = np.linspace(t[k], t[k + 1], SHARE_SAMPLES)
        share = np.trapezoid([body.support_share(x) for x in s], s) / (t[k + 1] - t[k])
        drag = 0.5 * (solids.drag(body, scenario, v[k]) + solids.drag(body, scenario, v[k + 1])) if fluid else 0.0
        residual = mass * (v[k + 1] - v[k]) / (t[k + 1] - t[k]) - (push[k + 1] + weight * (1 - share) + drag)
        worst = max(worst, float(np.max(np.abs(residual))))
    return worst


def turned_finger_mismatch(fingers: list[dict]) -> tuple[float, float]:
    """A grasp of n fingers evenly turned about z (hand_grasp): each finger against the next one's state
    turned back by 360/n deg. Returns (largest relative tip-angle difference, largest force mismatch [N])."""
    n = len(fingers)
    c, s = np.cos(2 * np.pi / n), np.sin(2 * np.pi / n)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    angle, force = 0.0, 0.0
    for a in range(n):
        b = (a + 1) % n
        ta, tb = fingers[a]["tip_angle_rad"], fingers[b]["tip_angle_rad"]
        angle = max(angle, abs(ta - tb) / max(abs(ta), abs(tb), 1e-300))
        for key in ("normal_force_n", "tangential_force_n"):
            force = max(force, float(np.max(np.abs(turn @ np.asarray(fingers[a][key]) - fingers[b][key]))))
    return angle, force


def fingers_lift(fingers: list[dict]) -> float:
    """The fingers' summed vertical (+z) force on the body [N]."""
    return float(sum(np.add(f["normal_force_n"], f["tangential_force_n"])[2] for f in fingers))
