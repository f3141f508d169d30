"""Helpers that several test files share (fixtures live in conftest.py)."""
from __future__ import annotations

import os
from pathlib import Path

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent


# the smallest runnable scenario: the default finger and flexor at 20 kPa for 0.2 s
TINY = 'id = "tiny-v1"\n[actuator]\npressure = "20 kPa"\n[simulation]\nduration = 0.2\noutput_interval = 0.05\n'


def free_ramp(scenario_id: str) -> str:
    """TOML text: the free finger under a moment ramped to 15 mN*m over 0.2 s, gravity off, 0.3 s."""
    return f"""
id = "{scenario_id}"
[actuator]
model = "constant_moment"
moment = {{ times = [0.0, 0.2], values = ["0 mN*m", "15 mN*m"] }}
[environment]
gravity = [0, 0, 0]
[simulation]
duration = "0.3 s"
output_interval = "20 ms"
"""


def one_line(text: str) -> str:
    """The single line of an error output (fails if there are more, or a traceback)."""
    lines = text.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in text, text
    return lines[0]


def pythonpath(test_file) -> str:
    """PYTHONPATH for a subprocess of a test: the test's own folder and tests/ (fake_backends)."""
    return os.pathsep.join(dict.fromkeys([str(Path(test_file).resolve().parent), str(TESTS)]))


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


def engine_runs(backend: str):
    """(run, tip_angles) for one backend's test file:
    run(sc, times=None, **settings): its last Observation (at the last of `times` [s], if given);
    tip_angles(sc, times, **settings): its tip angle [rad] at each of `times` [s]."""
    import numpy as np

    from trhbench.run.simulate import simulate

    def run(sc, times=None, **settings):
        return observed(simulate(sc, backend, settings, times=times).final)

    def tip_angles(sc, times, **settings) -> np.ndarray:
        return np.array([f["tip_angle_rad"] for f in simulate(sc, backend, settings, times=times).frames[1:]])

    return run, tip_angles


def first_mode_ring_down(times, theta, sc, moment: float):
    """Measured and expected first-mode ring-down of a tip angle history theta [rad] at times [s]
    after a moment step [N*m] on a cantilever of damping ratio sc.finger.damping_ratio:
    ((successive overshoot ratio, exp(-2 pi zeta / sqrt(1 - zeta^2))), (period [s], 2 pi / omega_d))."""
    import math

    import numpy as np

    f, zeta = sc.finger, sc.finger.damping_ratio
    excess = np.asarray(theta) - moment * f.length / f.bending_stiffness
    peaks = [i for i in range(1, len(excess) - 1) if excess[i - 1] < excess[i] > excess[i + 1] and excess[i] > 0]
    omega1 = 1.8751**2 * math.sqrt(f.bending_stiffness / (f.mass_per_length * f.length**4))
    decay = (excess[peaks[1]] / excess[peaks[0]], math.exp(-2 * math.pi * zeta / math.sqrt(1 - zeta**2)))
    period = (times[peaks[1]] - times[peaks[0]], 2 * math.pi / (omega1 * math.sqrt(1 - zeta**2)))
    return decay, period


def ramped(env: str, ramp_s: float):
    """Undamped finger, gravity off, moment ramped to 0.5 mN*m over ramp_s [s] (few high modes
    excited), in the medium `env` (lines of the [environment] table); one output at ramp_s."""
    from trhbench.testing.scenarios import moment_scenario

    moment = f'{{ times = [0, {ramp_s}], values = ["0 N*m", "0.5 mN*m"] }}'
    return moment_scenario(moment=moment, env=env, zeta=0.0, duration=f"{ramp_s} s", interval=f"{ramp_s} s")
