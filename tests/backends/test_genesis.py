"""genesis_fem against independent values: the muscle material's active stress gives the tip angle
of CalculiX C3D4 under the same load on the same tets (engine error), and a couple (no length
change of the centreline); refused physics and the missing extra are reported with their reasons.

The engine tests are skipped without the opt-in extra (make genesis).
"""
from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from trhbench.testing.scenarios import make
from trhbench.backends import registry
from trhbench.backends.base import unsupported_reason
from trhbench.backends.contract_cases import BOX_13
from trhbench.run.simulate import simulate
from trhbench.testing.contract import scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import same_mesh  # noqa: E402  (the C3D4 decks of the same-mesh benchmark)

SHAPE = (10, 1, 1)  # hexahedra: coarse, so that the explicit steps fit a test's minute


@pytest.fixture(scope="module")
def settled():
    """(scenario, moment [N*m], trace) of genesis_fem under the same-mesh moment (elastica tip angle
    0.5 rad), gravity off, critically damped, settled by 0.3 s; one run for the tests below."""
    pytest.importorskip("genesis")
    shape, duration = SHAPE, 0.3
    _, moment = same_mesh.scenario()
    sc = scenario(moment=f"{moment!r} N*m", duration=duration, interval=duration / 3, zeta=1.0)
    settings = dict(zip(("elements_length", "elements_width", "elements_thickness"), shape))
    return sc, moment, simulate(sc, "genesis_fem", settings)


@pytest.mark.skipif(shutil.which("ccx") is None, reason="CalculiX (ccx) is not installed")
def test_muscle_moment_matches_c3d4_under_the_same_active_stress(settled):
    sc, moment, trace = settled
    c3d4, _ = same_mesh.ccx_active_tip(sc.finger, SHAPE, moment)
    # measured +1.6 % on 20x1x2 (the explicit solver's own error: dynamics settled, same tets)
    assert trace.final["tip_angle_rad"] == pytest.approx(c3d4, rel=0.05)


def test_muscle_moment_is_a_couple(settled):
    sc, _, trace = settled
    x, z = np.asarray(trace.final["x_m"]), np.asarray(trace.final["z_m"])
    stretch = np.hypot(np.diff(x), np.diff(z)).sum() / sc.finger.length - 1
    # a net axial force N would stretch the centreline by N / (E A); the bend itself changes it by O(theta^2 h / L)
    assert abs(stretch) < 1e-3
    assert trace.final["tip_angle_rad"] > 0.05  # it did bend, toward -z
    assert trace.final["contact_force_n"] is None


def test_a_box_under_the_tip_holds_it():
    pytest.importorskip("genesis")
    # the propped cantilever: the box's top 1 um under the finger, the tip couple pressing it down
    sc = scenario(moment="5 mN*m", duration=0.3, interval=0.1, zeta=1.0, box=BOX_13)
    free = scenario(moment="5 mN*m", duration=0.3, interval=0.1, zeta=1.0)
    held, sag = (simulate(s, "genesis_fem", {}).final for s in (sc, free))
    assert sag["z_m"][-1] < -2e-3  # free, the tip sinks millimetres
    assert abs(held["z_m"][-1]) < 5e-5  # measured 14 um above (contact_softness 10 um)
    assert held["contact_force_n"] is None


def test_fluid_loads_and_friction_are_refused_with_the_reason():
    cls = registry.load_class("genesis_fem")
    water = make('[actuator]\nmodel = "constant_moment"\nmoment = "1 mN*m"\n[environment]\nmedium = "fresh_water"\n')
    assert "no fluid model" in unsupported_reason(cls, water)
    box = (("20 mm", "40 mm", "20 mm"), ("100 mm", "0 mm", "-13 mm"))
    assert unsupported_reason(cls, scenario(moment="1 mN*m", box=box)) is None
    assert "coup_friction" in unsupported_reason(cls, scenario(moment="1 mN*m", box=box, friction=0.3))


def test_missing_extra_names_the_install_command(monkeypatch):
    cls = registry.load_class("genesis_fem")
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "genesis" else real(name, *a))
    assert any("make genesis" in m and "constraints-genesis.txt" in m for m in registry._missing_requirements(cls))
