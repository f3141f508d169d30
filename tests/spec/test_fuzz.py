"""Property-based fuzz of the scenario schema (issue 21): any generated scenario is either rejected
with `spec.SpecError` whose every line names the file and a field, or accepted and the analytic
model (the reference's quasi-static elastica, as the `analytic` backend runs it) gives a finite
answer or refuses it with its own ModelRangeError (a `failed` row) — never any other exception.

Generated around the field tables of trhbench/spec/__init__.py: valid values, range edges, extreme
magnitudes, wrong types and unit strings. Derandomized (the same examples every run), at most
MAX_EXAMPLES of them in about a minute; the count is printed (`pytest -s`).
"""
import math
import signal
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from trhbench import spec
from trhbench.physics.torque import ModelRangeError
from trhbench.reference import model
from trhbench.spec import fields

MAX_EXAMPLES = 800
MODEL_BUDGET_S = 20  # one accepted scenario's equilibria; past it the model hangs: a finding
SOURCE = "fuzz.toml"
UNITS = {"LENGTH": ["m", "mm", "cm", "um", "km"], "PRESSURE": ["Pa", "kPa", "MPa", "bar"], "TIME": ["s", "ms", "min"],
         "DENSITY": ["kg/m^3", "g/cm^3"], "MOMENT": ["N*m", "mN*m"], "ACCELERATION": ["m/s^2"],
         "VISCOSITY": ["Pa*s", "mPa*s"], "NONE": [""]}
COUNT = {"examples": 0, "accepted": 0, "finite": 0, "model_refused": 0, "rejected": 0}

extreme = st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e-120, 1e120, 1e308, -1e308, math.inf, -math.inf, math.nan,
                           5e-324, 1e-6, 1e6, -1.0])
wrong_type = st.one_of(st.booleans(), st.text(max_size=8), st.lists(st.integers(), max_size=3),
                       st.dictionaries(st.sampled_from(["times", "values", "x"]), st.integers(), max_size=2))


def mostly(valid, *rare, share: int = 8) -> st.SearchStrategy:
    """`valid` share/10 of the time, else one of `rare` (invalid or extreme values)."""
    return st.integers(0, 9).flatmap(lambda i: valid if i < share else st.one_of(*rare))


def _dim_name(f) -> str:
    dim = getattr(f, "dim", None)
    return next((k for k in UNITS if getattr(__import__("trhbench.spec.units", fromlist=[k]), k, None) == dim), "NONE")


def _near_range(f) -> st.SearchStrategy:
    """Numbers around a quantity's bounds and physical range, and its default."""
    points = [b for b in (f.gt, f.ge, f.lt, f.le, *(f.within or ())) if b is not None]
    if isinstance(f.default, float):
        points.append(f.default)
    around = [p * k for p in points for k in (0.5, 0.999, 1.0, 1.001, 2.0)] + points
    return st.sampled_from(around or [1.0]) | st.floats(-1e3, 1e3, allow_nan=False)


def in_range(f) -> st.SearchStrategy:
    """Valid SI numbers of a quantity: log-uniform over its range (a decade either side of the default
    when open-ended), so that most generated scenarios are accepted and reach the model."""
    lo = max(b for b in (f.gt, f.ge, (f.within or (None,))[0], -math.inf) if b is not None)
    hi = min(b for b in (f.lt, f.le, (f.within or (None, None))[1], math.inf) if b is not None)
    centre = abs(f.default) if isinstance(f.default, float) and f.default else 1.0
    lo_mag, hi_mag = max(lo, centre / 10, 1e-300) if lo >= 0 else centre / 10, min(hi, centre * 10)
    if not lo_mag < hi_mag:
        return st.just(centre)
    sign = st.just(1.0) if lo >= 0 else st.sampled_from([1.0, -1.0])
    logs = st.floats(math.log10(lo_mag), math.log10(hi_mag))
    return st.builds(lambda s_, e: min(max(s_ * 10**e, lo if lo > -math.inf else -hi), hi), sign, logs).filter(
        lambda x: (f.gt is None or x > f.gt) and (f.lt is None or x < f.lt))


def quantity_value(f) -> st.SearchStrategy:
    """A value for a Quantity (or a Vector's item): mostly valid numbers, then unit strings, range
    edges, extremes and wrong types."""
    valid = in_range(f) if isinstance(f, fields.Quantity) else st.floats(-1e2, 1e2, allow_nan=False)
    edges = _near_range(f) if isinstance(f, fields.Quantity) else valid
    with_unit = st.builds(lambda x, u: f"{x:g} {u}".strip(), valid | extreme, st.sampled_from(UNITS[_dim_name(f)] + ["kg", "bogus"]))
    return mostly(valid, edges, with_unit, extreme, wrong_type, share=7)


