"""Inverse modelling: fit named scenario parameters of one backend to a target curve.

`calibrate(problem)` runs `scipy.optimize.least_squares` on the time-series residuals (tip angle
[deg] at the target's times, optionally the contact force [N]) over the parameters in scaled
coordinates (log for strictly positive bounds, else linear over the bounds). The finite-difference
Jacobian's columns are simulated side by side. Confidence intervals come from the final Jacobian:
covariance s^2 (J^T J)^-1 with s^2 the residual variance, and Student-t quantiles; a parameter
whose column is ~0, or whose interval spans more than the bounds allow, is reported as not
identifiable from the target.
"""
from __future__ import annotations

import copy
import json
import math
import tempfile
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from trhbench import spec
from trhbench.spec.fields import Quantity

FITTABLE_SECTIONS = ("finger", "environment")  # physics, not engine settings or the load
# Finite-difference step in scaled coordinates: 1 % in a log-scaled parameter. Engines integrate with
# fixed steps and tolerances, so a step near sqrt(machine eps) would differentiate their noise.
FD_STEP = 0.01
# Stop when a step changes the scaled parameters by less than a tenth of the FD step: finer is
# below what the Jacobian resolves.
X_TOL = FD_STEP / 10
CONFIDENCE = 0.95
# A log-scaled parameter whose 95 % interval spans more than this factor either way is not pinned
# down by the target (an order of magnitude: the fit says nothing useful about it).
UNIDENTIFIED_FACTOR = 10.0
CORRELATED = 0.99  # |correlation| above which only a combination of two parameters is determined


class CalibrationError(ValueError):
    """Bad calibration input, or a simulation the fit needs failed; the message says which."""


@dataclass(frozen=True)
class Parameter:
    """One fitted scenario value `section.key` [SI] within [lower, upper]."""

    name: str
    lower: float
    upper: float

    @property
    def log(self) -> bool:
        """Scaled by its logarithm (strictly positive bounds): relative steps at every magnitude."""
        return self.lower > 0

    def to_u(self, value):
        """Value [SI] to scaled coordinate."""
        return np.log(value) if self.log else (np.asarray(value) - self.lower) / (self.upper - self.lower)

    def from_u(self, u):
        """Scaled coordinate to value [SI]."""
        return np.exp(u) if self.log else self.lower + np.asarray(u) * (self.upper - self.lower)


@dataclass
class Target:
    """What to fit: tip angle [deg] (and contact force [N] or None) at times t_s [s]."""

    t_s: np.ndarray
    tip_angle_deg: np.ndarray
    contact_force_n: np.ndarray | None = None
    label: str = "target"


@dataclass
class Problem:
    """A calibration: scenario raw data (TOML dict) and source, backend, parameters, target."""

    data: dict
    source: str
    backend: str
    parameters: list[Parameter]
    target: Target
    settings: dict = field(default_factory=dict)
    quick: bool = False
    use_force: bool = False
    workers: int = 1
    timeout_s: float = 600.0
    max_evals: int = 40
    cache_path: Path | None = None  # evaluations kept here, so that a resumed fit re-runs none of them
    initial: list | None = None  # start values [SI]; default the scenario's own


def load_raw(scenario) -> tuple[dict, str]:
    """(raw TOML dict, source path) of a shipped scenario name or a scenario file."""
    path = spec.resolve(scenario)
    try:
        return tomllib.loads(spec.read_text_bounded(path, spec.MAX_SCENARIO_BYTES)), str(path)
    except spec.InputError as exc:
        raise CalibrationError(str(exc)) from None
    except (OSError, ValueError, RecursionError) as exc:  # ValueError: TOML syntax, UTF-8, a 5000-digit integer
        raise CalibrationError(f"{path}: {type(exc).__name__}: {str(exc)[:200]}") from None


def with_values(data: dict, names: list[str], values) -> dict:
    """A copy of the raw scenario data with `section.key` set to each value [SI]."""
    out = copy.deepcopy(data)
    for name, value in zip(names, values):
        section, key = name.split(".", 1)
        out.setdefault(section, {})[key] = float(value)
    return out


def scenario_at(data: dict, source: str, names: list[str], values) -> spec.Scenario:
    """The validated scenario with the parameter values; SpecError names a value out of the schema."""
    return spec.from_dict(with_values(data, names, values), source)


