"""`bench sweep [FILE]`: run a grid of engine settings, then write the convergence curves, the
speed–accuracy fronts and the cheapest setting per scenario x backend (sweep.json, sweep.md, plots).

The grid comes from `--grid BACKEND.KEY=V1,V2,...` options and/or a TOML file (docs/sweeps.md);
command-line options win over the file.
"""
from __future__ import annotations

import json
import os
import sys
import tomllib
from pathlib import Path

from trhbench import spec
from trhbench.backends import registry
from trhbench.run import results
from trhbench.spec import units
from trhbench.studies import sweep
from trhbench.cli.common import (UsageError, add_execution_options, check_timeout, execute_cases,
                                      parse_overrides, parse_value, run_dir_of, split_assignment)
from trhbench.run.execution import INTERRUPTED
from trhbench.run.runner import case_key, resolved_settings
from trhbench.run import simulate

PLAN_FILE = "sweep_plan.json"  # the plan of a sweep, so that `--resume DIR` alone can finish it
FILE_KEYS = {"scenarios", "backends", "grid", "set", "resolution", "quick", "timeout", "target_error", "metric"}
# what each key of a sweep file must be (checked before use: `grid = 3` is one line, not a traceback)
FILE_TYPES = {"scenarios": (list, "an array of scenario names or files"), "backends": (list, "an array of backend names"),
              "grid": (dict, "tables [grid.BACKEND] of KEY = [values]"), "set": (dict, "tables [set.BACKEND] of KEY = value"),
              "resolution": (dict, "a table BACKEND = KEY"), "quick": (bool, "true or false"),
              "timeout": ((int, float, str), "a time, e.g. 120 or \"2 min\""),
              "target_error": ((int, float, str), "a percentage, e.g. \"2%\""), "metric": (str, "a metric name")}


def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="run a grid of engine settings: convergence, speed-accuracy front, cheapest setting")
    p.add_argument("sweep", nargs="?", metavar="FILE", help="sweep TOML file (docs/sweeps.md)")
    p.add_argument("--grid", action="append", default=[], metavar="BACKEND.KEY=V1,V2,...",
                   help="values of one setting, e.g. mujoco_rod.n_elements=5,10,20 (repeat for more keys)")
    p.add_argument("--scenario", action="append", default=[], metavar="NAME|FILE")
    p.add_argument("--backend", action="append", default=[], metavar="NAME",
                   help="backends to run (default: those with a grid)")
    p.add_argument("--set", action="append", default=[], metavar="BACKEND.KEY=VALUE", help="a fixed setting")
    p.add_argument("--resolution", action="append", default=[], metavar="BACKEND.KEY",
                   help="the setting named as the resolution (default: the first swept count or step)")
    p.add_argument("--target-error", metavar="PCT", help="find the cheapest setting within this error, e.g. 2%%")
    p.add_argument("--metric", choices=sorted(sweep.METRICS), help="error measure (default tip_angle)")
    p.add_argument("--out", default=None, metavar="DIR", help="run directory (default runs/sweep)")
    p.add_argument("--quick", action="store_true", help="start from the backends' quick settings")
    p.add_argument("--timeout", type=float, default=None, metavar="S", help="per-case timeout [s] (default 600)")
    p.add_argument("--strict", action="store_true", help="exit 1 if any case failed or timed out")
    add_execution_options(p, default_workers=os.cpu_count() or 1)


def parse_grid(items: list[str]) -> dict[str, dict[str, list]]:
    """`BACKEND.KEY=V1,V2` (or `=[V1, V2]`, TOML) strings to {backend: {key: [values]}}."""
    out: dict = {}
    for item in items:
        name, key, text = split_assignment(item, "--grid")
        option = f"--grid {name}.{key}"
        values = parse_value(text, option) if text.strip().startswith("[") else [parse_value(v, option) for v in text.split(",")]
        if not isinstance(values, list) or not values:
            raise UsageError(f"--grid {item!r}: expected a comma-separated list of values")
        if key in out.get(name, {}):
            raise UsageError(f"--grid {name}.{key} given twice; give all its values in one --grid {name}.{key}=V1,V2,...")
        out.setdefault(name, {})[key] = values
    return out


