"""Seeded families of scenarios: the next case a user writes, drawn over documented physical ranges.

A tolerance checked on a family is a claim about every case the generator can draw, not about one
shipped scenario. `draw(family, seed, n)` gives n validated scenarios, the same ones for the same
seed on every machine (numpy's PCG64, one stream per case: case i is the same for any n > i).
Each family's `ranges` are its documentation: the quantity, its unit and the interval it is drawn
from (uniform, or log-uniform where marked); `scored` names the metrics its table reports.

The static families give the finger critical damping (damping_ratio 1) and a run of at least five
first-mode periods with the load held over at least the second half, so that an engine that models
the physics is at rest in the final window; the motion family keeps the drawn damping.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from trhbench import spec

STATIC = ("tip_angle_error_pct",)
CONTACT = ("tip_angle_error_pct", "contact_force_error_pct")
MOTION = ("traj_rms_error_pct", "traj_max_dev_deg")

FINGER = {  # a textile/silicone strip finger
    "length": ("m", 0.06, 0.16),
    "width": ("m", 0.010, 0.025),
    "thickness": ("m", 0.003, 0.006),
    "youngs_modulus": ("Pa, log-uniform", 2e6, 1e7),
}
FREE_TIP_ANGLE = ("rad, of the free finger under the final load (sets the moment M = angle EI / L)", 0.1, 3.0)
RAMP = ("fraction of the run over which the load ramps on", 0.0025, 0.5)
# contact: ramped over 1-3 first-mode periods, quasi-static, since an impact may end in another rest
# state (a tip bounced off a frictionless face's edge) that the static reference does not follow
CONTACT_RAMP = ("first-mode periods over which the load ramps on", 1.0, 3.0)
# beyond about 80 deg a frictionless tip pushed along a face can reach a fold of the equilibrium path
# (measured: Newton fails at the limit load), past which no quasi-static reference exists
MAX_LANDING = math.radians(80)


@dataclass(frozen=True)
class Family:
    """A physics class: its ranges, how a draw becomes a scenario, and the metrics it is scored on."""

    name: str
    physics: str
    ranges: dict
    build: Callable[[dict], dict]
    scored: tuple


def draw(family: str, seed: int, n: int) -> list[spec.Scenario]:
    """n scenarios of `family`, drawn with `seed`."""
    return [spec.from_dict(data, f"<family {family}, seed {seed}, case {i}>")
            for i, data in enumerate(draw_data(family, seed, n))]


def draw_data(family: str, seed: int, n: int) -> list[dict]:
    """The raw scenario tables (as a TOML file holds them) of `draw`."""
    if family not in FAMILIES:
        raise KeyError(f"unknown family {family!r}; expected one of {', '.join(FAMILIES)}")
    fam = FAMILIES[family]
    out = []
    for i in range(n):
        data = fam.build(sample(fam.ranges, np.random.default_rng([seed, i])))
        data["id"] = f"{family}_{seed}_{i}-v1"
        data["description"] = f"trhbench.studies.families: {family} ({fam.physics}), seed {seed}, case {i}"
        out.append(data)
    return out


def sample(ranges: dict, rng) -> dict:
    """One draw: each quantity uniform (or log-uniform) in its interval; a list picks one entry."""
    out = {}
    for name, (unit, *bounds) in ranges.items():
        u = rng.random()
        if isinstance(bounds[0], list):
            out[name] = bounds[0][min(int(u * len(bounds[0])), len(bounds[0]) - 1)]
        elif "log-uniform" in unit:
            out[name] = math.exp(math.log(bounds[0]) + u * math.log(bounds[1] / bounds[0]))
        else:
            out[name] = bounds[0] + u * (bounds[1] - bounds[0])
    return out


# ----------------------------------------------------------------------------- building blocks

def _finger(p: dict, damping_ratio=1.0, **extra) -> dict:
    f = {k: p[k] for k in FINGER}
    return {**f, "damping_ratio": damping_ratio, **{k: v for k, v in extra.items() if v is not None}}


def first_mode_hz(p: dict, density=1150.0, fluid_density=0.0) -> float:
    """First cantilever frequency [Hz] of the strip, with the fluid's added mass rho pi (b/2)^2."""
    ei = p["youngs_modulus"] * p["width"] * p["thickness"] ** 3 / 12
    mu = density * p["width"] * p["thickness"] + fluid_density * math.pi * (p["width"] / 2) ** 2
    return 1.8751**2 / (2 * math.pi * p["length"] ** 2) * math.sqrt(ei / mu)


