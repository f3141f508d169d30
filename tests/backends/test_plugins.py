"""A third-party backend plugs in through the `trhbench.backends` entry-point group, no trhbench file edited.

The plugin is a distribution made by hand in tmp_path (a module and its *.dist-info with
entry_points.txt) and put on the path with PYTHONPATH, as `pip install` of a plugin would do.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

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
def env(tmp_path_factory):
    site = tmp_path_factory.mktemp("site")
    (site / "trhbench_plugin_demo.py").write_text(PLUGIN, encoding="utf-8")
    info = site / "trhbench_plugin_demo-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: trhbench-plugin-demo\nVersion: 0.1\n", encoding="utf-8")
    (info / "entry_points.txt").write_text(ENTRY_POINTS, encoding="utf-8")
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