def parse_parameter(name: str, lower: float, upper: float, data: dict, source: str) -> Parameter:
    """A Parameter checked against the schema: a Quantity of [finger] or [environment] whose bounds
    are valid scenario values (CalibrationError otherwise)."""
    section, _, key = name.partition(".")
    table = spec.SECTIONS.get(section, {}) if section in FITTABLE_SECTIONS else {}
    if not isinstance(table.get(key), Quantity):
        choices = [f"{s}.{k}" for s in FITTABLE_SECTIONS for k, f in spec.SECTIONS[s].items() if isinstance(f, Quantity)]
        raise CalibrationError(f"parameter {name!r}: expected one of {', '.join(choices)}")
    if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
        raise CalibrationError(f"parameter {name}: bounds [{lower:g}, {upper:g}]: expected finite lower < upper")
    for bound in (lower, upper):
        try:
            scenario_at(data, source, [name], [bound])
        except spec.SpecError as exc:
            raise CalibrationError(f"parameter {name}: bound {bound:g} refused by the schema: {exc.lines[-1]}") from None
    return Parameter(name, float(lower), float(upper))


def initial_values(problem: Problem) -> np.ndarray:
    """The start values [SI]: the problem's, else the scenario's own, clipped into the bounds."""
    if problem.initial is not None:
        return np.clip(np.asarray(problem.initial, float), [q.lower for q in problem.parameters],
                       [q.upper for q in problem.parameters])
    scenario = spec.from_dict(problem.data, problem.source)
    values = []
    for p in problem.parameters:
        section, key = p.name.split(".", 1)
        values.append(min(max(getattr(getattr(scenario, section), key), p.lower), p.upper))
    return np.array(values, float)


# --- targets -------------------------------------------------------------------------------------

def target_from_reference(scenario: spec.Scenario) -> Target:
    """The dynamic reference's tip-angle history [deg] (runner's disk cache, else computed)."""
    from trhbench.run.runner import reference_for

    dyn = reference_for(scenario).get("dynamic") or {}
    if "t_s" not in dyn:
        raise CalibrationError(f"{scenario.id}: no dynamic reference: {dyn.get('problem', 'not computed')}")
    return Target(np.asarray(dyn["t_s"], float), np.asarray(dyn["tip_angle_deg"], float), None,
                  f"dynamic reference of {scenario.id}")


def target_from_record(record: dict, label: str) -> Target:
    """A result record's series (a backend run or an import) as a Target."""
    series = record.get("series") or {}
    if record.get("status") != "ok" or not series.get("t_s"):
        raise CalibrationError(f"{label}: record has no series (status {record.get('status')})")
    forces = series.get("contact_force_n") or []
    force = None if not forces or any(f is None for f in forces) else np.asarray(forces, float)
    return Target(np.asarray(series["t_s"], float), np.asarray(series["tip_angle_deg"], float), force, label)


def target_from_run(run_dir, scenario: spec.Scenario, backend: str | None = None) -> Target:
    """The record of `scenario` (and `backend`, needed when several) in a run directory."""
    from trhbench.run import results

    try:
        records = [r for r in results.read(run_dir)["records"] if r["scenario"] == scenario.id]
    except (OSError, ValueError) as exc:
        raise CalibrationError(str(exc)) from None
    names = sorted({r["backend"] for r in records})
    chosen = [r for r in records if backend in (None, r["backend"])]
    if len(chosen) != 1:
        raise CalibrationError(f"{run_dir}: {len(chosen)} records of {scenario.id} for backend {backend or 'any'}; "
                               f"give --target-backend, one of {', '.join(names) or '(none)'}")
    return target_from_record(chosen[0], f"{chosen[0]['backend']} in {run_dir}")


def target_from_csv(path, scenario_name) -> Target:
    """An external CSV (docs/external-results.md), read as `bench import` reads it."""
    from trhbench.outputs import importer

    try:
        record = importer.import_results(path, "other", scenario_name)[0]
    except (importer.CsvFormatError, OSError) as exc:
        raise CalibrationError(str(exc)) from None
    return target_from_record(record, f"{path}")


def load_target(text: str, scenario_name, backend: str | None = None) -> Target:
    """`reference` (the dynamic reference), a CSV file, or a run directory (with `backend`)."""
    scenario = spec.load(spec.resolve(scenario_name))
    if text == "reference":
        return target_from_reference(scenario)
    path = Path(text)
    if path.suffix.lower() == ".csv":
        return target_from_csv(path, scenario_name)
    if path.is_dir() or path.name == "results.json":
        return target_from_run(path, scenario, backend)
    raise CalibrationError(f"--target {text!r}: expected 'reference', a CSV file or a run directory")


