"""Running CalculiX (ccx) on an input deck, and reading what it writes back: its version, the
converged increments of its .sta file, the blocks of its .dat file, and its errors."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np


def installed() -> bool:
    return shutil.which("ccx") is not None


def version() -> str | None:
    """ccx's version ('2.20'), or None when ccx is missing or does not answer."""
    if not installed():
        return None
    try:
        out = subprocess.run(["ccx", "-v"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    found = re.search(r"Version\s+(\S+)", out)
    return found.group(1) if found else "unknown"


def run(deck: str, workdir: Path, job: str = "finger", threads: int = 1, timeout: float = 600.0):
    """Write `deck` as JOB.inp in workdir and run ccx on it: (the finished process, its wall time [s]).

    RuntimeError when ccx runs past `timeout` [s]; its output files are left in workdir to read.
    """
    Path(workdir, f"{job}.inp").write_text(deck, encoding="ascii")
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    start = time.perf_counter()
    try:
        proc = subprocess.run(["ccx", "-i", job], cwd=workdir, capture_output=True, text=True, env=env,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"ccx ran past its timeout of {timeout:g} s") from None
    return proc, time.perf_counter() - start


def increments(sta: Path) -> int:
    """Converged increments listed in ccx's .sta file (0 when it wrote none)."""
    if not sta.exists():
        return 0
    rows = [line.split() for line in sta.read_text().splitlines()[2:]]
    return sum(1 for r in rows if len(r) >= 4 and r[2].isdigit())


def blocks(text: str) -> dict:
    """{total time: {(quantity, set): rows of floats}} of a .dat file's text."""
    heads = list(_BLOCK.finditer(text))
    out = {}
    for n, head in enumerate(heads):
        body = text[head.end():heads[n + 1].start() if n + 1 < len(heads) else len(text)]
        rows = np.array([[float(v) for v in line.split()] for line in body.splitlines() if line.strip()])
        out.setdefault(round(float(head.group(3)), 6), {})[(head.group(1), head.group(2))] = rows
    return out


def errors(stdout: str, workdir: Path, job: str = "finger") -> str:
    """The last ERROR lines of ccx's output and the end of its .sta file, in one line."""
    found = [line.strip() for line in stdout.splitlines() if "ERROR" in line]
    sta = Path(workdir, f"{job}.sta")
    tail = sta.read_text().splitlines()[-3:] if sta.exists() else []
    return "; ".join(found[-3:] + [" ".join(line.split()) for line in tail]) or "no output"


_BLOCK = re.compile(r"^\s*(displacements|forces|total force) \S+ for set (\S+) and time\s+(\S+)", re.M)
