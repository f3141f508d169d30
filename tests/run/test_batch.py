"""Batched cases: several cases of one backend in one worker process give the records of one
process per case (timings aside), and a case that crashes or hangs inside a batch still gets its
own row while the other cases of the batch run."""
import json
import os
import subprocess
import sys

import pytest

from helpers import pythonpath, started_with_a_record
from fake_backends import Straight
from test_runner_parallel import SHORT, available, without_timings
from trhbench.run.runner import Case, batches, run_cases
from trhbench.spec.fields import Choice, Integer

ENV = dict(os.environ, PYTHONPATH=pythonpath(__file__), TRHBENCH_BACKENDS="faulty=test_batch:Faulty")


class Faulty(Straight):
    """A finger that never moves and, with fault = crash / hang / raise, breaks at t >= 0.1 s."""

    settings_schema = {"fault": Choice("none", "what goes wrong", ("none", "crash", "hang", "raise")),
                       "n": Integer(1, "a label, so that a grid has several alike cases", ge=1)}

    def fail(self):
        from fake_backends import Crash, Hang, Raises

        faults = {"crash": Crash.fail, "hang": Hang.fail, "raise": Raises.fail}
        if self.settings["fault"] in faults:
            faults[self.settings["fault"]](self)


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    path = tmp_path_factory.mktemp("scen") / "short.toml"
    path.write_text(SHORT)
    return str(path)


def bench(*args):
    return subprocess.run([sys.executable, "-m", "trhbench.cli", *args], capture_output=True, text=True,
                          env=ENV, timeout=300)


def test_batches_keep_one_backend_and_fill_the_pool():
    cases = [Case("s", "analytic", {"points": n}) for n in (3, 5, 7, 9, 11)] + [Case("s", "lagrangian")]
    assert batches(cases, 1, 2) == [[0], [1], [2], [3], [4], [5]]
    assert batches(cases, 10, 2) == [[0, 2, 4], [1, 3], [5]]  # every other case: coarse and fine mix
    assert batches(cases, 2, 1) == [[0, 3], [1, 4], [2], [5]]


def test_batched_and_unbatched_records_agree(short):
    cases = [Case(short, "analytic", {"points": n}) for n in (5, 9, 17)] + [Case(short, "lagrangian", {"rtol": 1e-5})]
    if available("mujoco_chain"):
        cases += [Case(short, "mujoco_chain", {"n_links": n}, quick=True) for n in (3, 4, 6)]
    alone, batched = run_cases(cases, batch=1), run_cases(cases, batch=3, workers=2)
    assert [r["status"] for r in batched] == ["ok"] * len(cases)
    assert [without_timings(r) for r in batched] == [without_timings(r) for r in alone]
    assert all(r["metrics"]["wall_s"] > 0 and r["metrics"]["setup_s"] >= 0 for r in batched)  # timed per case


def faulty_sweep(tmp_path, n: str, faults: str, batch: int, timeout: int) -> list[dict]:
    """The records of `bench sweep` over the faulty backend's grid n x fault, in batches of `batch`."""
    scen = tmp_path / "short.toml"
    scen.write_text(SHORT)
    proc = bench("sweep", "--scenario", str(scen), "--grid", f"faulty.n={n}", "--grid", f"faulty.fault={faults}",
                 "--batch", str(batch), "--workers", "1", "--timeout", str(timeout), "--out", str(tmp_path / "run"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads((tmp_path / "run" / "results.json").read_text())["records"]


def test_a_crash_inside_a_batch_is_its_own_row_and_the_rest_run(tmp_path):
    records = faulty_sweep(tmp_path, "1,2,3", "none,crash,raise", batch=9, timeout=20)
    got = [(r["settings"]["n"], r["settings"]["fault"], r["status"]) for r in records]
    assert got == [(n, fault, status) for n in (1, 2, 3)
                   for fault, status in (("none", "ok"), ("crash", "failed"), ("raise", "failed"))]
    assert all("SIGSEGV" in r["message"] for r in records if r["settings"]["fault"] == "crash")
    assert all("solver diverged" in r["message"] for r in records if r["settings"]["fault"] == "raise")


def test_a_hang_inside_a_batch_times_out_alone_and_the_rest_run(tmp_path):
    records = faulty_sweep(tmp_path, "1,2", "none,hang", batch=4, timeout=3)
    got = [(r["settings"]["fault"], r["status"]) for r in records]
    assert got == [("none", "ok"), ("hang", "timeout"), ("none", "ok"), ("hang", "timeout")]
    assert all("3 s case timeout" in r["message"] for r in records if r["status"] == "timeout")


def test_automatic_batches_only_for_backends_that_declare_batch_safe():
    cases = [Case("s", "taichi_mpm", {"cells_per_thickness": n}) for n in (3, 5, 7)]  # Taichi's global runtime
    assert batches(cases, None, 1) == [[0], [1], [2]]
    assert batches([Case("s", "analytic", {"points": n}) for n in (3, 5, 7)], None, 1) == [[0, 1, 2]]
    if available("mujoco_chain"):
        chain = [Case("s", "mujoco_chain", {"n_links": n}) for n in range(2, 8)]
        assert batches(chain, None, 2) == [[0, 2, 4], [1, 3, 5]]


def test_an_interrupted_batched_sweep_resumes_to_the_uninterrupted_records(tmp_path):
    """Ctrl-C kills the batch processes and keeps the cases they reported; --resume runs the rest."""
    import signal

    scen = tmp_path / "long.toml"  # 50 load steps: most of a second a case, long enough to interrupt
    scen.write_text(SHORT.replace('"0.1 s"', '"0.5 s"').replace('"0.05 s"', '"10 ms"'))
    grid = ["sweep", "--scenario", str(scen), "--grid", "analytic.points=3,5,7,9,11,13", "--workers", "1",
            "--batch", "6"]
    cut = tmp_path / "cut"
    proc = started_with_a_record(grid, cut, env=ENV)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    partial = json.loads((cut / "results.json").read_text())
    assert partial["manifest"]["batch"] == 6 and 1 <= len(partial["records"]) < 6
    assert bench("sweep", "--resume", str(cut)).returncode == 0
    assert bench(*grid, "--out", str(tmp_path / "whole")).returncode == 0
    a = json.loads((tmp_path / "whole" / "results.json").read_text())["records"]
    b = json.loads((cut / "results.json").read_text())["records"]
    assert [without_timings(r) for r in b] == [without_timings(r) for r in a]