# --- evaluation ----------------------------------------------------------------------------------

class Evaluator:
    """Simulates the backend at parameter values and returns its series at the target's times.

    workers = 1: in-process `simulate` (no process start, best for fast engines); more: that many
    isolated worker processes at once (`runner.spawn`, with the case timeout).
    """

    def __init__(self, problem: Problem, progress=None):
        self.p, self.progress = problem, progress
        self.names = [q.name for q in problem.parameters]
        self.cache = read_evaluations(problem.cache_path, len(problem.target.t_s))
        self.simulations, self.reused = 0, 0

    def series(self, values_list) -> list[dict]:
        """{tip_angle_deg, contact_force_n} arrays at the target times for each parameter vector."""
        keys = [_key(v) for v in values_list]
        todo = list({k: v for k, v in zip(keys, values_list) if k not in self.cache}.items())
        self.reused += len(keys) - len(todo)
        numbered = [(self.simulations + i + 1, v) for i, (_, v) in enumerate(todo)]
        run = self._inline if self.p.workers <= 1 else self._spawned
        for (key, _), out in zip(todo, run(numbered)):
            self.cache[key] = out
        self.simulations += len(todo)
        if todo:
            _write_cache(self.p.cache_path, self.cache)
        return [self.cache[k] for k in keys]

    def _inline(self, numbered) -> list[dict]:
        return [self._inline_one(n, values) for n, values in numbered]

    def _inline_one(self, number: int, values) -> dict:
        from trhbench.backends.base import Unsupported
        from trhbench.run.simulate import simulate

        scenario = scenario_at(self.p.data, self.p.source, self.names, values)
        t0 = time.perf_counter()
        try:
            trace = simulate(scenario, self.p.backend, self.p.settings, quick=self.p.quick, times=self._times(scenario))
        except Unsupported as exc:
            raise CalibrationError(f"{self.p.backend} at {self._show(values)}: unsupported: {exc}") from None
        except Exception as exc:  # any engine error ends the fit with its message, as a worker's failed row would
            raise CalibrationError(f"{self.p.backend} at {self._show(values)}: {type(exc).__name__}: "
                                   f"{str(exc).strip().splitlines()[0] if str(exc).strip() else ''}") from None
        return {**self._sample(trace.frames, values, number), "wall_s": time.perf_counter() - t0}

    def _spawned(self, numbered) -> list[dict]:
        with ThreadPoolExecutor(max_workers=self.p.workers) as pool:
            return list(pool.map(lambda item: self._spawn_one(*item), numbered))

    def _spawn_one(self, number: int, values) -> dict:
        from trhbench.run import runner

        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory(prefix="trhbench-calibrate-") as tmp:
            path = Path(tmp, "scenario.toml")
            path.write_text(spec.dump_toml(with_values(self.p.data, self.names, values)), encoding="utf-8")
            raw = runner.spawn(runner.Case(str(path), self.p.backend, self.p.settings, self.p.quick, self.p.timeout_s))
        if raw["status"] != "ok":
            raise CalibrationError(f"{self.p.backend} at {self._show(values)}: {raw['status']}: {raw.get('message', '')}")
        return {**self._sample(raw["frames"], values, number), "wall_s": time.perf_counter() - t0}

    def _times(self, scenario) -> np.ndarray:
        """The target's times within the scenario's duration, after t = 0 (recorded by the build)."""
        t = self.p.target.t_s
        return t[(t > 0) & (t <= scenario.simulation.duration + 1e-12)]

    def _sample(self, frames: list[dict], values, number: int) -> dict:
        """The frames' series interpolated at the target times; a progress line."""
        from trhbench.metrics.core import tip_angle_series

        t = np.array([f["t_s"] for f in frames])
        angle = np.interp(self.p.target.t_s, t, tip_angle_series(frames))
        # None, as in the run's records, where the backend reports no contact force: never a force of 0
        reported = all(f["contact_force_n"] is not None for f in frames)
        force = np.interp(self.p.target.t_s, t, [math.hypot(*f["contact_force_n"]) for f in frames]).tolist() if reported else None
        out = {"tip_angle_deg": angle.tolist(), "contact_force_n": force}
        if self.progress:
            rms = float(np.sqrt(np.mean((angle - self.p.target.tip_angle_deg) ** 2)))
            self.progress(f"simulation {number}: {self._show(values)}: tip angle RMS {rms:.3g} deg")
        return out

    def _show(self, values) -> str:
        return ", ".join(f"{n} = {v:.5g}" for n, v in zip(self.names, values))


