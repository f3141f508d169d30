"""Structure: `trhbench.run.simulate` is the only build -> advance -> observe loop in the tree."""
import os
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NEEDLE = "." + "advance("  # spelt in two so that this file does not match itself
ALLOWED = {ROOT / "trhbench" / "run" / "simulate.py"} | set((ROOT / "backends").glob("*.py"))


def python_files():
    """The project's own Python files (no virtual environments, builds or caches)."""
    skip = {"venv", "build", "dist", "node_modules", "__pycache__"}
    for folder, dirs, files in os.walk(ROOT):
        dirs[:] = [d for d in dirs if d not in skip and not d.startswith(".") and not d.endswith(".egg-info")]
        yield from (Path(folder) / f for f in files if f.endswith(".py"))


def test_only_simulate_and_backends_call_advance():
    callers = [str(p.relative_to(ROOT)) for p in python_files()
               if p not in ALLOWED and NEEDLE in p.read_text(encoding="utf-8", errors="replace")]
    assert not callers, f"drive backends through trhbench.run.simulate (simulate or Session), not advance(): {callers}"


def test_no_test_imports_conftest():
    """conftest.py holds fixtures, which pytest injects; shared helpers live in tests/helpers.py or
    trhbench.testing, where an import means one thing whichever folder the test sits in."""
    importers = [str(p.relative_to(ROOT)) for p in (ROOT / "tests").rglob("*.py")
                 if re.search(r"^\s*(from conftest import|import conftest)", p.read_text(encoding="utf-8"), re.M)]
    assert not importers, importers


def test_no_function_is_over_150_lines():
    """A function that long does several jobs (the Taichi solver's kernels were one 598-line closure)."""
    import ast

    long = [f"{p.relative_to(ROOT)}:{n.lineno} {n.name} ({n.end_lineno - n.lineno + 1} lines)"
            for p in python_files() for n in ast.walk(ast.parse(p.read_text(encoding="utf-8")))
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.end_lineno - n.lineno + 1 > 150]
    assert not long, long