def read_file(path: str) -> dict:
    """The options of a sweep TOML file, scenario paths made relative to the file."""
    path = Path(path)
    try:
        data = tomllib.loads(spec.read_text_bounded(path, spec.MAX_SCENARIO_BYTES))
    except spec.InputError as exc:
        raise UsageError(str(exc)) from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise UsageError(f"{path}: {exc}") from None
    except RecursionError:
        raise UsageError(f"{path}: nested too deeply to read") from None
    except ValueError as exc:  # an integer of more than 4300 digits
        raise UsageError(f"{path}: {str(exc)[:200]}") from None
    unknown = set(data) - FILE_KEYS
    if unknown:
        raise UsageError(f"{path}: unknown key(s) {', '.join(sorted(unknown))}; expected {', '.join(sorted(FILE_KEYS))}")
    check_file_types(data, path)
    scenarios = []
    for s in data.get("scenarios", []):
        local = path.parent / s
        scenarios.append(str(local) if local.suffix == ".toml" and local.exists() else s)
    data["scenarios"] = scenarios
    for table in ("grid", "set"):
        for name in data.get(table, {}):
            if name not in registry.BACKENDS:
                raise UsageError(f"{path}: [{table}.{name}]: unknown backend; expected one of {', '.join(registry.BACKENDS)}")
    return data


def check_file_types(data: dict, path: Path) -> None:
    """Each key of a sweep file of the type it must have (UsageError naming the key otherwise)."""
    for key, (kind, expected) in FILE_TYPES.items():
        if key in data and (not isinstance(data[key], kind) or (kind is not bool and isinstance(data[key], bool))):
            raise UsageError(f"{path}: {key} = {data[key]!r}: expected {expected}")
    for key in ("scenarios", "backends"):
        if not all(isinstance(v, str) for v in data.get(key, [])):
            raise UsageError(f"{path}: {key}: expected {FILE_TYPES[key][1]}")
    for table in ("grid", "set"):
        for name, keys in data.get(table, {}).items():
            if not isinstance(keys, dict):
                raise UsageError(f"{path}: {table}.{name} = {keys!r}: expected {FILE_TYPES[table][1]}")
    for name, values in data.get("grid", {}).items():
        for key, value in values.items():
            if not isinstance(value, list) or not value:
                raise UsageError(f"{path}: grid.{name}.{key} = {value!r}: expected a non-empty array of values")
    if not all(isinstance(v, str) for v in data.get("resolution", {}).values()):
        raise UsageError(f"{path}: resolution: expected {FILE_TYPES['resolution'][1]}")


def plan_from(args) -> sweep.Plan:
    """The sweep plan: file options, overridden by the command line; saved plan on a bare --resume."""
    resume = getattr(args, "resume", None)
    grid_items = getattr(args, "grid", [])
    if resume and not args.sweep and not grid_items and (Path(resume) / PLAN_FILE).exists():
        return _saved_plan(Path(resume) / PLAN_FILE)
    data = read_file(args.sweep) if args.sweep else {}
    grid = {b: dict(v) for b, v in data.get("grid", {}).items()}
    for name, keys in parse_grid(grid_items).items():
        grid.setdefault(name, {}).update(keys)
    fixed = {b: dict(v) for b, v in data.get("set", {}).items()}
    for name, keys in parse_overrides(args.set).items():
        fixed.setdefault(name, {}).update(keys)
    resolution = dict(data.get("resolution", {}))
    for item in getattr(args, "resolution", []):
        name, _, key = item.partition(".")
        resolution[name] = key
    backends = args.backend or data.get("backends") or list(grid)
    if not backends:
        raise UsageError("nothing to sweep: give --grid BACKEND.KEY=V1,V2,... or a sweep file")
    return sweep.Plan(
        scenarios=args.scenario or data.get("scenarios") or [str(p) for p in spec.shipped()],
        backends=list(backends), grid=grid, fixed=fixed, resolution=resolution,
        quick=bool(args.quick or data.get("quick", False)),
        timeout_s=_timeout(args.timeout, data.get("timeout")),
        target_error_pct=_target(getattr(args, "target_error", None) or data.get("target_error")),
        metric=getattr(args, "metric", None) or data.get("metric", "tip_angle"))


def _saved_plan(path: Path) -> sweep.Plan:
    """The plan a sweep saved in its directory (UsageError naming the file if it is not one)."""
    try:
        return sweep.Plan(**json.loads(spec.read_text_bounded(path, spec.MAX_SCENARIO_BYTES)))
    except (OSError, ValueError, TypeError, RecursionError) as exc:
        raise UsageError(f"{path}: not a sweep plan: {str(exc)[:200]}") from None