def _key(values) -> str:
    """Cache key of a parameter vector (12 significant digits: well below the FD step)."""
    return json.dumps([float(f"{v:.12g}") for v in values])


MAX_EVALUATIONS_BYTES = 256 << 20  # (bytes) 40 evaluations of 10^4 samples are ~10 MB


def read_evaluations(path: Path | None, samples: int | None = None) -> dict:
    """The evaluations cache at path ({} if there is none): parameter key -> {tip_angle_deg,
    contact_force_n, ...} with `samples` values each (when given). CalibrationError naming the file
    and the entry for anything a fit could not have written."""
    if path is None or not Path(path).exists():
        return {}
    try:
        cache = json.loads(spec.read_bounded(path, MAX_EVALUATIONS_BYTES))
    except (OSError, ValueError, RecursionError) as exc:
        raise CalibrationError(f"{path}: unreadable: {str(exc)[:200]}") from None
    if not isinstance(cache, dict):
        raise CalibrationError(f"{path}: expected a JSON object of evaluations, got {type(cache).__name__}")
    for key, entry in cache.items():
        problem = _evaluation_problem(key, entry, samples)
        if problem:
            raise CalibrationError(f"{path}: evaluation {key[:60]}: {problem}; remove the file to start the fit afresh")
    return cache


def _evaluation_problem(key: str, entry, samples: int | None) -> str | None:
    try:
        values = json.loads(key)
    except ValueError:
        values = None
    if not isinstance(values, list) or not all(isinstance(v, (int, float)) for v in values):
        return "its key is not a list of parameter values"
    if not isinstance(entry, dict):
        return "expected a JSON object"
    for name in ("tip_angle_deg", "contact_force_n"):
        series = entry.get(name)
        if name == "contact_force_n" and series is None:  # the backend reports no contact force
            continue
        if not isinstance(series, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in series):
            return f"{name}: expected an array of numbers"
        if samples is not None and len(series) != samples:
            return f"{name}: {len(series)} values, expected {samples} (one per target time)"
    return None


def _write_cache(path: Path | None, cache: dict) -> None:
    if path is not None:
        from trhbench.run.results import atomic_write

        atomic_write(Path(path), json.dumps(cache))


# --- the fit -------------------------------------------------------------------------------------

class Residuals:
    """r(u): weighted model - target at the target times, for scaled parameters u."""

    def __init__(self, problem: Problem, evaluator: Evaluator):
        self.p, self.ev = problem, evaluator
        target = problem.target
        if problem.use_force and target.contact_force_n is None:
            raise CalibrationError(f"{target.label}: no contact force series to fit (drop --force)")
        # each channel in units of its own target spread, so that degrees and newtons both count
        self.angle_scale = _spread(target.tip_angle_deg)
        self.force_scale = _spread(target.contact_force_n) if problem.use_force else 1.0

    def values(self, u) -> np.ndarray:
        return np.array([q.from_u(x) for q, x in zip(self.p.parameters, u)], float)

    def of_series(self, s: dict) -> np.ndarray:
        target = self.p.target
        r = [(np.asarray(s["tip_angle_deg"]) - target.tip_angle_deg) / self.angle_scale]
        if self.p.use_force:
            if s["contact_force_n"] is None:
                raise CalibrationError(f"{self.p.backend} reports no contact force: fit the tip angle alone (drop --force)")
            r.append((np.asarray(s["contact_force_n"]) - target.contact_force_n) / self.force_scale)
        return np.concatenate(r)

    def __call__(self, u) -> np.ndarray:
        return self.of_series(self.ev.series([self.values(u)])[0])

    def jacobian(self, u) -> np.ndarray:
        """Forward differences (backward at an upper bound), all columns simulated as one batch."""
        steps = [FD_STEP if x + FD_STEP <= hi else -FD_STEP for x, hi in zip(u, self.upper_u)]
        points = [np.array(u, float) + np.eye(len(u))[j] * h for j, h in enumerate(steps)]
        base, *moved = self.ev.series([self.values(u)] + [self.values(p) for p in points])
        r0 = self.of_series(base)
        return np.column_stack([(self.of_series(s) - r0) / h for s, h in zip(moved, steps)])

    @property
    def upper_u(self) -> np.ndarray:
        return np.array([q.to_u(q.upper) for q in self.p.parameters], float)

    @property
    def lower_u(self) -> np.ndarray:
        return np.array([q.to_u(q.lower) for q in self.p.parameters], float)


