"""trhbench's import graph, read with `ast`: the layers of LAYERS import only downward, and no cycles.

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
# The layers, lowest first: a module may import its own layer and those below it, never one above.
# physics sits below spec: its laws read a Scenario's fields (imported only for type checking), and
# the spec checks a flexor against eq 4 (physics.torque) when it validates one.
LAYERS = [
    "trhbench",             # the version, nothing else
    "trhbench.scenarios",   # the shipped TOML files (data)
    "trhbench.metrics",     # scoring functions of arrays, and their registry
    "trhbench.physics",     # the seed's equations, actuation, fluid loads, obstacle geometry, meshes
    "trhbench.spec",        # units, fields, the validated scenario
    "trhbench.reference",   # static elastica, contact, dynamic reference, closed forms
    "trhbench.interop",     # Abaqus/CalculiX decks, SOFA scenes, imported results
    "trhbench.backends",    # the engines' adapters and their registry
    "trhbench.run",         # one case (simulate, worker), many (runner), the run directory (execution)
    "trhbench.outputs",     # records, tables, publishing, plots, viewer, compare
    "trhbench.studies",     # sweeps, calibration, design, validation families
    "trhbench.testing",     # the physics contract a backend is checked on
    "trhbench.cli",         # `bench`
]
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


def layer(module: str) -> int:
    """The index in LAYERS of the layer that `module` belongs to (the longest matching package)."""
    matches = [i for i, name in enumerate(LAYERS) if module == name or (name != "trhbench" and module.startswith(name + "."))]
    assert matches, f"{module} is in no layer: add its package to LAYERS"
    return max(matches, key=lambda i: len(LAYERS[i]))


def test_every_module_is_in_a_layer_and_every_layer_is_a_package():
    for module in MODULES:
        layer(module)
    assert set(LAYERS) <= set(MODULES), set(LAYERS) - set(MODULES)


def test_imports_point_down_the_layers():
    top, late = import_graph()
    upward = [f"{m} -> {t}{'' if t in top[m] else ' (in a function)'}"
              for m in sorted(MODULES) for t in sorted(top[m] | late[m]) if layer(t) > layer(m)]
    assert not upward, "imports that point up the layers:\n  " + "\n  ".join(upward)


def test_spec_imports_no_backend_at_import_time():
    """Loading a scenario module pulls in no backend; backend settings reach the registry lazily."""
    top, late = import_graph()
    assert not [t for t in top["trhbench.spec"] | late["trhbench.spec"] if t.startswith("trhbench.backends")]


def test_the_graph_sees_known_edges():
    """Guard against a parser that finds nothing: a few imports that certainly exist."""
    top, _ = import_graph()
    assert "trhbench.spec" in top["trhbench.backends.base"]
    assert "trhbench.spec.fields" in top["trhbench.spec"]
    assert "trhbench.run.simulate" in top["trhbench.run.worker"]


def test_no_package_name_is_shadowed_by_its_submodule():
    """`reference.dynamic` was both a function of the package and a submodule: importing the module
    replaced the function. No package defines a name that one of its submodules also has."""
    clashes = []
    for module, path in MODULES.items():
        if path.name != "__init__.py":
            continue
        subs = {m.rpartition(".")[2] for m in MODULES if m.rpartition(".")[0] == module}
        tree = ast.parse(path.read_text(encoding="utf-8"))
        defined = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
        defined |= {t.id for n in tree.body if isinstance(n, ast.Assign) for t in n.targets if isinstance(t, ast.Name)}
        clashes += [f"{module}.{name}" for name in sorted(defined & subs)]
    assert not clashes, clashes