def _simulation(p: dict, **mode) -> tuple[dict, float]:
    """A run of at least 1 s and five first-mode periods, sampled 40 times; its duration [s]. With
    `ramp_periods` (the contact families), the ramp [s] is that many periods and four more follow it."""
    period = 1.0 / first_mode_hz(p, **mode)
    if "ramp_periods" in p:
        duration = round(max(1.0, (p["ramp_periods"] + 4) * period), 2)
        p["ramp"] = min(p["ramp_periods"] * period / duration, 0.9)
    else:
        duration = round(max(1.0, 5.0 * period), 2)
    return {"duration": duration, "output_interval": duration / 40}, duration


def _moment(p: dict, duration: float) -> dict:
    ei = p["youngs_modulus"] * p["width"] * p["thickness"] ** 3 / 12
    m = p["free_tip_angle"] * ei / p["length"]
    return {"model": "constant_moment", "moment": {"times": [0.0, round(p["ramp"] * duration, 6), duration],
                                                   "values": [0.0, m, m]}}


def _flexor(pressure: float, ramp_s: float, duration: float, **extra) -> dict:
    return {"model": "flexor", "pressure": {"times": [0.0, ramp_s, duration], "values": [0.0, pressure, pressure]}, **extra}


# ----------------------------------------------------------------------------- the families

def _free_bending(p: dict) -> dict:
    sim, duration = _simulation(p)
    g = p["gravity"]
    angle = math.radians(p["gravity_direction"])
    return {"finger": _finger(p), "actuator": _moment(p, duration),
            "environment": {"gravity": [g * math.sin(angle), 0.0, -g * math.cos(angle)], "medium": "air"},
            "simulation": sim}


def _supply_for(data: dict, tip_angle: float) -> float:
    """The gauge supply pressure [Pa] whose free, weightless equilibrium has `tip_angle` [rad] at the
    end of the run (bisection on the flexor's eqs 1-4 with the scenario's hydrostatics)."""
    from trhbench.physics.torque import ModelRangeError
    from trhbench.reference.model import uniform_moment_tip_angle

    def angle(pressure):
        act = dict(data["actuator"], pressure={"times": [0.0, 1.0], "values": [pressure, pressure]})
        sc = spec.from_dict({**data, "id": "draw-v1", "actuator": act, "environment": {**data["environment"], "gravity": [0, 0, 0]},
                             "simulation": {"duration": 1.0}})
        try:
            return uniform_moment_tip_angle(sc, 1.0)
        except ModelRangeError:
            return math.inf
    lo, hi = 0.0, 1e5
    while angle(hi) < tip_angle and hi < 1e8:  # the line's hydrostatics may take most of the supply
        lo, hi = hi, 2 * hi
    for _ in range(50):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if angle(mid) < tip_angle else (lo, mid)
    return round((lo + hi) / 2, 1)


def _hydrostatics(p: dict) -> dict:
    sim, duration = _simulation(p, density=p["density"], fluid_density=1025.0)
    data = {"finger": _finger(p, density=p["density"]),
            "actuator": {"model": "flexor", "supply": p["supply"], "tube_length": p["width"]},
            "environment": {"medium": "sea_water", "depth": p["depth"]}, "simulation": sim}
    data["actuator"] = _flexor(_supply_for(data, p["free_tip_angle"]), p["ramp"] * duration, duration, **data["actuator"])
    return data


def _motion_in_fluid(p: dict) -> dict:
    period = 1.0 / first_mode_hz(p, fluid_density=1025.0)
    hold = round(p["release_at"] * period, 3)
    duration = round(hold + 0.02 + 4 * period, 2)
    data = {"finger": _finger(p, damping_ratio=p["damping_ratio"]),
            "actuator": {"model": "flexor", "tube_length": p["width"]},
            "environment": {"medium": "sea_water", "depth": p["depth"], "drag_coefficient": p["drag_coefficient"],
                            "added_mass_coefficient": p["added_mass_coefficient"]},
            "simulation": {"duration": duration, "output_interval": duration / 100}}
    supply = _supply_for(data, p["free_tip_angle"])
    times = [0.0, round(p["ramp"] * hold, 4), hold, hold + 0.02, duration]
    data["actuator"]["pressure"] = {"times": times, "values": [0.0, supply, supply, 0.0, 0.0]}
    return data


def _narrow_support(p: dict, friction: float = 0.0) -> dict:
    """A clamped strip under a ramped uniform moment, curling down onto a narrow box below it."""
    sim, duration = _simulation(p)
    far_edge = p["support_position"] * p["length"]
    top = -p["thickness"] / 2 - p["gap"]
    height = 0.01
    return {"finger": _finger(p), "actuator": _moment(p, duration),
            "environment": {"gravity": [0.0, 0.0, 0.0], "medium": "air"}, "simulation": sim,
            "obstacles": [{"shape": "box", "size": [p["support_width"], 2 * p["width"], height],
                           "position": [far_edge - p["support_width"] / 2, 0.0, top - height / 2], "friction": friction}]}