def field_value(f) -> st.SearchStrategy:
    if isinstance(f, fields.Quantity):
        return quantity_value(f)
    if isinstance(f, fields.Integer):
        return mostly(st.integers(1, 40), st.integers(-3, 2000), st.sampled_from([0, 1, 10**30]), wrong_type)
    if isinstance(f, fields.Choice):
        return mostly(st.sampled_from(f.choices), wrong_type, share=9)
    if isinstance(f, fields.Vector):
        item = quantity_value(fields.Quantity(dim=f.dim))
        small = st.floats(-20, 20, allow_nan=False) if not f.positive else st.floats(1e-3, 1.0)
        return mostly(st.lists(small, min_size=3, max_size=3), st.lists(item, min_size=3, max_size=3),
                      st.lists(item, max_size=4), wrong_type)
    if isinstance(f, fields.Schedule):
        item = quantity_value(fields.Quantity(dim=f.dim))
        knots = st.integers(1, 6).flatmap(lambda n: st.fixed_dictionaries({
            "times": st.one_of(st.just([0.05 * i for i in range(n)]), st.lists(quantity_value(fields.Quantity(dim=fields.units.TIME)), min_size=n, max_size=n)),
            "values": st.lists(item, min_size=n, max_size=n)}))
        valid = in_range(fields.Quantity(default=2e4 if f.dim == fields.units.PRESSURE else 4e-3, ge=0))
        return mostly(st.one_of(valid, knots), item, wrong_type, share=7)
    return st.one_of(st.text(max_size=10), wrong_type)


def table(fields_: dict, base: dict) -> st.SearchStrategy:
    """`base` with some keys of the field table overridden by generated values (and sometimes an unknown key)."""
    keys = st.lists(st.sampled_from(list(fields_)), unique=True, max_size=3)
    extra = mostly(st.just({}), st.dictionaries(st.sampled_from(["colour", "lenght"]), st.integers(), max_size=1), share=9)

    def build(chosen):
        return st.fixed_dictionaries({k: field_value(fields_[k]) for k in chosen}).flatmap(
            lambda over: extra.map(lambda e: {**base, **over, **(e if not over else {})}))

    return keys.flatmap(build)


FLEXOR = {"model": "flexor", "pressure": "20 kPa"}
MOMENT = {"model": "constant_moment", "moment": "4 mN*m"}
BOX = {"size": [0.02, 0.02, 0.02], "position": [0.08, 0.0, -0.05]}

scenario_data = st.fixed_dictionaries({
    "id": mostly(st.just("fuzz-v1"), st.just("Bad Id"), st.just("x/../y-v1"), share=9),
    "finger": table(spec.FINGER, {}),
    "actuator": st.sampled_from([FLEXOR, MOMENT]).flatmap(lambda base: table(spec.ACTUATOR, base)),
    "environment": table(spec.ENVIRONMENT, {}),
    "simulation": table(spec.SIMULATION, {"duration": 0.2, "output_interval": 0.05}),
    "obstacles": mostly(st.just([]), st.lists(table(spec.OBSTACLE, BOX), min_size=1, max_size=2), share=6),
})


def _alarm(signum, frame):
    raise TimeoutError(f"the model took over {MODEL_BUDGET_S} s")


def finite_answer(scenario: spec.Scenario) -> bool:
    """Run the analytic backend's path (QuasiStatic at a few output times): True if finite, False if the
    model refused with ModelRangeError; anything else propagates (a finding)."""
    duration = scenario.simulation.duration
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(MODEL_BUDGET_S)
    try:
        path = model.QuasiStatic(scenario)
        shapes = [path.step(t) for t in (0.0, duration / 2, duration)]
    except ModelRangeError:
        return False
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    for shape in shapes:
        assert np.all(np.isfinite(shape.x)) and np.all(np.isfinite(shape.z)) and math.isfinite(shape.tip_angle)
    return True


def check(data: dict) -> None:
    """The property, for one generated scenario."""
    COUNT["examples"] += 1
    try:
        scenario = spec.from_dict(data, SOURCE)
    except spec.SpecError as exc:
        COUNT["rejected"] += 1
        assert exc.lines and all(line.startswith(f"{SOURCE}: ") and "\n" not in line for line in exc.lines), exc.lines
        named = [line.split(": ", 2)[1] for line in exc.lines]
        assert all(n and n[0].isalpha() for n in named), exc.lines
        return
    COUNT["accepted"] += 1
    if finite_answer(scenario):
        COUNT["finite"] += 1
    else:
        COUNT["model_refused"] += 1


@settings(max_examples=MAX_EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much])
@given(scenario_data)
def test_any_scenario_is_rejected_with_a_field_or_answered_finitely(data):
    check(data)


def test_report_fuzz_count(capsys):
    """Prints how many cases the fuzz ran (run after it; `pytest -s tests/spec/test_fuzz.py`)."""
    with capsys.disabled():
        print(f"\nschema fuzz: {COUNT}")


@pytest.mark.parametrize("text", [
    'id = "fuzz-v1"\n[finger]\nlength = 1e308\n[actuator]\npressure = "1 kPa"\n[simulation]\nduration = 1\n',
    'id = "fuzz-v1"\n[finger]\nthickness = "1e-120 m"\n[actuator]\npressure = "1 kPa"\n[simulation]\nduration = 1\n',
    'id = "fuzz-v1"\n[actuator]\npressure = nan\n[simulation]\nduration = inf\n',
])
def test_toml_edge_values_are_rejected_naming_the_field(text):
    """TOML's own inf/nan and overflow-sized numbers, through the parser as a user writes them."""
    with pytest.raises(spec.SpecError) as err:
        spec.from_dict(tomllib.loads(text), SOURCE)
    assert all(line.startswith(f"{SOURCE}: ") for line in err.value.lines)
