"""The runner turns every misbehaving backend into a row and keeps the rest of the run."""
import json
import os
import subprocess
import sys

import pytest
from helpers import pythonpath

FAKES = {"crash": "Crash", "hang": "Hang", "nan": "Nan", "raises": "Raises", "needs_missing": "NeedsMissing",
         "cannot": "CannotDoIt", "straight": "Straight"}
ENV = dict(os.environ, PYTHONPATH=pythonpath(__file__),
           TRHBENCH_BACKENDS=",".join(f"{k}=fake_backends:{v}" for k, v in FAKES.items()))


def bench(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "trhbench.cli", *args], capture_output=True, text=True,
                          env=ENV, timeout=timeout)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    scen = out / "short.toml"
    scen.write_text('id = "short-v1"\n[actuator]\npressure = "30 kPa"\n[simulation]\nduration = 0.2\noutput_interval = 0.05\n')
    args = ["run", "--scenario", str(scen), "--timeout", "10", "--out", str(out)]
    for name in [*FAKES, "analytic"]:
        args += ["--backend", name]
    proc = bench(*args)
    assert proc.returncode == 0, proc.stderr
    return out, proc


def records(run_dir):
    doc = json.loads((run_dir[0] / "results.json").read_text())
    return {r["backend"]: r for r in doc["records"]}, doc


@pytest.mark.parametrize("backend, status, words", [
    ("crash", "failed", "SIGSEGV"), ("hang", "timeout", "10 s"), ("nan", "failed", "non-finite"),
    ("raises", "failed", "solver diverged"), ("needs_missing", "skipped", "no_such_engine_xyz"),
    ("cannot", "unsupported", "no fluid model"),
])
def test_each_fault_becomes_a_row(run_dir, backend, status, words):
    rec = records(run_dir)[0][backend]
    assert rec["status"] == status and words in rec["message"]


def test_the_good_cases_survive_the_bad_ones(run_dir):
    recs = records(run_dir)[0]
    assert recs["analytic"]["status"] == "ok" and recs["straight"]["status"] == "ok"
    assert recs["straight"]["metrics"]["tip_angle_deg"] == pytest.approx(0.0)
    assert recs["analytic"]["metrics"]["tip_angle_error_pct"] == pytest.approx(0.0, abs=1e-6)


def test_results_carry_manifest_series_shape_and_hash(run_dir):
    recs, doc = records(run_dir)
    assert doc["schema_version"] == 1
    assert {"commit", "python", "cpu", "versions", "date_utc", "command"} <= set(doc["manifest"])
    rec = recs["analytic"]
    assert len(rec["spec_hash"]) == 16 and rec["settings"] == {"points": 41}
    assert set(rec["series"]) == {"t_s", "tip_angle_deg", "pressure_pa", "contact_force_n"}
    assert rec["series"]["t_s"] == pytest.approx([0, 0.05, 0.1, 0.15, 0.2])
    assert set(rec["shape"]) >= {"s_m", "x_m", "z_m", "curvature_1pm"}
    assert rec["metrics"]["realtime_factor"] > 0 and rec["metrics"]["setup_s"] >= 0
    assert (run_dir[0] / "results.csv").read_text().count("\n") == len(recs) + 1


def test_strict_exit_status_reports_failures(run_dir, tmp_path):
    scen = run_dir[0] / "short.toml"
    proc = bench("run", "--scenario", str(scen), "--backend", "raises", "--strict", "--out", str(tmp_path))
    assert proc.returncode == 1
    proc = bench("run", "--scenario", str(scen), "--backend", "straight", "--strict", "--out", str(tmp_path), "--force")
    assert proc.returncode == 0


def test_report_writes_markdown(run_dir):
    proc = bench("report", str(run_dir[0]))
    assert proc.returncode == 0
    text = (run_dir[0] / "report.md").read_text()
    assert "| analytic | ok |" in text and "timeout" in text


def test_settings_override_from_the_command_line(run_dir, tmp_path):
    scen = run_dir[0] / "short.toml"
    proc = bench("run", "--scenario", str(scen), "--backend", "analytic", "--set", "analytic.points=11",
                 "--out", str(tmp_path))
    rec = json.loads((tmp_path / "results.json").read_text())["records"][0]
    assert proc.returncode == 0 and rec["settings"] == {"points": 11} and len(rec["shape"]["x_m"]) == 11
    bad = bench("run", "--scenario", str(scen), "--set", "nosuch.points=3", "--out", str(tmp_path))
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


def test_invalid_setting_override_is_rejected_before_any_case(run_dir, tmp_path):
    scen = run_dir[0] / "short.toml"
    proc = bench("run", "--scenario", str(scen), "--backend", "analytic", "--set", "analytic.points=1",
                 "--out", str(tmp_path / "never"))
    assert proc.returncode == 2 and "analytic.points = 1" in proc.stderr and ">= 3" in proc.stderr
    assert not (tmp_path / "never").exists()
