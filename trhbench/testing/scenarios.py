"""Scenarios for checks, written as TOML text over the spec's defaults (the finger, actuator and
medium of the shipped fold) and validated by the spec like any user's file."""
from __future__ import annotations

import tomllib

from trhbench import spec

BASE = """
id = "test_case-v1"
[simulation]
duration = "{duration}"
output_interval = "{interval}"
"""


def scenario_text(body: str, duration="0.5 s", interval="50 ms") -> str:
    """A scenario TOML: defaults plus `body` (extra tables)."""
    return BASE.format(duration=duration, interval=interval) + body


def make(body: str, **kw) -> spec.Scenario:
    """A validated in-memory scenario."""
    return spec.from_dict(tomllib.loads(scenario_text(body, **kw)))


def toml_value(value) -> str:
    """One TOML value: a string quoted, a list as an array, a dict as an inline table."""
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + " }"
    return repr(value)


def toml_text(scenario_id: str = "test_case-v1", obstacles: tuple = (), **tables: dict) -> str:
    """A scenario's TOML text from its tables (finger=, actuator=, environment=, simulation=, each
    {field: value} with values as a user writes them, "20 mN*m" or 0.02) and `obstacles`, a
    sequence of [[obstacles]] tables; unset fields take the spec's defaults."""
    lines = [f"id = {toml_value(scenario_id)}"]
    for name, table in tables.items():
        lines += [f"[{name}]"] + [f"{k} = {toml_value(v)}" for k, v in table.items()]
    for ob in obstacles:
        lines += ["[[obstacles]]"] + [f"{k} = {toml_value(v)}" for k, v in ob.items()]
    return "\n".join(lines) + "\n"


def moment(value, times=None) -> dict:
    """An [actuator] table of model constant_moment: `value` ("12 mN*m"), or with `times` [s] a
    schedule whose values are `value`, a list as long as `times`."""
    return {"model": "constant_moment", "moment": value if times is None else {"times": list(times), "values": list(value)}}


def ramp(value: str, ramp_s: float, hold_s: float | None = None) -> dict:
    """An [actuator] table: constant_moment `value` ramped on from zero over ramp_s [s], then held
    to hold_s [s] (if given)."""
    zero = "0 N*m"
    if hold_s is None:
        return moment([zero, value], (0.0, ramp_s))
    return moment([zero, value, value], (0.0, ramp_s, hold_s))


NO_GRAVITY = {"gravity": [0, 0, 0]}


def box(size_mm, position_mm, friction: float | None = None) -> dict:
    """An [[obstacles]] box of edge lengths `size_mm` centred at `position_mm` (x, y, z) [mm]."""
    ob = {"size": [f"{v:g} mm" for v in size_mm], "position": [f"{v:g} mm" for v in position_mm]}
    return ob if friction is None else {**ob, "friction": friction}


ROD = """
id = "t-v1"
[finger]
damping_ratio = {zeta}
[actuator]
model = "constant_moment"
moment = {moment}
[environment]
gravity = {gravity}
{env}
[simulation]
duration = "{duration}"
output_interval = "{interval}"
"""


def moment_scenario(moment="5 mN*m", gravity="[0, 0, 0]", env="", duration="0.3 s", interval="0.05 s",
                    zeta=1.0, obstacles="") -> spec.Scenario:
    """A constant_moment scenario for rod/chain backend tests; `moment` a value or a schedule table."""
    moment = moment if moment.startswith("{") else f'"{moment}"'
    text = ROD.format(moment=moment, gravity=gravity, env=env, duration=duration, interval=interval, zeta=zeta)
    return spec.from_dict(tomllib.loads(text + obstacles))


def ring_down(rho: float, zeta: float = 0.0) -> str:
    """TOML text: a 1 mN*m moment held 50 ms, then the free finger rings for 1.2 s (1 ms output) in
    a custom fluid of density rho [kg/m^3] with drag and viscosity off, at damping ratio zeta: the
    added-mass frequency check (omega_water / omega_air = sqrt(mu / (mu + m_a)))."""
    water = {**NO_GRAVITY, "medium": "custom", "fluid_density": f"{rho} kg/m^3", "fluid_viscosity": "1e-9 Pa*s",
             "drag_coefficient": 0}
    return toml_text("ring_down-v1", finger={"damping_ratio": zeta},
                     actuator=moment(["1 mN*m", "1 mN*m", "0 N*m"], (0, 0.05, 0.0501)), environment=water,
                     simulation={"duration": "1.2 s", "output_interval": "1 ms"})


def ramped_arc(interval: str = "10 ms") -> str:
    """TOML text: 12 mN*m ramped on over 0.3 s and held to 1 s, gravity off: the circular arc
    theta = M L / EI once settled."""
    return toml_text("arc-v1", actuator=ramp("12 mN*m", 0.3, 1.0), environment=NO_GRAVITY,
                     simulation={"duration": "1.0 s", "output_interval": interval})


def settled_moment(duration: str = "1.5 s", zeta: float = 1.0) -> str:
    """TOML text: 12 mN*m applied at t = 0 to the finger at damping ratio zeta, in air with gravity."""
    return toml_text("settled_moment-v1", finger={"damping_ratio": zeta}, actuator=moment("12 mN*m"),
                     simulation={"duration": duration, "output_interval": "0.05 s"})


def from_toml(text: str) -> spec.Scenario:
    """A validated scenario from complete TOML text (id included)."""
    return spec.from_dict(tomllib.loads(text))


def gravity_sag(rho: float) -> str:
    """TOML text: the 10x stiffer finger (30 MPa) sagging under its own weight for 1 s in a custom
    fluid of density rho [kg/m^3]: buoyancy scales the sag by 1 - rho / rho_finger."""
    fluid = {"medium": "custom", "fluid_density": f"{rho} kg/m^3", "fluid_viscosity": "1e-3 Pa*s"}
    return toml_text("sag-v1", finger={"youngs_modulus": "30 MPa"}, actuator=moment("0 N*m"), environment=fluid,
                     simulation={"duration": "1.0 s"})