def _frictional_support(p: dict) -> dict:
    return _narrow_support(p, friction=p["friction"])


def _tip_on_face(p: dict, friction: float = 0.0) -> dict:
    """The free tip's arc, cut by a cube whose top face it meets at `landing` of its final angle."""
    sim, duration = _simulation(p)
    theta = min(p["landing"] * p["free_tip_angle"], MAX_LANDING)  # the free arc's tip angle where it meets the face
    radius = p["length"] / theta  # the free arc at landing: the whole length at curvature theta / L
    tip_x, tip_z = radius * math.sin(theta), -radius * (1 - math.cos(theta))
    top = tip_z - p["thickness"] / 2  # the rounded tip's surface on the face at landing
    size = 0.03
    x_lo = tip_x - p["cube_offset"]  # the cube reaches back toward the clamp, and 30 mm on
    return {"finger": _finger(p), "actuator": _moment(p, duration),
            "environment": {"gravity": [0.0, 0.0, 0.0], "medium": "air"}, "simulation": sim,
            "obstacles": [{"shape": "box", "size": [size, 2 * p["width"], size],
                           "position": [x_lo + size / 2, 0.0, top - size / 2], "friction": friction}]}


def _frictional_tip(p: dict) -> dict:
    return _tip_on_face(p, friction=p["friction"])


FREE = {**FINGER, "free_tip_angle": FREE_TIP_ANGLE, "ramp": RAMP,
        "gravity": ("m/s^2", 0.0, 9.81), "gravity_direction": ("deg from -z toward +x, in the bending plane", -180.0, 180.0)}
HYDRO = {**FINGER, "density": ("kg/m^3 (sea water 1025: buoyant below, heavy above)", 600.0, 2000.0),
         "free_tip_angle": ("rad, weightless; sets the supply pressure (bisection on eqs 1-4 at depth)", 0.1, 2.5),
         "depth": ("m", 0.0, 20.0),
         "supply": ("line fluid", ["pneumatic", "hydraulic"]), "ramp": RAMP}
MOTION_RANGES = {**FINGER, "free_tip_angle": ("rad, weightless, while held; sets the supply pressure", 0.3, 2.5),
                 "depth": ("m", 0.0, 20.0),
                 "ramp": ("fraction of the hold over which the supply ramps on", 0.05, 0.5),
                 "release_at": ("first-mode periods the pressure is held before it vents in 20 ms", 2.0, 4.0),
                 "drag_coefficient": ("1", 0.5, 3.0), "added_mass_coefficient": ("1", 0.5, 1.5),
                 "damping_ratio": ("1, modal in vacuum", 0.05, 0.5)}
SUPPORT = {**FINGER, "free_tip_angle": ("rad, of the free finger under the moment", 0.3, 1.2),
           "support_position": ("fraction of the length, the support's far edge", 0.4, 0.9),
           "support_width": ("m", 0.0005, 0.004), "gap": ("m, from the finger's lower face to the support's top", 0.0, 0.001),
           "ramp_periods": CONTACT_RAMP}
ROUGH_SUPPORT = {**SUPPORT, "friction": ("Coulomb coefficient", 0.1, 1.0)}
TIP = {**FINGER, "free_tip_angle": ("rad, of the free finger under the moment", 1.0, 2.2),
       "landing": ("fraction of the free tip angle at which the tip meets the face (at most 80 deg)", 0.55, 0.85),
       "cube_offset": ("m, how far the cube's near edge lies back from the landing point", 0.005, 0.015),
       "ramp_periods": CONTACT_RAMP}
FRICTION = {**TIP, "friction": ("Coulomb coefficient", 0.1, 1.0)}

FAMILIES = {f.name: f for f in (
    Family("free_bending", "moment and gravity in any in-plane direction, no contact", FREE, _free_bending, STATIC),
    Family("hydrostatics", "flexor at depth, buoyant and heavy fingers, pneumatic and hydraulic lines", HYDRO,
           _hydrostatics, STATIC),
    Family("motion_in_fluid", "inflate, hold, vent: drag, added mass and damping ranges", MOTION_RANGES,
           _motion_in_fluid, MOTION),
    Family("narrow_support", "frictionless body contact on an edge 0.5-4 mm wide, 0-1 mm below", SUPPORT,
           _narrow_support, CONTACT),
    Family("frictional_support", "Coulomb body contact on a narrow edge: the finger's side sticks or slides "
           "over the corner", ROUGH_SUPPORT, _frictional_support, CONTACT),
    Family("tip_on_face", "frictionless tip contact on a cube's top face", TIP, _tip_on_face, CONTACT),
    Family("frictional_tip", "Coulomb tip contact on a cube's top face (the reference's friction)", FRICTION,
           _frictional_tip, CONTACT),
)}