def _spread(values) -> float:
    """Standard deviation of a target channel, 1 for a constant one (nothing to normalise by)."""
    sd = float(np.std(values))
    return sd if sd > 0 else 1.0


@dataclass
class FitResult:
    """A finished calibration: per-parameter rows, residual RMS per channel, cost and series."""

    backend: str
    scenario: str
    target: str
    parameters: list[dict]
    residual_rms: dict
    simulations: int
    reused: int
    wall_s: float
    success: bool
    message: str
    condition_number: float | None
    correlations: list[dict]
    series: dict

    def to_dict(self) -> dict:
        return dict(self.__dict__)

    @property
    def identifiable(self) -> bool:
        return all(p["identifiable"] for p in self.parameters)


def calibrate(problem: Problem, progress=None) -> FitResult:
    """Fit the problem's parameters by least squares; the result with confidence intervals."""
    from scipy.optimize import least_squares

    started = time.perf_counter()
    evaluator = Evaluator(problem, progress)
    res_fn = Residuals(problem, evaluator)
    u0 = np.array([q.to_u(v) for q, v in zip(problem.parameters, initial_values(problem))])
    fit = least_squares(res_fn, u0, jac=res_fn.jacobian, bounds=(res_fn.lower_u, res_fn.upper_u),
                        method="trf", x_scale=1.0, xtol=X_TOL, max_nfev=problem.max_evals)
    jac = res_fn.jacobian(fit.x)  # at the solution (least_squares' last one may be of a rejected step)
    rows, cond, corr = _intervals(problem.parameters, fit.x, fit.fun, jac)
    initial, final = evaluator.series([res_fn.values(u0), res_fn.values(fit.x)])
    return FitResult(problem.backend, spec.from_dict(problem.data, problem.source).id, problem.target.label,
                     rows, _rms(problem, final), evaluator.simulations, evaluator.reused,
                     time.perf_counter() - started, bool(fit.success), fit.message, cond, corr,
                     {"t_s": problem.target.t_s.tolist(), "target_tip_angle_deg": problem.target.tip_angle_deg.tolist(),
                      "initial": initial, "fitted": final,
                      "target_contact_force_n": None if problem.target.contact_force_n is None
                      else problem.target.contact_force_n.tolist()})


def _rms(problem: Problem, series: dict) -> dict:
    """Residual RMS of the fitted run per channel [deg, N]."""
    target = problem.target
    out = {"tip_angle_deg": float(np.sqrt(np.mean((np.asarray(series["tip_angle_deg"]) - target.tip_angle_deg) ** 2)))}
    if target.contact_force_n is not None and series["contact_force_n"] is not None:
        diff = np.asarray(series["contact_force_n"]) - target.contact_force_n
        out["contact_force_n"] = float(np.sqrt(np.mean(diff**2)))
    return out


def _intervals(params: list[Parameter], u, r, jac) -> tuple[list[dict], float, list[dict]]:
    """Per-parameter value, CI and identifiability from the Jacobian J (scaled coordinates).

    cov_u = s^2 (J^T J)^+ with s^2 = |r|^2 / (m - n); the interval is u +- t * sd, mapped back
    through the scaling (so a log-scaled parameter's interval is multiplicative).
    """
    from scipy import stats

    m, n = jac.shape
    dof = max(m - n, 1)
    s2 = float(r @ r) / dof
    sv = np.linalg.svd(jac, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else None  # None: singular
    norms = np.linalg.norm(jac, axis=0)
    # a column this small against the largest is zero to double precision: the target ignores it
    dead = norms <= max(m, n) * np.finfo(float).eps * max(norms.max(), np.finfo(float).tiny)
    cov = s2 * np.linalg.pinv(jac[:, ~dead].T @ jac[:, ~dead]) if (~dead).any() else np.zeros((0, 0))
    sd = np.full(n, math.inf)
    sd[~dead] = np.sqrt(np.clip(np.diag(cov), 0, None))
    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, dof)) * sd
    rows = [_row(q, x, h, bool(d)) for q, x, h, d in zip(params, u, half, dead)]
    return rows, cond, _correlations(params, cov, ~dead)


