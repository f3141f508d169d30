"""References are computed in the case machinery: a reference that fails or runs out of time becomes
a mark on its scenario, never a lost run, and computed ones are cached by spec hash."""
import json
import os
import subprocess
import sys
from pathlib import Path
from helpers import pythonpath

ENV = dict(os.environ, PYTHONPATH=pythonpath(__file__), TRHBENCH_BACKENDS="straight=fake_backends:Straight")
SHORT = 'id = "{id}"\n[actuator]\npressure = "30 kPa"\n[simulation]\nduration = 0.2\noutput_interval = 0.05\n'
SIDEWAYS = SHORT + "[environment]\ngravity = [0, -9.81, 0]\n"


def run(tmp_path, text, *backends, **env):
    scen = tmp_path / "case.toml"
    scen.write_text(text)
    args = ["run", "--scenario", str(scen), *sum((["--backend", b] for b in backends), []), "--out", str(tmp_path / "out")]
    proc = subprocess.run([sys.executable, "-m", "trhbench.cli", *args], capture_output=True, text=True,
                          env={**ENV, **env}, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads((tmp_path / "out" / "results.json").read_text())


def test_a_scenario_without_a_reference_keeps_its_rows(tmp_path):
    doc = run(tmp_path, SIDEWAYS.format(id="sideways-v1"), "analytic", "straight")
    rows = {r["backend"]: r for r in doc["records"]}
    assert rows["analytic"]["status"] == "unsupported" and "x–z plane" in rows["analytic"]["message"]
    assert rows["straight"]["status"] == "ok"
    assert any(n.startswith("no static reference") for n in rows["straight"]["notes"])
    (ref,) = doc["references"].values()
    assert "x–z plane" in ref["problem"]


def test_a_dynamic_reference_out_of_time_leaves_the_transient_unscored(tmp_path):
    doc = run(tmp_path, SHORT.format(id="budget-v1"), "straight", TRHBENCH_DYNAMIC_BUDGET_S="0.001")
    (record,) = doc["records"]
    assert record["status"] == "ok" and record["metrics"]["traj_rms_error_pct"] is None
    assert any("transient unscored" in n and "timeout" in n for n in record["notes"])
    cache = Path(os.environ["TRHBENCH_CACHE"]) / "references"
    assert not list(cache.glob(f"*{record['spec_hash']}.json")), "a timed-out reference is not cached"


def test_computed_references_are_cached_by_spec_hash(tmp_path):
    doc = run(tmp_path, SHORT.format(id="cached-v1"), "straight")
    (record,) = doc["records"]
    (path,) = (Path(os.environ["TRHBENCH_CACHE"]) / "references").glob(f"*{record['spec_hash']}.json")
    cached = json.loads(path.read_text())["reference"]
    assert cached["dynamic"]["tip_angle_deg"] == next(iter(doc["references"].values()))["dynamic"]["tip_angle_deg"]
    assert record["metrics"]["traj_rms_error_pct"] is not None
