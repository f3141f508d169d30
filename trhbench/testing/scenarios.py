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
