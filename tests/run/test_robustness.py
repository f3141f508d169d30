"""Issue 32: runs that survive anything: one writer per run directory, bounded memory, no orphans.

Each test reproduces one observation of the issue (named in its docstring) and checks the fix.
"""
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from trhbench import cli
from trhbench.run import execution, runner
from helpers import pythonpath

FAKES = ("hang=fake_backends:Hang,straight=fake_backends:Straight,hog=fake_backends:Hog,"
         "limit=fake_backends:ReportsLimit")


@pytest.fixture
def marked_env():
    """A subprocess environment with a unique marker, so that every process of a run (the harness, the
    fork server, the workers) can be found in /proc afterwards."""
    mark = uuid.uuid4().hex
    env = dict(os.environ, PYTHONPATH=pythonpath(__file__), TRHBENCH_BACKENDS=FAKES, TRHBENCH_TEST_MARK=mark)
    return env


def marked(env) -> list[int]:
    """Pids of the live processes carrying this environment's marker."""
    needle = f"TRHBENCH_TEST_MARK={env['TRHBENCH_TEST_MARK']}".encode()
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/environ", "rb") as fh:
                environ = fh.read()
            with open(f"/proc/{pid}/stat", "rb") as fh:
                zombie = fh.read().rsplit(b")", 1)[1].split()[0] == b"Z"
        except OSError:
            continue
        if needle in environ and not zombie:
            found.append(int(pid))
    return found


def gone(env, within_s: float = 5.0) -> list[int]:
    """The marked processes still alive after waiting up to within_s [s] for them to end."""
    deadline = time.monotonic() + within_s
    while marked(env) and time.monotonic() < deadline:
        time.sleep(0.05)
    return marked(env)


def start(args: list, env, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "trhbench.cli", *args], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, **kw)


def wait_for(predicate, within_s: float = 60.0) -> None:
    deadline = time.monotonic() + within_s
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


@pytest.fixture(scope="module")
def slow_reference(tmp_path_factory):
    """A scenario whose static reference takes minutes (3000 schedule knots, each a solve)."""
    times = ", ".join(f"{i * 1e-3:.3f}" for i in range(3000))
    values = ", ".join(str(i % 7 * 1000) for i in range(3000))
    path = tmp_path_factory.mktemp("slow") / "slow.toml"
    path.write_text(f'id = "slowref-v1"\n[actuator]\npressure = {{times = [{times}], values = [{values}]}}\n'
                    '[simulation]\nduration = 3.0\noutput_interval = 0.05\n')
    return str(path)


# --- one writer per run directory ---------------------------------------------------------------


def test_a_second_writer_is_refused_naming_the_holder(tiny, tmp_path, marked_env):
    """Two `--out D` runs started together both passed the "holds an earlier run" check, and the
    slower one overwrote the faster; two `--resume C` at once lost one's records."""
    out = tmp_path / "run"
    first = start(["run", "--scenario", tiny, "--backend", "hang", "--timeout", "30", "--out", str(out)], marked_env)
    wait_for(lambda: (out / execution.LOCK_FILE).exists() and (out / execution.LOCK_FILE).read_text().strip())
    second = subprocess.run([sys.executable, "-m", "trhbench.cli", "run", "--scenario", tiny, "--backend",
                             "straight", "--out", str(out), "--force"], env=marked_env, capture_output=True, text=True,
                            timeout=120)
    assert second.returncode == 2, second.stderr
    assert f"in use by another bench process (pid {first.pid})" in second.stderr, second.stderr
    with pytest.raises(execution.RunDirError, match=f"--resume {out}: in use by another bench process"):
        execution.lock_run_dir(out, "--resume")  # what `--resume DIR` takes first
    first.send_signal(signal.SIGINT)
    first.communicate(timeout=60)
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--resume", str(out)]) == 0  # free again
    assert [r["backend"] for r in json.loads((out / "results.json").read_text())["records"]] == ["analytic"]


def test_the_lock_is_held_by_the_process_and_released_after_the_command(tiny, tmp_path):
    out = tmp_path / "run"
    assert execution.lock_run_dir(out) is True and execution.lock_run_dir(out) is False
    other = subprocess.run([sys.executable, "-c", "import sys; from trhbench.run import execution\n"
                            f"execution.lock_run_dir({str(out)!r})"], capture_output=True, text=True)
    assert other.returncode == 1 and f"pid {os.getpid()}" in other.stderr
    execution.release_run_dir(out)
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--out", str(out)]) == 0
    assert not execution._HELD


# --- no orphans ----------------------------------------------------------------------------------


