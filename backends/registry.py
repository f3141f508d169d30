"""The backend registry: one line per backend, a lazy "module:Class" string (imported only when used).

Importing a backend module never imports its simulator; that happens in `Backend.build`, so a
missing simulator makes its rows `skipped` without breaking anything else.

Three sources, later ones winning: the built-in table below, installed distributions that declare
an entry point in the `trhbench.backends` group (name = "module:Class"), and the
`TRHBENCH_BACKENDS` environment variable ("name=module:Class,...", used by the test suite).
"""
from __future__ import annotations

import functools
import importlib
import importlib.util
import os
import sys
from importlib import metadata

GROUP = "trhbench.backends"

BUILTIN = {
    "analytic": "trhbench.backends.analytic:QuasiStaticElastica",
    "lagrangian": "trhbench.backends.analytic:ConstantCurvatureLagrangian",
    "mujoco_rod": "trhbench.backends.mujoco:MujocoRod",
    "mujoco_chain": "trhbench.backends.mujoco:MujocoChain",
    "exudyn_beam": "trhbench.backends.exudyn:ExudynBeam",
    "pybullet_fem": "trhbench.backends.pybullet:PybulletFem",
    "pybullet_chain": "trhbench.backends.pybullet:PybulletChain",
    "drake_fem": "trhbench.backends.drake:DrakeFem",
    "taichi_mpm": "trhbench.backends.taichi_mpm:TaichiMpm",
    "pymunk": "trhbench.backends.pymunk:PymunkChain",
    "pyelastica": "trhbench.backends.pyelastica:PyElasticaRod",
    "calculix": "trhbench.backends.calculix:CalculixSolid",
    "genesis_fem": "trhbench.backends.genesis:GenesisFem",
}
# Import names whose distribution is named otherwise, for when the package is not installed (so
# metadata cannot tell); installed packages are looked up in their metadata.
DISTRIBUTION_OF_IMPORT = {"elastica": "pyelastica", "pydrake": "drake", "genesis": "genesis-world"}


def _plugins() -> dict[str, str]:
    """Backends that installed distributions declare in the `trhbench.backends` entry-point group."""
    try:
        found = metadata.entry_points(group=GROUP)
    except Exception as exc:  # unreadable metadata of some distribution must not stop the harness
        print(f"trhbench: cannot read {GROUP} entry points: {exc}", file=sys.stderr)
        return {}
    # builtins keep their name: a plugin cannot silently replace a published engine
    return {ep.name: ep.value.partition("[")[0].strip() for ep in found if ep.name not in BUILTIN}  # no extras


def _from_environment() -> dict[str, str]:
    """Backends named in TRHBENCH_BACKENDS as "name=module:Class,..."."""
    items = os.environ.get("TRHBENCH_BACKENDS", "").split(",")
    return dict(item.strip().split("=", 1) for item in items if "=" in item)


BACKENDS = {**BUILTIN, **_plugins(), **_from_environment()}


def load_class(name: str):
    """The backend class registered as `name`."""
    module, _, cls = BACKENDS[name].partition(":")
    if not cls:
        raise ValueError(f"backend {name!r} is registered as {BACKENDS[name]!r}, expected 'module:Class'")
    return getattr(importlib.import_module(module.strip()), cls.strip())


def missing(name: str) -> list[str]:
    """What backend `name` needs that is not installed (its module, packages or programs)."""
    try:
        cls = load_class(name)
    except ModuleNotFoundError as exc:
        return [f"backend module {exc.name}"]
    except Exception as exc:  # a broken backend file must not take the listing or the run down
        return [f"a working {BACKENDS[name]} ({type(exc).__name__}: {exc})"]
    try:
        return _missing_requirements(cls)
    except Exception as exc:  # a plugin's own missing() may fail like its module can
        return [f"a working {BACKENDS[name]} ({type(exc).__name__}: {exc})"]


def _missing_requirements(cls) -> list[str]:
    """The class's `requires` that cannot be imported, plus what its own `missing()` reports."""
    found = [pkg for pkg in cls.requires if importlib.util.find_spec(pkg) is None]
    return found + list(cls.missing())


def distributions(name: str) -> tuple[str, ...]:
    """The distributions behind backend `name` (from its `requires`); () when it cannot be loaded."""
    try:
        requires = load_class(name).requires
    except Exception:  # a broken or absent backend has nothing to record
        return ()
    return tuple(_distribution(pkg) for pkg in requires)


def all_distributions() -> tuple[str, ...]:
    """The distributions of every registered backend, each once, in registry order."""
    return tuple(dict.fromkeys(d for name in BACKENDS for d in distributions(name)))


def _distribution(import_name: str) -> str:
    """The distribution that provides `import_name` (its namesake when several do, as mujoco's three)."""
    top = import_name.split(".")[0]
    installed = _installed_distributions().get(top, [])
    if not installed:
        return DISTRIBUTION_OF_IMPORT.get(top, top)
    return top if top in installed else installed[0]


@functools.cache
def _installed_distributions() -> dict[str, list[str]]:
    """Top-level import name -> distributions, read once (it scans every installed package)."""
    return metadata.packages_distributions()


def check_settings(name: str, settings: dict, problems) -> dict:
    """Validate `[backends.NAME]` settings into `problems`; returns the parsed settings."""
    from trhbench.spec.fields import parse_table

    cls = load_class(name)
    return parse_table(settings, cls.settings_schema, f"backends.{name}", problems)