def _timeout(option, in_file) -> float:
    """--timeout, else the file's `timeout` (a time), else the default; finite and > 0."""
    if option is not None or in_file is None:
        return check_timeout(option)
    try:
        return check_timeout(units.to_si(in_file, units.TIME), "timeout")
    except units.UnitError as exc:
        raise UsageError(f"timeout = {in_file!r}: {exc}") from None


def _target(value) -> float | None:
    if value is None:
        return None
    try:
        return sweep.parse_target(value)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def check(plan: sweep.Plan) -> tuple[list[spec.Scenario], list]:
    """Validated scenarios and the cases with duplicates (same resolved settings) dropped."""
    unknown = [b for b in plan.backends if b not in registry.BACKENDS]
    if unknown:
        raise UsageError(f"unknown backend {', '.join(unknown)}; expected one of {', '.join(registry.BACKENDS)}")
    if plan.metric not in sweep.METRICS:
        raise UsageError(f"metric {plan.metric!r}: expected one of {', '.join(sweep.METRICS)}")
    for name, key in plan.resolution.items():
        check_resolution(name, key)
    scenarios = {p: simulate.load(p) for p in plan.scenarios}
    problems, seen, cases = [], set(), []
    for case in plan.cases():
        problem = _setting_problem(case, scenarios[case.scenario])
        if problem:
            problems.append(problem)
            continue
        key = case_key(scenarios[case.scenario].spec_hash, case.backend, resolved_settings(case, scenarios[case.scenario]))
        if key not in seen:
            seen.add(key)
            cases.append(case)
    if problems:
        raise UsageError("invalid settings:\n  " + "\n  ".join(dict.fromkeys(problems)))
    return list(scenarios.values()), cases


def check_resolution(name: str, key: str) -> None:
    """A resolution names a setting the backend has (UsageError otherwise; not checked where the
    backend module does not import, whose cases become failed rows)."""
    if name not in registry.BACKENDS:
        raise UsageError(f"--resolution {name}.{key}: expected BACKEND.KEY with BACKEND one of {', '.join(registry.BACKENDS)}")
    try:
        schema = registry.load_class(name).settings_schema
    except Exception:  # a backend module that does not import: its cases say why
        return
    if key not in schema:
        raise UsageError(f"--resolution {name}.{key}: {name} has no setting {key!r}; expected one of {', '.join(schema)}")


def _setting_problem(case, scenario) -> str | None:
    """Why a case's settings are invalid, or None (also None when the backend is not installed)."""
    from trhbench.run.simulate import engine_settings

    try:
        if registry.missing(case.backend):
            return None
        engine_settings(scenario, case.backend, case.settings, case.quick)
    except ValueError as exc:
        return str(exc)
    except Exception:  # a backend module that does not import: its cases become failed rows
        return None
    return None


def main(args) -> int:
    try:
        plan = plan_from(args)
        scenarios, cases = check(plan)
        run_dir = run_dir_of(args, default="runs/sweep")
    except (spec.SpecError, UsageError, ValueError, OSError) as exc:  # OSError: an unreadable file of DIR
        print(str(exc), file=sys.stderr)
        return 2
    results.atomic_write(run_dir / PLAN_FILE, json.dumps(plan.to_dict(), indent=1))
    print(f"sweep: {len(cases)} cases", file=sys.stderr)
    outcome = execute_cases(args, cases, run_dir, scenarios)
    if outcome is None:
        return 1
    records, complete = outcome
    manifest = results.read(run_dir)["manifest"]
    written = sweep.write(run_dir, sweep.analyse(records, plan), manifest)
    if not complete:
        print(f"wrote {len(records)} of {len(cases)} cases to {run_dir}; finish with: bench sweep --resume {run_dir}",
              file=sys.stderr)
        return INTERRUPTED
    print((run_dir / "sweep.md").read_text(encoding="utf-8"))
    print(f"\nwrote {', '.join(str(p) for p in written[:2])} and {len(written) - 2} plots", file=sys.stderr)
    bad = [r for r in records if r["status"] in ("failed", "timeout")]
    return 1 if args.strict and bad else 0
