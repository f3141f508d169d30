"""The execution engine of `bench run` and `bench sweep`: cases into a run directory, safely.

Run-directory semantics (docs/results-format.md):

- a new run refuses a directory that holds a previous run (`claim_run_dir`), unless `force`, which
  removes the old run's outputs first; the command's default directory is scratch and is replaced;
- finished records are appended to DIR/records.partial.jsonl as they come, so an interrupt
  (Ctrl-C, SIGTERM: exit 130) or a crash keeps them; `resume` runs only what is missing;
- `resume` never drops a finished record: those of cases not in this invocation are kept in
  results.json under `other_records`;
- results.json is replaced atomically, and once an interrupt is being handled further signals
  are held off until it is written;
- one process at a time writes a run directory: `lock_run_dir` takes an advisory lock on
  DIR/.trhbench.lock before any check and holds it until the command ends.
"""
from __future__ import annotations

import fcntl
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from contextlib import closing, contextmanager
from pathlib import Path

from trhbench import spec
from trhbench.run import costs, results
from trhbench.run.runner import Case, case_key, iter_cases, record_key, resolved_settings

JOURNAL = "records.partial.jsonl"  # one finished record per line, removed once results.json is complete
INTERRUPTED = 130  # exit status after Ctrl-C, as a shell reports SIGINT
# What a run, its report and its sweep leave in a run directory (`force` removes exactly these).
RUN_FILES = ("results.json", "results.csv", JOURNAL, "report.md", "plots", "sweep.json", "sweep.md",
             "sweep_plan.json", "validation.md", "scenarios")


LOCK_FILE = ".trhbench.lock"  # flock'ed by the one process writing the directory; holds its pid
_HELD: dict[str, int] = {}  # resolved directory -> lock file descriptor, for the directories this process owns


class RunDirError(ValueError):
    """A run directory that cannot be used as asked (exit status 2)."""


# --- ownership -----------------------------------------------------------------------------------


