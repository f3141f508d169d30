"""Each backend's NumPy path against its numba kernel: the same motion where numba is missing.

`trhbench.backends.kernels.compiled` returns None without numba; patching it so makes a backend take
its NumPy path. Both paths run the same short case, in air (the chains' joint kernels) and in sea
water with a box under the finger (fluid kernels, and the chain's contact path), to round-off.
"""
from __future__ import annotations

import importlib

import numpy as np
import pytest

from trhbench.backends import registry
from trhbench.run.simulate import simulate
from trhbench.testing.scenarios import moment_scenario

# backends whose per-step work has a compiled kernel with a NumPy twin (pyelastica's needs numba itself)
WITH_FALLBACK = {"pybullet_chain": "trhbench.backends.pybullet", "pymunk": "trhbench.backends.pymunk",
                 "exudyn_beam": "trhbench.backends.exudyn", "mujoco_rod": "trhbench.backends.mujoco",
                 "mujoco_chain": "trhbench.backends.mujoco"}
BOX = '[[obstacles]]\nsize = ["20 mm", "40 mm", "20 mm"]\nposition = ["80 mm", "0 mm", "-16 mm"]\n'
CASES = {"air": dict(), "sea water": dict(env='medium = "sea_water"', gravity="[0, 0, -9.81]", obstacles=BOX)}


def final(name, scenario) -> dict:
    return simulate(scenario, name, quick=True).final


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("name", list(WITH_FALLBACK))
def test_the_numpy_path_moves_like_the_compiled_kernel(name, case, monkeypatch):
    if registry.missing(name) or importlib.util.find_spec("numba") is None:
        pytest.skip(f"{name} or numba not installed")
    sc = moment_scenario(moment="3 mN*m", duration="0.2 s", interval="0.1 s", zeta=0.5, **CASES[case])
    compiled = final(name, sc)
    monkeypatch.setattr(importlib.import_module(WITH_FALLBACK[name]), "compiled", lambda function: None)
    numpy_path = final(name, sc)
    assert numpy_path["tip_angle_rad"] == pytest.approx(compiled["tip_angle_rad"], rel=1e-9, abs=1e-12)
    for key in ("x_m", "z_m"):
        assert np.allclose(numpy_path[key], compiled[key], rtol=1e-9, atol=1e-12), key
    if compiled.get("contact_force_n") is not None:
        assert np.allclose(numpy_path["contact_force_n"], compiled["contact_force_n"], rtol=1e-7, atol=1e-12)
