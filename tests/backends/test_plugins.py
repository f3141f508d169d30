"""A third-party backend plugs in through the `trhbench.backends` entry-point group, no trhbench file edited,
and its author checks it on the shipped physics contract (`trhbench.testing.check_backend`).

The plugin is a distribution made by hand in tmp_path (a module and its *.dist-info with
entry_points.txt) and put on the path with PYTHONPATH, as `pip install` of a plugin would do.
"""
from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from trhbench.backends.base import Backend, Observation
from trhbench.physics import actuation
from trhbench.testing import check_backend

PLUGIN = '''
from trhbench.backends.analytic import QuasiStaticElastica


class Plugged(QuasiStaticElastica):
    """The analytic solution under another name: a working third-party backend."""

    @classmethod
    def version(cls):
        return "plugged 0.1"
'''
# a working plugin, one whose module is not installed, and one whose value is not module:Class
ENTRY_POINTS = """[trhbench.backends]
plugged = trhbench_plugin_demo:Plugged
ghost = trhbench_plugin_absent:Nothing
malformed = trhbench_plugin_demo
analytic = trhbench_plugin_demo:Plugged
"""


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """A folder holding the plugin's module and its *.dist-info."""
    site = tmp_path_factory.mktemp("site")
    (site / "trhbench_plugin_demo.py").write_text(PLUGIN, encoding="utf-8")
    info = site / "trhbench_plugin_demo-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: trhbench-plugin-demo\nVersion: 0.1\n", encoding="utf-8")
    (info / "entry_points.txt").write_text(ENTRY_POINTS, encoding="utf-8")
    return site


@pytest.fixture(scope="module")
def env(site):
    clean = {k: v for k, v in os.environ.items() if k != "TRHBENCH_BACKENDS"}
    return dict(clean, PYTHONPATH=os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")])))


def bench(env, *args, cwd):
    return subprocess.run([sys.executable, "-m", "trhbench.cli", *args], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=120)


def test_plugin_and_broken_plugins_are_listed(env, tmp_path):
    proc = bench(env, "list", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = {line.split()[0]: line for line in proc.stdout.splitlines() if line.startswith("  ")}
    assert "plugged 0.1" in rows["plugged"]
    assert "unavailable" in rows["ghost"] and "trhbench_plugin_absent" in rows["ghost"]
    assert "unavailable" in rows["malformed"]
    assert "scipy" in rows["analytic"], "a plugin must not replace a built-in backend"


def test_plugin_runs_like_a_builtin(env, tmp_path):
    out = tmp_path / "run"
    proc = bench(env, "run", "--scenario", "fold_inflation", "--backend", "plugged", "--backend", "ghost",
                 "--quick", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    records = {r["backend"]: r for r in json.loads((out / "results.json").read_text())["records"]}
    assert records["plugged"]["status"] == "ok"
    assert records["plugged"]["metrics"]["tip_angle_deg"] > 0
    assert records["ghost"]["status"] == "skipped"


class Arc(Backend):
    """A third-party backend written from scratch: the static circular arc of curvature M / EI, no contact."""

    quasi_static = True  # buoyancy undeclared (None): air's is not refused, and gravity is off where it bends
    models_obstacles = models_friction = models_out_of_plane_gravity = reports_contact_force = False
    contract = {
        "arc": [dict(scenario=dict(moment="5 mN*m", duration=0.3), tip=1e-9, shape=1e-9)],
        "propped": [],  # no contact
        "propped_friction": [],  # no contact
        "unshipped": dict(unsupported="obstacles"),
    }
    stiffness_factor = 1.0  # (1) on EI

    def build(self):
        self.actuation, self.theta = actuation.Actuation(self.scenario), 0.0

    def advance(self, t_s):
        f = self.scenario.finger
        self.theta = self.actuation.moment(t_s, self.theta) * f.length / (self.stiffness_factor * f.bending_stiffness)
        self.steps += 1

    def observe(self):
        s = np.linspace(0.0, self.scenario.finger.length, 21)
        if self.theta == 0:
            return Observation(s, s.copy(), 0 * s, 0.0)
        r = self.scenario.finger.length / self.theta
        return Observation(s, r * np.sin(s / r), -r * (1 - np.cos(s / r)), self.theta)


class TwiceAsStiff(Arc):
    """A wrong backend: the arc of a finger twice as stiff as the scenario's."""

    stiffness_factor = 2.0


def test_a_third_party_backend_passes_the_shipped_checker():
    assert check_backend(Arc) == ["arc-0", "unshipped-0"]


def test_the_entry_point_plugin_passes_the_checker_on_the_contract_it_inherits(site, monkeypatch):
    monkeypatch.syspath_prepend(str(site))
    plugged = importlib.import_module("trhbench_plugin_demo").Plugged  # the analytic backend's contract
    assert "propped-0" in check_backend(plugged, "plugged")


def test_a_wrong_backend_fails_the_checker_with_what_it_measured():
    with pytest.raises(AssertionError) as failed:
        check_backend(TwiceAsStiff)
    message = str(failed.value)
    assert message.startswith("TwiceAsStiff fails the physics contract:")
    assert "arc-0: arc: tip angle" in message and "relative error 0.5 over the bound 1e-09" in message
    assert "unshipped" not in message, "only the failing case is listed"


def test_a_malformed_contract_is_named_before_anything_runs():
    class Misspelt(Arc):
        contract = {**Arc.contract, "arc": [dict(scenario=dict(moment="5 mN*m"), tip=1e-9, tip_postion=1e-9)]}

    with pytest.raises(AssertionError, match="arc-0: unknown key 'tip_postion'; arc reads"):
        check_backend(Misspelt)


@pytest.mark.parametrize("body, named", [("models_frction = True", "models_frction"),
                                         ("reports_contact_forces = True", "reports_contact_forces"),
                                         ('why_not = {"models_drags": "no fluid"}', "why_not['models_drags']")])
def test_a_misspelt_capability_is_a_type_error_when_the_class_is_made(body, named):
    with pytest.raises(TypeError) as refused:
        exec(f"class Typo(Backend):\n    {body}\n", {"Backend": Backend})
    assert named in str(refused.value) and "models_friction, models_out_of_plane_gravity" in str(refused.value)
