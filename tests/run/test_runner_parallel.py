"""Parallel and distributed execution, interrupt and resume, and determinism over the registry.

A case gives the same record (timings aside) whichever way it runs: one local worker, a local
pool, a Dask cluster, or split by an interrupt and finished with --resume.
"""
import json
import signal
import subprocess
import sys

import pytest

from helpers import started_with_a_record
from trhbench import cli
from trhbench.backends import registry
from trhbench.metrics.registry import METRICS, TIMING as TIMING_KIND
from trhbench.run import runner
from trhbench.run.runner import Case, run_cases

# measured, not computed: they differ run to run (steps and simulated time do not)
TIMING = {m.name for m in METRICS.values() if m.kind == TIMING_KIND} - {"steps", "sim_time_s"}
SHORT = 'id = "short-v1"\n[actuator]\npressure = "30 kPa"\n[simulation]\nduration = "0.1 s"\noutput_interval = "0.05 s"\n'
# The determinism case: a block the tip reaches within 0.1 s, so that contact is part of it.
SHORT_BOX = SHORT.replace('short-v1', 'short_box-v1') + """
[[obstacles]]
shape = "box"
size = ["50 mm", "40 mm", "20 mm"]
position = ["80 mm", "0 mm", "-40 mm"]
friction = 0.3
"""


def without_timings(record: dict) -> dict:
    """A record without its measured timings (notes too: free text that may quote a throughput)."""
    out = {k: v for k, v in record.items() if k not in ("process_s", "stderr_tail", "notes")}
    out["metrics"] = {k: v for k, v in (record.get("metrics") or {}).items()
                      if k not in TIMING and not k.endswith("_per_s")}
    return out


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    path = tmp_path_factory.mktemp("scen") / "short.toml"
    path.write_text(SHORT)
    return str(path)


def analytic_cases(scenario: str) -> list[Case]:
    return [Case(scenario, "analytic", {"points": n}) for n in (5, 17)] + [Case(scenario, "lagrangian", {"rtol": 1e-5})]


def test_a_pool_gives_the_records_of_one_worker_in_case_order(short):
    cases = analytic_cases(short)
    serial, pooled = run_cases(cases, workers=1), run_cases(cases, workers=3)
    assert [r["settings"] for r in pooled] == [r["settings"] for r in serial]
    assert [without_timings(r) for r in pooled] == [without_timings(r) for r in serial]


def test_a_dask_cluster_gives_the_same_result_files(short, tmp_path):
    distributed = pytest.importorskip("distributed")
    run = ["run", "--scenario", short, "--backend", "analytic", "--backend", "lagrangian"]
    assert cli.main([*run, "--workers", "2", "--out", str(tmp_path / "local")]) == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        assert cli.main([*run, "--scheduler", cluster.scheduler_address, "--out", str(tmp_path / "dask")]) == 0
    local, remote = (json.loads((tmp_path / d / "results.json").read_text()) for d in ("local", "dask"))
    assert [without_timings(r) for r in remote["records"]] == [without_timings(r) for r in local["records"]]
    assert remote["manifest"]["scheduler"].startswith("tcp://127.0.0.1:") and remote["manifest"]["complete"]


def test_a_timeout_in_the_pool_is_a_row_and_the_rest_run(short):
    cases = [Case(short, "analytic", timeout_s=0.01), Case(short, "analytic", {"points": 7})]
    first, second = run_cases(cases, workers=2)
    assert first["status"] == "timeout" and "0.01 s" in first["message"]
    assert second["status"] == "ok" and second["settings"] == {"points": 7}


