"""Worker processes start with one BLAS thread; importing the run layer leaves the caller's environment alone."""
import os
import subprocess
import sys

from trhbench.run.threads import ONE_THREAD

CLEAN = {k: v for k, v in os.environ.items() if k not in ONE_THREAD}
SHOW = "import os; print([os.environ.get(v) for v in {names!r}])"


def child(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=CLEAN, check=True).stdout.strip()


def test_a_worker_process_sets_one_blas_thread():
    code = "import trhbench.run.worker, sys; " + SHOW.format(names=ONE_THREAD) + "; print('numpy' in sys.modules)"
    assert child(code).splitlines() == [str(["1"] * len(ONE_THREAD)), "True"]


def test_importing_the_runner_sets_nothing_in_the_callers_environment():
    assert child("import trhbench.run.runner; " + SHOW.format(names=ONE_THREAD)) == str([None] * len(ONE_THREAD))


def test_the_fork_server_loads_the_thread_setting_first():
    from trhbench.run.runner import PRELOAD

    assert PRELOAD[0] == "trhbench.run.threads"