def lock_run_dir(run_dir: Path, option: str = "--out") -> bool:
    """Own run_dir until `release_run_dir` (or the process ends): an exclusive `flock` on
    DIR/.trhbench.lock, the directory created if needed. Returns False if this process owned it
    already. RunDirError names the pid of another process that owns it."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise RunDirError(f"{option} {run_dir}: exists and is not a directory")
    key = str(run_dir.resolve())
    if key in _HELD:
        return False
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(run_dir / LOCK_FILE, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    except OSError as exc:
        raise RunDirError(f"{option} {run_dir}: cannot write there: {exc.strerror or exc}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise RunDirError(f"{option} {run_dir}: in use by another bench process (pid {holder}); wait until it "
                          "ends, or use another directory") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    _HELD[key] = fd
    return True


def release_run_dir(run_dir: Path | None = None) -> None:
    """Give up the lock of run_dir (None: of every directory this process owns)."""
    keys = list(_HELD) if run_dir is None else [str(Path(run_dir).resolve())]
    for key in keys:
        fd = _HELD.pop(key, None)
        if fd is not None:
            os.close(fd)  # closing the descriptor releases the flock


# --- the run directory ---------------------------------------------------------------------------


def previous_run_files(run_dir: Path) -> list[str]:
    """The outputs of an earlier run found in run_dir."""
    return [name for name in RUN_FILES if (Path(run_dir) / name).exists()]


def claim_run_dir(run_dir: Path, *, force: bool = False, option: str = "--out") -> Path:
    """Make run_dir ready for a new run: locked (`lock_run_dir`), then refused if it holds a run
    (unless `force`: cleared, stale temporary files too) or cannot be written."""
    run_dir = Path(run_dir)
    lock_run_dir(run_dir, option)
    found = previous_run_files(run_dir) if run_dir.is_dir() else []
    if found and not force:
        raise RunDirError(f"{option} {run_dir}: holds a previous run ({', '.join(found)}); use --resume {run_dir} "
                          "to finish or extend it, --force to replace it, or another directory")
    check_writable(run_dir, option)
    for name in found:
        _remove(run_dir / name)
    remove_stale_temporaries(run_dir)
    return run_dir


def remove_stale_temporaries(run_dir: Path) -> list[str]:
    """Remove the temporary files an interrupted atomic write left in run_dir (`.results.json.XXXX`);
    only called by the process that owns the directory, so none of them is being written."""
    names = [f".{name}." for name in RUN_FILES + ("sweep_plan.json",)]
    stale = [p for p in Path(run_dir).glob(".*") if p.is_file() and any(p.name.startswith(n) for n in names)]
    for path in stale:
        path.unlink(missing_ok=True)
    return [p.name for p in stale]


def check_writable(run_dir: Path, option: str = "--out") -> None:
    """Create run_dir if needed and check a file can be written there (RunDirError otherwise)."""
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=run_dir):
            pass
    except OSError as exc:
        raise RunDirError(f"{option} {run_dir}: cannot write there: {exc.strerror or exc}") from None


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)


# --- progress ------------------------------------------------------------------------------------


class Progress:
    """Cases done, failed and an ETA on stderr: a tqdm bar on a terminal, plain lines otherwise."""

    def __init__(self, total: int, done: int = 0, stream=None, expected_s: float | None = None):
        """expected_s: the recorded costs [s] of the cases still to run, summed (None: unknown);
        the ETA then scales what is left of it by how the finished cases compared with theirs."""
        self.stream = stream or sys.stderr
        self.total, self.done, self.failed = total, done, 0
        self.started, self.fresh = time.monotonic(), 0
        self.expected_left, self.expected_done = expected_s, 0.0
        self.bar = None
        if self.stream.isatty():
            try:
                from tqdm import tqdm
            except ImportError:  # tqdm is in the `sweep` extra: plain lines without it
                return
            self.bar = tqdm(total=total, initial=done, file=self.stream, unit="case", dynamic_ncols=True)

    def update(self, record: dict, expected_s: float | None = None) -> None:
        """One more case finished; expected_s: its recorded cost [s], if any."""
        self.done, self.fresh = self.done + 1, self.fresh + 1
        if self.expected_left is not None and expected_s is not None:
            self.expected_left, self.expected_done = max(0.0, self.expected_left - expected_s), self.expected_done + expected_s
        self.failed += record["status"] in ("failed", "timeout")
        if self.bar is None:
            print(f"[{self.done}/{self.total}] {describe(record)} | failed {self.failed}, ETA {self.eta()}",
                  file=self.stream, flush=True)
            return
        if record["status"] != "ok":
            self.bar.write(describe(record), file=self.stream)
        self.bar.set_postfix(failed=self.failed, refresh=False)
        self.bar.update(1)

    def eta(self) -> str:
        """Remaining time: the recorded costs still to come, at the pace the finished cases kept
        against theirs; without recorded costs, this session's throughput in cases."""
        if not self.fresh:
            return "?"
        elapsed = time.monotonic() - self.started
        if self.expected_left is not None and self.expected_done > 0:
            return _duration(elapsed / self.expected_done * self.expected_left)
        return _duration(elapsed / self.fresh * (self.total - self.done))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def describe(record: dict) -> str:
    """One line about a finished case."""
    wall = (record.get("metrics") or {}).get("wall_s")
    timing = f" ({wall:.2f} s stepping)" if wall is not None else ""
    message = f": {record['message'][:100]}" if record["status"] != "ok" else ""
    settings = ", ".join(f"{k}={v}" for k, v in sorted((record.get("settings") or {}).items()))
    return f"{record['scenario']} x {record['backend']} [{settings}]: {record['status']}{timing}{message}"


# --- previous records ----------------------------------------------------------------------------


def previous_records(run_dir: Path) -> list[dict]:
    """Finished records in a run directory: results.json (records, other_records), then the journal."""
    run_dir, found = Path(run_dir), []
    if (run_dir / "results.json").exists():
        doc = results.read(run_dir)
        found += doc["records"] + doc.get("other_records", [])
    if (run_dir / JOURNAL).exists():
        text = spec.read_bounded(run_dir / JOURNAL, results.MAX_RESULTS_BYTES).decode("utf-8", errors="replace")
        for line in text.splitlines():
            try:
                found.append(json.loads(line))
            except json.JSONDecodeError:
                pass  # the line being written when the harness died
    return [r for r in found if isinstance(r, dict) and results.record_problem(r) is None]