def test_kill_9_of_the_harness_kills_its_workers(tiny, tmp_path, marked_env):
    """Workers detached into their own process groups, so after kill -9 of `bench` a 20 s case was
    still computing 57 s later."""
    out, log = tmp_path / "run", tmp_path / "stderr.txt"
    with open(log, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "trhbench.cli", "run", "--scenario", tiny, "--backend", "hang",
                                 "--timeout", "20", "--out", str(out)], env=marked_env, stdout=subprocess.DEVNULL,
                                stderr=err)
    wait_for(lambda: "references ready" in log.read_text())
    time.sleep(1.0)  # the first case is in its worker, hanging
    assert len(marked(marked_env)) >= 3  # the harness, its fork server, a worker
    proc.kill()
    proc.wait()
    assert gone(marked_env) == []


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_the_references_ends_the_run_at_once(slow_reference, tmp_path, marked_env, sig):
    """SIGTERM during the references exited 143 without the resume hint and left the reference
    workers running; a SIGINT at 5 s took effect at 54 s."""
    out = tmp_path / "run"
    env = dict(marked_env, TRHBENCH_CACHE=str(tmp_path / "cache"))
    proc = start(["run", "--scenario", slow_reference, "--backend", "analytic", "--out", str(out)], env)
    wait_for(lambda: len(marked(env)) >= 3)  # a reference worker runs
    time.sleep(0.5)
    sent = time.monotonic()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    took = time.monotonic() - sent
    assert proc.returncode == 130, err[-2000:]
    # 0.3-0.7 s on an idle 2-core machine (54 s before); up to 1.8 s measured with the other cores busy
    assert took < 3.0, f"{took:.2f} s"
    assert f"--resume {out}" in err and "Traceback" not in err
    assert json.loads((out / "results.json").read_text())["manifest"]["complete"] is False
    assert gone(env) == []
    assert not list(Path(runner.tempfile.gettempdir()).glob(f"trhbench-{proc.pid}-*"))  # its temporary directories


def test_sigterm_outside_a_run_is_an_interrupt(marked_env):
    """SIGTERM outside the run loop was the default kill (exit 143), skipping every cleanup."""
    code = ("import os, signal, time\nfrom trhbench import cli\nfrom trhbench.cli import list as command\n"
            "command.main = lambda args: (os.kill(os.getpid(), signal.SIGTERM), time.sleep(5))\n"
            "raise SystemExit(cli.main(['list']))\n")
    done = subprocess.run([sys.executable, "-c", code], env=marked_env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 130 and "interrupted" in done.stderr


def test_temporary_files_of_killed_processes_are_removed(tiny, tmp_path):
    """A kill during the write left a 177 MB temporary results file, and trhbench-* temporary
    directories leaked; resume and --force now remove them."""
    out = tmp_path / "run"
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--out", str(out)]) == 0
    for name in (".results.json.abc123", ".results.csv.x", ".records.partial.jsonl.y"):
        (out / name).write_text("half")
    (out / ".user-notes").write_text("mine")
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--resume", str(out)]) == 0
    assert sorted(p.name for p in out.glob(".*")) == [".trhbench.lock", ".user-notes"]
    (out / ".results.json.def456").write_text("half")
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--out", str(out), "--force"]) == 0
    assert not (out / ".results.json.def456").exists()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = Path(runner.tempfile.gettempdir()) / f"trhbench-{dead.stdout.strip()}-case-test"
    stale.mkdir()
    mine = runner.temp_dir("case")
    assert runner.remove_stale_temp_dirs() >= 1
    assert not stale.exists() and Path(mine.name).exists()
    mine.cleanup()


# --- bounded memory -----------------------------------------------------------------------------


def test_a_case_past_the_memory_limit_is_a_failed_row(tiny, tmp_path, marked_env):
    """`--set pymunk.n_links=100000000` was killed at 24 GB by the kernel; a case past the limit is
    now a failed row that says so, and the run goes on."""
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "trhbench.cli", "run", "--scenario", tiny, "--backend", "hog",
                           "--backend", "analytic", "--memory-limit", "1GiB", "--out", str(out)],
                          env=marked_env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    rows = {r["backend"]: r for r in json.loads((out / "results.json").read_text())["records"]}
    assert rows["hog"]["status"] == "failed" and "memory" in rows["hog"]["message"], rows["hog"]["message"]
    assert "1 GiB" in rows["hog"]["message"] and rows["analytic"]["status"] == "ok"


def test_workers_run_under_a_default_memory_limit(tiny, tmp_path, marked_env):
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "trhbench.cli", "run", "--scenario", tiny, "--backend", "limit",
                           "--workers", "2", "--out", str(out)], env=marked_env, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    message = json.loads((out / "results.json").read_text())["records"][0]["message"]
    assert f"RLIMIT_AS={runner.default_memory_limit(2)}" in message


@pytest.mark.parametrize("value", ["0", "12", "1e400GB", "5 parsecs", "10KB"])
def test_memory_limit_option_is_checked(tiny, tmp_path, capsys, value):
    with pytest.raises(SystemExit) as stop:
        cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--memory-limit", value, "--out", str(tmp_path)])
    assert stop.value.code == 2 and "--memory-limit" in capsys.readouterr().err


# --- the reference cache -------------------------------------------------------------------------