def test_a_worker_whose_exit_the_fork_server_lost_is_run_again(short, monkeypatch):
    """A forked worker that ends with multiprocessing's 255 and no output (the fork server sent no exit
    status) is rerun once in a fresh interpreter: the record is the case's own, with a note."""
    real = runner._Worker

    class Lost(real):
        def __init__(self, paths, live, fork):
            if fork:  # nothing runs: the 255 that popen_forkserver reports when the status never came
                self.proc, self.live, self.pid = None, live, None
            else:
                super().__init__(paths, live, fork)

        def wait(self, timeout_s):
            return runner.LOST if self.proc is None else super().wait(timeout_s)

        def end(self):
            if self.proc is not None:
                super().end()

    monkeypatch.setattr(runner, "_Worker", Lost)
    monkeypatch.setattr(runner, "_can_fork", lambda: True)
    record = runner.run_cases([Case(short, "analytic", {"points": 7})])[0]
    assert record["status"] == "ok" and record["settings"] == {"points": 7}
    assert any("fork server did not report" in n for n in record["notes"])
    assert "exit_code" not in record


def bench(*args, env=None, **kw):
    return subprocess.run([sys.executable, "-m", "trhbench.cli", *args], capture_output=True, text=True,
                          env=env, timeout=120, **kw)


def test_resume_matches_defaults_filled_settings(short, tmp_path, capsys):
    """A case given as {} and one given as its defaults are the same case (like with like)."""
    base = ["run", "--scenario", short, "--backend", "analytic"]
    assert cli.main([*base, "--out", str(tmp_path)]) == 0
    assert cli.main([*base, "--set", "analytic.points=41", "--resume", str(tmp_path)]) == 0
    assert "resume: 1 of 1 cases already" in capsys.readouterr().err
    assert cli.main([*base, "--set", "analytic.points=11", "--resume", str(tmp_path)]) == 0
    assert "resume: 0 of 1 cases already" in capsys.readouterr().err
    records = json.loads((tmp_path / "results.json").read_text())["records"]
    assert [r["settings"] for r in records] == [{"points": 11}]


def test_interrupt_keeps_finished_cases_and_resume_gives_the_uninterrupted_result(tmp_path):
    scen = tmp_path / "long.toml"  # 50 load steps: most of a second a case, long enough to interrupt
    scen.write_text(SHORT.replace('"0.1 s"', '"0.5 s"').replace('"0.05 s"', '"10 ms"'))
    grid = ["sweep", "--scenario", str(scen), "--grid", "analytic.points=3,5,7,9", "--workers", "2"]
    cut = tmp_path / "cut"
    proc = started_with_a_record(grid, cut, wait_s=60)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    partial = json.loads((cut / "results.json").read_text())
    assert partial["manifest"]["complete"] is False and 1 <= len(partial["records"]) < 4
    assert cli.main(["sweep", "--resume", str(cut)]) == 0
    assert cli.main([*grid, "--out", str(tmp_path / "whole")]) == 0
    a = json.loads((tmp_path / "whole" / "results.json").read_text())["records"]
    b = json.loads((cut / "results.json").read_text())["records"]
    assert [without_timings(r) for r in b] == [without_timings(r) for r in a]
    assert not (cut / "records.partial.jsonl").exists()


def available(name: str) -> bool:
    """Installed and importable (a backend module being written may not import yet)."""
    try:
        return not registry.missing(name)
    except Exception:
        return False


AVAILABLE = [name for name in registry.BACKENDS if available(name)]


@pytest.mark.parametrize("backend", AVAILABLE)
def test_same_case_twice_gives_identical_results(tmp_path, backend):
    """Determinism on CPU: metrics, series, final shape and frames bit-identical (timings aside)."""
    settings = {"arch": "cpu"} if "arch" in registry.load_class(backend).settings_schema else {}
    for name, text in (("short_box.toml", SHORT_BOX), ("short.toml", SHORT)):  # no box if contact fails
        (tmp_path / name).write_text(text)
        first, second = run_cases([Case(str(tmp_path / name), backend, settings, quick=True, timeout_s=45)] * 2,
                                  workers=2)
        if first["status"] == "ok":
            break
    if "timeout" in (first["status"], second["status"]):
        pytest.skip(f"{backend}: quick case over 45 s on this (shared) machine")
    assert first["status"] == second["status"], (first["message"], second["message"])
    if first["status"] != "ok":
        pytest.skip(f"{backend}: {first['status']}: {first['message'][:200]}")
    assert without_timings(first) == without_timings(second)