def case_keys(cases: list[Case]) -> list[str]:
    """`case_key` of each case (spec hash, backend, resolved settings)."""
    scenarios: dict[str, spec.Scenario] = {}
    out = []
    for case in cases:
        scenario = scenarios.setdefault(case.scenario, spec.load(case.scenario))
        out.append(case_key(scenario.spec_hash, case.backend, resolved_settings(case, scenario)))
    return out


# Failures that say nothing of the case: its process was killed from outside (`kill`, the kernel's
# out-of-memory killer, a lost Dask worker). Resume runs such a case again.
KILLED_FROM_OUTSIDE = tuple(f"worker process died (signal {name}" for name in ("SIGKILL", "SIGTERM", "SIGINT", "SIGHUP")) \
    + ("dask task failed", "batch runner failed")


def reusable(record: dict) -> bool:
    """Whether resume keeps a finished record: not `skipped` (the engine may have been installed
    since) and not killed from outside (KILLED_FROM_OUTSIDE)."""
    killed = record.get("status") == "failed" and str(record.get("message", "")).startswith(KILLED_FROM_OUTSIDE)
    return record.get("status") != "skipped" and not killed


def match_previous(cases: list[Case], previous: list[dict]) -> list[dict | None]:
    """For each case, a finished record of the same spec, backend and resolved settings, or None.

    Records that are not `reusable` (skipped, killed from outside) are run again.
    """
    pool: dict[str, list[dict]] = {}
    for record in previous:
        if reusable(record) and record.get("spec_hash"):
            pool.setdefault(record_key(record), []).append(record)
    return [pool[key].pop() if pool.get(key) else None for key in case_keys(cases)]


def other_records(cases: list[Case], previous: list[dict]) -> list[dict]:
    """Finished records of cases not in this invocation, one per case key (the latest), kept on resume."""
    wanted, kept = set(case_keys(cases)), {}
    for record in previous:
        if record.get("spec_hash") and record_key(record) not in wanted:
            kept[record_key(record)] = record
    return list(kept.values())


def unique_cases(cases: list[Case]) -> list[Case]:
    """The cases with repeats (same spec hash, backend and resolved settings) dropped, order kept."""
    seen, out = set(), []
    for case, key in zip(cases, case_keys(cases)):
        if key not in seen:
            seen.add(key)
            out.append(case)
    return out


# --- references ----------------------------------------------------------------------------------


def references_for(scenarios: list[spec.Scenario], timeout_s: float = 600.0, workers: int = 1) -> dict:
    """The reference of each scenario, keyed by `results.reference_key(id, spec_hash)`: one per (id, spec_hash).

    Computed before any case runs (`workers` at once), so that no reference process shares the
    machine with a timed case. An interrupt kills the reference workers at once.
    """
    from concurrent.futures import ThreadPoolExecutor

    from trhbench.run.runner import Live, reference_for  # isolated, with the case timeout, cached, never raising

    unique = list({results.reference_key(s.id, s.spec_hash): s for s in scenarios}.items())
    live = Live()
    pool = ThreadPoolExecutor(max_workers=max(1, workers), thread_name_prefix="trhbench-ref")
    try:
        done = list(pool.map(lambda item: reference_for(item[1], timeout_s, live), unique))
    finally:
        live.stop()  # after an interrupt the pool's threads end once their workers are killed
        pool.shutdown(wait=True, cancel_futures=True)
    return dict(zip((k for k, _ in unique), done))


# --- running -------------------------------------------------------------------------------------


class RunWriteError(OSError):
    """The run directory could not be written (a full disk): the message says how to finish the run."""


def execute(cases: list[Case], run_dir: Path, scenarios: list[spec.Scenario], *, workers: int = 1,
            scheduler: str | None = None, resume: bool = False, command=None,
            batch: int | None = 1) -> tuple[list[dict], bool]:
    """Run the cases (those not already finished in run_dir when `resume`) into run_dir/results.json.

    batch : cases of one backend per process (`runner.iter_cases`; None: automatic).

    Returns the records in case order and whether the run is complete (False after an interrupt,
    when results.json holds the cases finished so far). RunWriteError when run_dir cannot be written.
    """
    run_dir = Path(run_dir)
    took = lock_run_dir(run_dir)
    try:
        return _execute(cases, run_dir, scenarios, workers, scheduler, resume, command, batch)
    finally:
        if took:
            release_run_dir(run_dir)