def _row(q: Parameter, u: float, half: float, dead: bool) -> dict:
    """One parameter's fitted value [SI], CI [SI] and whether the target determines it."""
    value = float(q.from_u(u))
    lo, hi = (float(q.from_u(u - half)), float(q.from_u(u + half))) if math.isfinite(half) else (None, None)
    if q.log:
        wide = half > math.log(UNIDENTIFIED_FACTOR)
    else:
        wide = 2 * half > 1.0  # the interval is wider than the whole bounded range
    why = ("the target does not depend on it (its Jacobian column is zero)" if dead else
           f"its {CONFIDENCE:.0%} interval [{lo:.3g}, {hi:.3g}] is wider than "
           + (f"a factor {UNIDENTIFIED_FACTOR:g} either way" if q.log else "its bounds") if wide else "")
    at_bound = q.lower if np.isclose(value, q.lower) else q.upper if np.isclose(value, q.upper) else None
    return {"name": q.name, "value": value, "ci_low": lo, "ci_high": hi, "lower": q.lower, "upper": q.upper,
            "scaling": "log" if q.log else "linear", "identifiable": not (dead or wide), "why": why,
            "at_bound": at_bound}


def _correlations(params: list[Parameter], cov, alive) -> list[dict]:
    """Pairs of fitted parameters correlated above CORRELATED (only their combination is known)."""
    names = [q.name for q, a in zip(params, alive) if a]
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    out = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            rho = float(cov[i, j] / (sd[i] * sd[j])) if sd[i] * sd[j] > 0 else 0.0
            if abs(rho) > CORRELATED:
                out.append({"a": names[i], "b": names[j], "correlation": rho})
    return out


# --- output --------------------------------------------------------------------------------------

def summary_lines(result: FitResult) -> list[str]:
    """The fit as readable lines: one per parameter, then residual, cost and warnings."""
    out = [f"{result.backend} on {result.scenario}, target: {result.target}"]
    for p in result.parameters:
        ci = "unbounded" if p["ci_low"] is None else f"[{p['ci_low']:.4g}, {p['ci_high']:.4g}]"
        flag = "" if p["identifiable"] else f"  NOT IDENTIFIABLE: {p['why']}"
        bound = "" if p["at_bound"] is None else f"  (at its bound {p['at_bound']:g})"
        out.append(f"  {p['name']} = {p['value']:.5g}  {CONFIDENCE:.0%} CI {ci}{bound}{flag}")
    out.append("  residual RMS: " + ", ".join(f"{v:.4g} {k.rsplit('_', 1)[-1]}" for k, v in result.residual_rms.items()))
    out.append(f"  {result.simulations} simulations ({result.reused} reused), {result.wall_s:.1f} s; "
               f"J condition number {'inf (singular)' if result.condition_number is None else format(result.condition_number, '.3g')}; "
               f"{result.message}")
    out += [f"  {c['a']} and {c['b']} correlated ({c['correlation']:+.3f}): only their combination is determined"
            for c in result.correlations]
    return out


def plot_fit(result: FitResult, path) -> Path:
    """PNG of the target, the initial and the fitted tip-angle (and force) histories."""
    from matplotlib.figure import Figure

    s = result.series
    panels = 2 if s["target_contact_force_n"] is not None and s["fitted"]["contact_force_n"] is not None else 1
    fig = Figure(figsize=(7, 3.2 * panels), layout="constrained")
    axes = fig.subplots(panels, 1, squeeze=False)[:, 0]
    channels = [("tip_angle_deg", "target_tip_angle_deg", "tip angle [deg]"),
                ("contact_force_n", "target_contact_force_n", "contact force [N]")][:panels]
    for ax, (key, target_key, label) in zip(axes, channels):
        ax.plot(s["t_s"], s[target_key], "k.", ms=3, label=result.target)
        ax.plot(s["t_s"], s["initial"][key], "--", color="0.5", label="initial")
        ax.plot(s["t_s"], s["fitted"][key], "-", color="#1f77b4", label=f"{result.backend} fitted")
        ax.set_xlabel("t [s]"), ax.set_ylabel(label), ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title("; ".join(f"{p['name'].split('.')[-1]} = {p['value']:.4g}" for p in result.parameters), fontsize=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