CORRUPT = {
    "{}": lambda entry: {}, "[]": lambda entry: [], "null": lambda entry: None, "a string": lambda entry: "168.5",
    "NaN": lambda entry: "NaN",
    "a plausible wrong value": lambda entry: {**entry, "reference": {**entry["reference"], "tip_angle_deg": 150.0}},
    "another spec hash": lambda entry: {**entry, "spec_hash": "0" * 16},
    "an empty reference": lambda entry: {**entry, "reference": {}},
    "a reference of strings": lambda entry: {**entry, "reference": {**entry["reference"], "tip_angle_deg": "x"}},
    "the raw reference of older versions": lambda entry: entry["reference"],
}


@pytest.fixture
def cache(tmp_path, monkeypatch, cached_entry):
    """A reference cache of this test's own, holding the tiny scenario's valid entry."""
    import shutil

    monkeypatch.setenv("TRHBENCH_CACHE", str(tmp_path / "cache"))
    (tmp_path / "cache" / "references").mkdir(parents=True)
    shutil.copy(cached_entry[0], tmp_path / "cache" / "references")
    return tmp_path / "cache" / "references"


@pytest.fixture(scope="module")
def cached_entry(tiny, tmp_path_factory):
    """The tiny scenario's valid cache entry (in the session's cache) and the metrics of a run with it."""
    out = tmp_path_factory.mktemp("cached") / "run"
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--out", str(out)]) == 0
    record = json.loads((out / "results.json").read_text())["records"][0]
    path = runner.cache_path(record["spec_hash"])
    return path, json.loads(path.read_text()), record["metrics"]


@pytest.mark.parametrize("name", list(CORRUPT))
def test_a_malformed_cache_entry_is_not_read(cached_entry, tmp_path, name):
    """A cache entry of {}, [] or null gave ok rows with every error metric null and was never
    recomputed; a plausible wrong value (150 deg for 168.5 deg) silently shifted every error; a
    string gave `failed: TypeError`; a NaN crashed `bench report`."""
    path, entry, _ = cached_entry
    assert runner.read_cached(path, entry["spec_hash"]) == (entry["reference"], None)
    corrupt = CORRUPT[name](entry)
    bad = tmp_path / path.name
    bad.write_text(corrupt if isinstance(corrupt, str) else json.dumps(corrupt))
    ref, why = runner.read_cached(bad, entry["spec_hash"])
    assert ref is None and why


def test_a_corrupt_cache_entry_is_computed_again_with_a_note(tiny, tmp_path, cache, cached_entry, capsys):
    good = cached_entry[2]
    path = next(cache.glob("v*.json"))
    entry = json.loads(path.read_text())
    entry["reference"]["tip_angle_deg"] = 150.0
    path.write_text(json.dumps(entry))
    out = tmp_path / "run"
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--out", str(out)]) == 0
    assert f"reference cache: {path}: its checksum does not match" in capsys.readouterr().err
    again = json.loads((out / "results.json").read_text())["records"][0]["metrics"]
    assert again["tip_angle_error_pct"] == good["tip_angle_error_pct"] is not None
    assert runner.read_cached(path, entry["spec_hash"])[0]["tip_angle_deg"] != 150.0  # stored again, valid


def test_bench_cache_verifies_and_clears(tmp_path, cache, capsys):
    assert cli.main(["cache", "--verify"]) == 0
    (cache / "v5-0123456789abcdef.json").write_text("{}")
    (cache / ".v5-0123456789abcdef.json.tmp1").write_text("half")  # an interrupted write
    capsys.readouterr()
    assert cli.main(["cache", "--verify"]) == 1
    captured = capsys.readouterr()
    assert "v5-0123456789abcdef.json: not a cache entry" in captured.out and "1 valid entry, 1 invalid" in captured.err
    assert cli.main(["cache", "--clear"]) == 0
    assert not list(cache.iterdir())


def test_a_worker_ends_itself_after_its_timeout(marked_env):
    """Timeouts hold even after the parent is gone: the worker's own alarm ends it."""
    code = ("from trhbench.run import worker\nworker.TIMEOUT_GRACE_S = 0\nworker.limit({'timeout_s': 0.3})\n"
            "import time\ntime.sleep(30)\n")
    started = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", code], env=marked_env, timeout=30)
    assert proc.returncode == -signal.SIGALRM and time.monotonic() - started < 10


def test_a_fresh_interpreter_worker_dies_with_its_parent(marked_env):
    """The death signal also holds for workers started without the fork server (Dask, no forkserver)."""
    code = ("import os, subprocess, sys, time\n"
            "child = ('import os, time\\nfrom trhbench.run import worker\\n'\n"
            "         f'worker.limit({{\"parent_pid\": {os.getpid()}}})\\ntime.sleep(60)\\n')\n"
            "subprocess.Popen([sys.executable, '-c', child])\ntime.sleep(60)\n")
    parent = subprocess.Popen([sys.executable, "-c", code], env=marked_env)
    wait_for(lambda: len(marked(marked_env)) >= 2)
    time.sleep(1.0)  # the child has set its death signal
    parent.kill()
    parent.wait()
    assert gone(marked_env) == []