def _execute(cases, run_dir, scenarios, workers, scheduler, resume, command, batch) -> tuple[list[dict], bool]:
    from trhbench.run.runner import remove_stale_temp_dirs

    remove_stale_temp_dirs()  # those of a harness killed with -9, which could not remove its own
    slots, others, refs = _reused(cases, run_dir) if resume else ([None] * len(cases), [], {})
    todo = [i for i, r in enumerate(slots) if r is None]
    bar, complete, failure = None, False, None
    info = results.manifest(command)  # now, so that an interrupt's write of results.json is quick
    with held_signals() as gate:
        try:
            gate.open()  # from here a signal stops the run and what is finished is written
            refs.update(_references(cases, scenarios, workers, scheduler))
            expected = dict(zip(todo, costs.estimates([cases[i] for i in todo])))  # costs.json read once
            estimate = estimated_duration(list(expected.values()), 1 if scheduler else workers)
            if estimate:
                print(estimate, file=sys.stderr)
            known = math.inf not in expected.values()  # one case never run here: its share of the ETA is unknown
            bar = Progress(len(cases), len(cases) - len(todo), expected_s=sum(expected.values()) if known else None)
            # the journal starts with what is already finished, replaced atomically: an interrupt here loses nothing
            results.atomic_write(run_dir / JOURNAL, "".join(results.dumps(r) + "\n" for r in [*others, *slots] if r))
            with open(run_dir / JOURNAL, "a", encoding="utf-8") as journal:
                started = time.monotonic()
                complete = _run_into(slots, todo, cases, journal, bar, workers, scheduler, batch, expected)
                info["critical_path"] = critical_path([slots[i] for i in todo], time.monotonic() - started,
                                                      workers if not scheduler else None)
            gate.close()
        except KeyboardInterrupt:  # the handler closed the gate: no second one can cut what follows
            print("\ninterrupted: keeping the finished cases", file=sys.stderr)
        except OSError as exc:  # a full disk: the running cases are ended, the finished ones kept
            gate.close()
            failure = exc
        if bar is not None:
            bar.close()
        costs.record((cases[i], slots[i]) for i in todo if slots[i] is not None)
        if info.get("critical_path"):
            print(describe_critical_path(info["critical_path"]), file=sys.stderr)
        records = [r for r in slots if r is not None]
        failure = _write_results(run_dir, records, refs, others, info, complete and failure is None,
                                 len(cases), workers, scheduler, batch) or failure
    if failure is not None:
        raise RunWriteError(f"{run_dir}: cannot write: {failure.strerror or failure}; the finished cases are kept "
                            f"as far as they could be written; free space, then finish with --resume {run_dir}")
    if complete:
        (run_dir / JOURNAL).unlink(missing_ok=True)
    return records, complete


def estimated_duration(estimates: list[float], workers: int) -> str | None:
    """A line estimating the wall time of cases whose `costs.estimates` [s] these are (infinite: never
    ran here); None when none has run here. The summed cost over the workers, or the longest case
    where it is longer."""
    cost = [c for c in estimates if c != math.inf]
    if not cost:
        return None
    seconds = max(sum(cost) / max(1, workers), max(cost))
    unknown = len(estimates) - len(cost)
    tail = f"; {unknown} case(s) never ran here and are not counted" if unknown else ""
    return f"estimated {_duration(seconds)} for {len(estimates)} case(s), from the costs of their last runs{tail}"


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.1f} min"


def critical_path(records: list[dict | None], wall_s: float, workers: int | None) -> dict | None:
    """How the cases' wall time [s] was spent: the slowest case's process time and its share of the
    wall (near 1: that one case set the run's length), and how busy the workers were (None: Dask)."""
    timed = [r for r in records if r is not None and isinstance(r.get("process_s"), (int, float))]
    if not timed or wall_s <= 0:
        return None
    slowest = max(timed, key=lambda r: r["process_s"])
    busy = sum(r["process_s"] for r in timed) / (workers * wall_s) if workers else None
    return {"wall_s": round(wall_s, 3), "slowest_case": f"{slowest['scenario']} x {slowest['backend']}",
            "slowest_s": round(slowest["process_s"], 3), "slowest_share": round(slowest["process_s"] / wall_s, 4),
            "busy": None if busy is None else round(busy, 4)}


