"""Shared helpers: scenarios written to temporary TOML files."""
from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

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


@pytest.fixture
def scenario_file(tmp_path):
    """Write a scenario TOML (body plus defaults) and return its path."""

    def write(body: str, name="case.toml", **kw) -> Path:
        path = tmp_path / name
        path.write_text(scenario_text(body, **kw))
        return path

    return write


def pytest_configure(config):
    """One reference cache for the test session, set before any test module builds its subprocess
    environment: each scenario's references are computed once, never taken from (or left in) the
    user's cache."""
    import os
    import shutil
    import tempfile

    os.environ["TRHBENCH_CACHE"] = path = tempfile.mkdtemp(prefix="trhbench-test-cache-")
    config.add_cleanup(lambda: shutil.rmtree(path, ignore_errors=True))


def started_with_a_record(args: list, out, env=None, wait_s: float = 120):
    """`python -m trhbench.cli ARGS --out OUT` started, returned once its journal holds a finished
    case (or after wait_s [s]), so that a test can interrupt it with some work done."""
    import subprocess
    import sys
    import time

    proc = subprocess.Popen([sys.executable, "-m", "trhbench.cli", *args, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    journal = Path(out) / "records.partial.jsonl"
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline and not (journal.exists() and journal.read_text().count("\n") >= 1):
        time.sleep(0.02)
    return proc


def observed(frame: dict):
    """A Trace frame as an Observation of numpy arrays (what the engine reported at that time)."""
    import numpy as np

    from trhbench.backends.base import Observation

    arr = lambda key: None if frame.get(key) is None else np.asarray(frame[key], float)
    return Observation(arr("s_m"), arr("x_m"), arr("z_m"), frame["tip_angle_rad"], arr("contact_force_n"),
                       arr("curvature_s_m"), arr("curvature_1pm"))
