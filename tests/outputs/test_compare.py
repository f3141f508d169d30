import copy
import json
import subprocess
import sys

import pytest

from trhbench.outputs import compare


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("base")
    proc = subprocess.run([sys.executable, "-m", "trhbench.cli", "run", "--backend", "lagrangian",
                           "--scenario", "fold_inflation", "--scenario", "underwater_drag", "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return out


def bench_compare(old, new, *extra):
    return subprocess.run([sys.executable, "-m", "trhbench.cli", "compare", str(old), str(new), *extra],
                          capture_output=True, text=True)


def test_identical_runs_do_not_regress(run):
    assert bench_compare(run, run).returncode == 0


def test_a_planted_regression_is_caught(run, tmp_path):
    doc = json.loads((run / "results.json").read_text())
    worse = copy.deepcopy(doc)
    rec = worse["records"][0]
    rec["metrics"]["tip_angle_error_pct"] = rec["metrics"]["tip_angle_error_pct"] * 1.5 + 1.0
    (tmp_path / "results.json").write_text(json.dumps(worse))
    proc = bench_compare(run, tmp_path, "--threshold", "5%")
    assert proc.returncode == 1
    assert "REGRESSED" in proc.stdout and "tip_angle_error_pct" in proc.stdout


def test_a_failed_case_is_a_regression(run, tmp_path):
    doc = json.loads((run / "results.json").read_text())
    doc["records"][1]["status"] = "failed"
    (tmp_path / "results.json").write_text(json.dumps(doc))
    assert bench_compare(run, tmp_path).returncode == 1


def test_small_absolute_changes_are_noise_not_regressions():
    rows = compare.compare(
        {"records": [{"scenario": "s", "backend": "b", "status": "ok", "settings": {}, "metrics": {"tip_angle_error_pct": 0.001}}]},
        {"records": [{"scenario": "s", "backend": "b", "status": "ok", "settings": {}, "metrics": {"tip_angle_error_pct": 0.002}}]})
    assert not any(r.regressed for r in rows)
