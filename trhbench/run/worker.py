"""Runs one scenario x backend case in its own process: `python -m trhbench.run.worker CASE.json OUT.json`.

Writes the case's `Trace` (raw observations and timings, no metrics) to OUT.json; the parent turns
it into a record. A crash, hang or NaN in the engine can only take this process down.

A batch (`{"batch": [case, ...]}` in CASE.json, OUT a folder) runs its cases one after another in
this process and writes each trace to OUT/<k>.json the moment it finishes, so a crash in case k
loses none of the cases before it.
"""
from __future__ import annotations

from trhbench.run import threads  # noqa: F401  (before anything imports NumPy: one BLAS thread)

import json  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
import traceback  # noqa: E402

from trhbench import spec
from trhbench.backends import registry
from trhbench.backends.base import Unsupported
from trhbench.run.simulate import Session
from trhbench.spec import output_times


def _version(name: str) -> str | None:
    try:
        return registry.load_class(name).version()
    except Exception:  # an engine that cannot even report its version still gets its row
        return None


def run(case: dict) -> dict:
    """One case through `simulate`: the trace as a dict with a status and message."""
    scenario = spec.load(case["scenario"])
    name = case["backend"]
    out = {"status": "ok", "message": "", "notes": [], "frames": [], "settings": {}}
    session = None
    try:
        session = Session(scenario, name, case.get("settings", {}), quick=case.get("quick", False))
        session.build()
        for t in output_times(scenario):
            session.step_to(float(t))
    except Unsupported as exc:
        out.update(status="unsupported", message=str(exc))
    except MemoryError as exc:  # the worker's address-space limit (`limit`): a failed row that says so
        out.update(status="failed", message=f"MemoryError: out of memory under the worker's limit ({_limit_text()}; "
                                            f"--memory-limit raises it) {exc}".strip())
    except Exception as exc:  # every engine error becomes a failed row, never a lost run
        where = traceback.extract_tb(exc.__traceback__)[-1]
        out.update(status="failed", message=f"{type(exc).__name__}: {exc} (at {where.filename}:{where.lineno})")
    finally:
        if session is not None:
            out.update(session.close().to_dict(), status=out["status"], message=out["message"])
    if out.get("backend_version") is None:
        out["backend_version"] = _version(name)
    return out


def _limit_text() -> str:
    import resource

    soft = resource.getrlimit(resource.RLIMIT_AS)[0]
    return "none" if soft == resource.RLIM_INFINITY else f"{soft / 2**30:.3g} GiB"


def reference_job(job: dict) -> dict:
    """One part ("static" or "dynamic") of a scenario's references, with a status."""
    from trhbench import reference

    try:
        scenario = spec.load(job["scenario"])
        return {"status": "ok", "reference": getattr(reference, job["reference"])(scenario)}
    except Exception as exc:  # overflow-sized inputs and the like: a problem on the scenario, not a crash
        return {"status": "failed", "message": f"{type(exc).__name__}: {exc}"}


def dispatch(job: dict) -> dict:
    """A reference job or a case."""
    return reference_job(job) if "reference" in job else run(job)


def run_batch(cases: list[dict], out_dir: str) -> None:
    """Each case through `run`, in order, its trace written to out_dir/<k>.json as it finishes."""
    for k, case in enumerate(cases):
        write_json(os.path.join(out_dir, f"{k}.json"), run(case))


def write_json(path: str, result: dict) -> None:
    """The result at path, whole or not at all (the parent polls for it while the worker runs)."""
    text = json.dumps(result)  # one C-encoder call: 2-3x faster than json.dump for many frames
    with open(path + ".part", "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(path + ".part", path)


PR_SET_PDEATHSIG = 1  # prctl option (linux/prctl.h): the signal this process gets when its parent dies
TIMEOUT_GRACE_S = 5.0  # (seconds) a worker ends itself this long after its timeout, should the parent not


def limit(limits: dict) -> None:
    """Bound this worker whatever happens to its parent: SIGKILL when the parent dies (Linux), an
    address-space limit `memory_bytes` (an allocation past it fails: MemoryError, a failed row), and
    SIGALRM (its default action ends the process) `timeout_s` + TIMEOUT_GRACE_S from now."""
    import resource
    import signal

    _die_with_parent(limits.get("parent_pid"))
    if limits.get("memory_bytes"):
        hard = resource.getrlimit(resource.RLIMIT_AS)[1]
        soft = limits["memory_bytes"] if hard == resource.RLIM_INFINITY else min(limits["memory_bytes"], hard)
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
    if limits.get("timeout_s"):
        signal.signal(signal.SIGALRM, signal.SIG_DFL)
        signal.setitimer(signal.ITIMER_REAL, limits["timeout_s"] + TIMEOUT_GRACE_S)


def _die_with_parent(parent_pid: int | None) -> None:
    """PR_SET_PDEATHSIG(SIGKILL); exit at once if the parent is already gone (it died before the call)."""
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the parent's pipe and the alarm still bound it
        return
    if parent_pid is not None and os.getppid() != parent_pid and not _forked_from(parent_pid):
        os._exit(1)  # reparented already (to init or a subreaper): the harness is gone


def _forked_from(parent_pid: int) -> bool:
    """Whether this process's parent is a child of parent_pid (the fork server of the harness)."""
    try:
        with open(f"/proc/{os.getppid()}/stat", encoding="ascii") as fh:
            return int(fh.read().rsplit(")", 1)[1].split()[1]) == parent_pid
    except (OSError, ValueError, IndexError):
        return True  # cannot tell (no /proc): do not end a healthy worker


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    with open(argv[0], encoding="utf-8") as fh:
        case = json.load(fh)
    limit(case.pop("limits", {}))
    if "batch" in case:
        run_batch(case["batch"], argv[1])
        return 0
    write_json(argv[1], dispatch(case))
    return 0


if __name__ == "__main__":
    sys.exit(main())
