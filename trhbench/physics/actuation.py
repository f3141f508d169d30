"""The actuator (seed eqs 1-5): the internal bending moment M(t, theta) of the scenario's actuator model,
and the piecewise-linear schedules that drive it. Shared by the references and every backend."""
from __future__ import annotations

import bisect
import math
from typing import TYPE_CHECKING

from trhbench.physics import torque
from trhbench.physics.torque import ModelRangeError

if TYPE_CHECKING:  # the physics layer sits below the spec: it reads a Scenario's fields, never imports it
    from trhbench.spec import Scenario

AIR_LINE_DENSITY = 1.2  # (kg/m^3) air in a pneumatic line; its compression at depth is neglected
WATER_LINE_DENSITY = 998.0  # (kg/m^3) water-filled hydraulic line


class Ramp:
    """Piecewise-linear schedule (times [s], values), held constant after the last time; fast scalar calls."""

    def __init__(self, schedule):
        self.times, self.values = list(schedule[0]), list(schedule[1])

    def __call__(self, t: float) -> float:
        times, values = self.times, self.values
        if t <= times[0]:
            return values[0]
        if t >= times[-1]:
            return values[-1]
        i = bisect.bisect_right(times, t)
        w = (t - times[i - 1]) / (times[i] - times[i - 1])
        return values[i - 1] + w * (values[i] - values[i - 1])


class Actuation:
    """Internal bending moment M(t, theta) [N*m] of the scenario's actuator; positive curls toward -z.

    Called once per simulator step by every backend, so it works on Python floats.
    """

    def __init__(self, scenario: Scenario):
        act, env = scenario.actuator, scenario.environment
        self.model = act.model
        self.act = act
        self.supply = Ramp(act.pressure) if act.pressure else None
        self.prescribed = Ramp(act.moment) if act.moment else None
        line = act.line_fluid_density
        if line is None:
            line = AIR_LINE_DENSITY if act.supply == "pneumatic" else WATER_LINE_DENSITY
        if act.hydrostatics == "differential":
            # membrane sees supply + line column - outside water column at the clamp's depth
            self.pressure_offset = (line - env.fluid_density) * env.g * env.depth
        else:
            self.pressure_offset = env.fluid_density * env.g * env.depth  # seed eq 19 as written

    def supply_pressure(self, t: float) -> float:
        """Gauge supply pressure at the surface [Pa] (0 for constant_moment)."""
        return self.supply(t) if self.supply else 0.0

    def membrane_pressure(self, t: float) -> float:
        """Differential pressure across the tube membrane [Pa] at time t."""
        return self.supply(t) + self.pressure_offset if self.supply else 0.0

    def moment(self, t: float, theta: float) -> float:
        """Actuator moment [N*m] at time t [s] with the finger's tip angle theta [rad]."""
        if self.prescribed:
            return self.prescribed(t)
        p = self.membrane_pressure(t)
        if p <= 0.0:
            return 0.0  # a textile tube cannot pull: collapsed chambers give no moment
        a = self.act
        if self.model == "flexor":
            span = 2 * math.pi - theta
            if span <= 0:
                raise ModelRangeError("flexor model (eq 4) holds only for a bending angle below 360 deg")
            half = (a.tube_radius + a.segments * a.segment_width / span) * math.sin(span / (2 * a.segments))
            if half >= a.tube_radius:
                raise ModelRangeError(f"flexor model needs a < r; a = {half:.4g} m at theta = {theta:.3g} rad")
            return math.pi * a.tube_length * p * (a.tube_radius**2 - half**2) / 2
        return -float(torque.extensor_torque(p, theta, a.tube_radius, a.tube_length))


# ----------------------------------------------------------------------------- fluid loads
# defined once in trhbench.physics (shared with every backend); re-exported for existing callers
