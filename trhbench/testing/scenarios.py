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
    return f"""id = "ring_down-v1"
[finger]
damping_ratio = {zeta}
[actuator]
model = "constant_moment"
moment = {{ times = [0, 0.05, 0.0501], values = ["1 mN*m", "1 mN*m", "0 N*m"] }}
[environment]
gravity = [0, 0, 0]
medium = "custom"
fluid_density = "{rho} kg/m^3"
fluid_viscosity = "1e-9 Pa*s"
drag_coefficient = 0
[simulation]
duration = "1.2 s"
output_interval = "1 ms"
"""


def ramped_arc(interval: str = "10 ms") -> str:
    """TOML text: 12 mN*m ramped on over 0.3 s and held to 1 s, gravity off: the circular arc
    theta = M L / EI once settled."""
    return f"""id = "arc-v1"
[actuator]
model = "constant_moment"
moment = {{ times = [0.0, 0.3, 1.0], values = ["0 mN*m", "12 mN*m", "12 mN*m"] }}
[environment]
gravity = [0, 0, 0]
[simulation]
duration = "1.0 s"
output_interval = "{interval}"
"""


def settled_moment(duration: str = "1.5 s", zeta: float = 1.0) -> str:
    """TOML text: 12 mN*m applied at t = 0 to the finger at damping ratio zeta, in air with gravity."""
    return f"""id = "settled_moment-v1"
[finger]
damping_ratio = {zeta}
[actuator]
model = "constant_moment"
moment = "12 mN*m"
[simulation]
duration = "{duration}"
output_interval = "0.05 s"
"""


def from_toml(text: str) -> spec.Scenario:
    """A validated scenario from complete TOML text (id included)."""
    return spec.from_dict(tomllib.loads(text))


def gravity_sag(rho: float) -> str:
    """TOML text: the 10x stiffer finger (30 MPa) sagging under its own weight for 1 s in a custom
    fluid of density rho [kg/m^3]: buoyancy scales the sag by 1 - rho / rho_finger."""
    return f"""id = "sag-v1"
[finger]
youngs_modulus = "30 MPa"
[actuator]
model = "constant_moment"
moment = "0 N*m"
[environment]
medium = "custom"
fluid_density = "{rho} kg/m^3"
fluid_viscosity = "1e-3 Pa*s"
[simulation]
duration = "1.0 s"
"""
