"""trhbench's import graph, read with `ast`: no cycles, and commands sit on top of the library.

Module-level imports run when a module is imported, so a cycle among them can break an import;
imports inside functions run later, and a cycle through them still ties the layers together.
Both are checked. Backends loaded by name through the registry ("module:Class") are plugins by
design and are not edges.
"""
from __future__ import annotations

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_DIR = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]["package-dir"]
# Cycles through function-level imports still being taken apart, each with why (empty when none).
KNOWN_CYCLES: dict[frozenset, str] = {}


def _modules() -> dict[str, Path]:
    """Every trhbench module, dotted name -> file (backends/, metrics/, scenarios/ mapped in)."""
    found = {}
    for package, rel in PACKAGE_DIR.items():
        for path in (ROOT / rel).rglob("*.py"):
            parts = list(path.relative_to(ROOT / rel).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join([package, *parts])] = path
    return found


MODULES = _modules()


def _runtime_nodes(tree: ast.AST, in_function=False):
    """(node, in_function) for every import that runs; `if TYPE_CHECKING:` blocks never do."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node, in_function
        yield from _runtime_nodes(node, in_function or isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))


def _targets(node, module: str) -> list[str]:
    """The trhbench modules an import statement loads (a package's __init__ for its attributes)."""
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    else:
        base = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
        for _ in range(node.level - 1):
            base = base.rpartition(".")[0]
        stem = ".".join(filter(None, [base if node.level else "", node.module or ""]))
        names = [f"{stem}.{alias.name}" if f"{stem}.{alias.name}" in MODULES else stem for alias in node.names]
    return sorted({name for name in names if name in MODULES})


def import_graph() -> tuple[dict[str, set], dict[str, set]]:
    """(module-level edges, function-level edges): module -> the trhbench modules it imports."""
    top, late = {m: set() for m in MODULES}, {m: set() for m in MODULES}
    for module, path in MODULES.items():
        for node, in_function in _runtime_nodes(ast.parse(path.read_text(encoding="utf-8"))):
            (late if in_function else top)[module].update(t for t in _targets(node, module) if t != module)
    return top, late


def cycles(graph: dict[str, set]) -> list[frozenset]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while not component or w != v:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
            if len(component) > 1:
                found.append(frozenset(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _describe(component: frozenset, top, late) -> str:
    edges = [f"{a} -> {b}{'' if b in top[a] else ' (in a function)'}"
             for a in sorted(component) for b in sorted((top[a] | late[a]) & component)]
    return "\n  ".join(["cycle:", *edges])


def test_no_cycle_among_module_level_imports():
    top, late = import_graph()
    found = cycles(top)
    assert not found, "\n".join(_describe(c, top, late) for c in found)


def test_no_cycle_through_function_level_imports():
    top, late = import_graph()
    graph = {m: top[m] | late[m] for m in MODULES}
    found = [c for c in cycles(graph) if c not in KNOWN_CYCLES]
    assert not found, "\n".join(_describe(c, top, late) for c in found)


def test_known_cycles_are_still_there():
    """A known cycle that is gone must leave KNOWN_CYCLES, so that it cannot come back unnoticed."""
    top, late = import_graph()
    present = set(cycles({m: top[m] | late[m] for m in MODULES}))
    assert not set(KNOWN_CYCLES) - present, "remove from KNOWN_CYCLES: " + ", ".join(
        " <-> ".join(sorted(c)) for c in set(KNOWN_CYCLES) - present)


def test_library_modules_do_not_import_commands():
    top, late = import_graph()
    library = [m for m in MODULES if not m.startswith("trhbench.commands") and m != "trhbench.cli"]
    wrong = [f"{m} -> {t}" for m in library for t in sorted(top[m] | late[m]) if t.startswith("trhbench.commands")]
    assert not wrong, "library modules import command modules:\n  " + "\n  ".join(wrong)


def test_spec_imports_no_backend_at_import_time():
    """Loading a scenario module pulls in no backend; backend settings reach the registry lazily."""
    top, late = import_graph()
    assert not [t for t in top["trhbench.spec"] if t.startswith("trhbench.backends")]
    assert {t for t in late["trhbench.spec"] if t.startswith("trhbench.backends")} <= {"trhbench.backends.registry"}


def test_the_graph_sees_known_edges():
    """Guard against a parser that finds nothing: a few imports that certainly exist."""
    top, _ = import_graph()
    assert "trhbench.spec" in top["trhbench.backends.base"]
    assert "trhbench.fields" in top["trhbench.spec"]