def describe_critical_path(path: dict) -> str:
    busy = "" if path["busy"] is None else f"; the workers were busy {path['busy']:.0%} of it"
    return (f"cases took {path['wall_s']:.0f} s; the slowest, {path['slowest_case']}, {path['slowest_s']:.0f} s "
            f"({path['slowest_share']:.0%} of it){busy}")


def _references(cases, scenarios, workers, scheduler) -> dict:
    """`references_for` of the run's scenarios, with progress lines."""
    timeout, started = max((c.timeout_s for c in cases), default=600.0), time.monotonic()
    print(f"references of {len(scenarios)} scenario(s): static and dynamic, cached by spec hash ...", file=sys.stderr)
    refs = references_for(scenarios, timeout, 1 if scheduler else workers)
    print(f"references ready in {time.monotonic() - started:.0f} s", file=sys.stderr)
    return refs


def _write_results(run_dir, records, refs, others, info, complete, total, workers, scheduler, batch) -> OSError | None:
    """results.json and results.csv of the records; the OSError if they could not be written."""
    extra = {"cases_total": total, "cases_done": len(records), "complete": complete,
             "workers": None if scheduler else workers, "scheduler": scheduler,
             "batch": None if scheduler else ("auto" if batch is None else batch)}
    try:
        results.write(run_dir, records, refs, extra_manifest=extra, other_records=others, info=info)
    except OSError as exc:
        return exc
    return None


def _reused(cases: list[Case], run_dir: Path) -> tuple[list, list[dict], dict]:
    """Per case its finished record in run_dir or None, the other finished records, and their references."""
    previous = previous_records(run_dir)
    slots = match_previous(cases, previous)
    others = other_records(cases, previous)
    reused = sum(r is not None for r in slots)
    note = f"; {len(others)} other finished case(s) there are kept in results.json (other_records)" if others else ""
    print(f"resume: {reused} of {len(cases)} cases already in {run_dir}{note}", file=sys.stderr)
    return slots, others, _old_references(run_dir, others)


def _old_references(run_dir: Path, others: list[dict]) -> dict:
    """The references results.json holds for the kept records' scenarios."""
    if not (run_dir / "results.json").exists():
        return {}
    refs = results.read(run_dir).get("references", {})
    keys = {results.reference_key(r["scenario"], r["spec_hash"]) for r in others}
    return {k: v for k, v in refs.items() if k in keys}


def _run_into(slots, todo, cases, journal, bar, workers, scheduler, batch, expected=None) -> bool:
    """Fill slots[todo] as cases finish, appending each record to the journal; True when all finished."""
    with closing(iter_cases([cases[i] for i in todo], workers, scheduler, batch)) as finished:
        for j, record in finished:
            slots[todo[j]] = record
            journal.write(results.dumps(record) + "\n")
            journal.flush()
            bar.update(record, (expected or {}).get(todo[j]))
    return True


class Gate:
    """When a signal stops the run: before `open` and while open it raises KeyboardInterrupt (once);
    after `close` (or that one interrupt) signals are held off, so nothing cuts the final write."""

    def __init__(self):
        self.state = "before"
        self.interrupted = False

    def open(self) -> None:
        self.state = "open"

    def close(self) -> None:
        self.state = "closed"

    def handler(self, signum, frame) -> None:
        if self.state == "closed":
            print("still writing results.json; one moment", file=sys.stderr)
            return
        self.state = "closed" if self.state == "open" else self.state
        self.interrupted = True
        raise KeyboardInterrupt


@contextmanager
def held_signals():
    """SIGINT and SIGTERM (batch schedulers, `kill`) stop a run the way Ctrl-C does, as the yielded Gate says."""
    gate = Gate()
    if threading.current_thread() is not threading.main_thread():
        yield gate
        return
    previous = {sig: signal.signal(sig, gate.handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield gate
    finally:
        for sig, old in previous.items():
            # once interrupted the command is ending: a second signal must not cut its last lines short
            signal.signal(sig, signal.SIG_IGN if gate.interrupted else old)
