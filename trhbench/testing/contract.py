"""The physics contract: a backend class on four independent checks against closed forms, with the
cases and bounds the class claims in its `contract` (the terms: `trhbench.backends.contract_cases`).

(a) arc: a uniform moment M with gravity off bends the finger into a circular arc, tip angle
    theta = M L / EI (`model.uniform_moment_tip_angle`);
(b) propped: a clamped finger whose tip rests on a frictionless box carries the small-deflection
    prop reaction R = 3 M / (2 a) under a tip moment, w (6 L^2 - 4 L a + a^2) / (8 a) under its net
    weight w per length (3 w L / 8 at a = L), a the contact's distance from the clamp;
(c) unshipped: an extensor in a custom fluid with tilted gravity and two boxes, unlike every shipped
    scenario, gives finite output (or the backend refuses it with `Unsupported` and a reason);
(d) propped_friction: (b) on a knife edge with friction 0.3 under a non-default finger, away from the
    tip: the reaction 3 M / (2 a) still, within the Coulomb cone about the finger's tilted normal.

`check_backend(cls)` runs every case on a class (a plugin author's own test calls it);
`check_case(cls, check, case)` runs one, raising AssertionError with what was measured and the bound.
"""
from __future__ import annotations

import functools
import math
import re

import numpy as np

from trhbench import physics
from trhbench.backends.base import Unsupported
from trhbench.backends.contract_cases import COMMON, KEYS, KNIFE_CONTACT, REQUIRED, SCENARIO, SLOPE, ramp
from trhbench.metrics import curvature_profile
from trhbench.physics import actuation
from trhbench.reference import model
from trhbench.run.simulate import simulate
from trhbench.spec import output_times
from trhbench.testing.scenarios import make

UNSHIPPED = """
[finger]
length = "80 mm"
[actuator]
model = "extensor"
pressure = { times = [0, 0.05], values = ["0 kPa", "5 kPa"] }
[environment]
gravity = ["2 m/s^2", "0 m/s^2", "-9 m/s^2"]
medium = "custom"
fluid_density = "1100 kg/m^3"
fluid_viscosity = "0.01 Pa*s"
[[obstacles]]
size = ["20 mm", "40 mm", "20 mm"]
position = ["60 mm", "0 mm", "30 mm"]
friction = 0.5
[[obstacles]]
size = ["10 mm", "10 mm", "10 mm"]
position = ["50 mm", "80 mm", "-20 mm"]
"""


def unshipped(duration: str = "0.1 s", interval: str = "0.05 s") -> spec.Scenario:
    """A finger and medium no shipped scenario has: an 80 mm extensor in a dense, viscous fluid, gravity
    off the axes, a frictional box in front of it and one beside it."""
    return make(UNSHIPPED, duration=duration, interval=interval)


def check_backend(cls, name: str | None = None) -> list[str]:
    """Run every case of every check that backend class `cls` claims in `cls.contract`.

    name : the name its runs go under (default the class's own name)
    Returns the ids of the cases run ("arc-0", ...). Raises AssertionError listing each problem of
    the declaration, else each case that failed (a bound missed, an exception raised, or an `xfail`
    case that passed), with what was measured against which bound.
    """
    name = name or cls.__name__
    problems = declaration_problems(cls)
    if problems:
        raise AssertionError(f"{name} declares a malformed contract:\n  " + "\n  ".join(problems))
    failures, ran = [], []
    for check, i, case in each_case(cls):
        ran.append(f"{check}-{i}")
        failure = _outcome(cls, check, case, name)
        if failure:
            failures.append(f"{check}-{i}: {failure}")
    if failures:
        raise AssertionError(f"{name} fails the physics contract:\n  " + "\n  ".join(failures))
    return ran


def _outcome(cls, check: str, case: dict, name: str) -> str | None:
    """Why the case failed, or None where it passed (or failed as its `xfail` says it does)."""
    try:
        check_case(cls, check, case, name)
    except Exception as exc:  # an engine's own error is a failed case like a missed bound
        if "xfail" in case:
            return None
        return str(exc) if isinstance(exc, AssertionError) else f"{type(exc).__name__}: {exc}"
    return f"passed, but the contract says it fails ({case['xfail']})" if "xfail" in case else None


def each_case(cls):
    """(check, index, case) for every case of `cls.contract`, checks in CHECKS order."""
    for check in CHECKS:
        for i, case in enumerate(cases(cls, check)):
            yield check, i, case


def cases(cls, check: str) -> list[dict]:
    """The cases `cls` claims for one check (unshipped's single case as a list)."""
    entry = cls.contract.get(check, [])
    return list(entry) if isinstance(entry, (list, tuple)) else [entry]


def declaration_problems(cls) -> list[str]:
    """What is wrong with `cls.contract` itself: a check missing or unknown, a key no check reads."""
    contract = cls.contract
    if not isinstance(contract, dict) or not contract:
        return [f"no contract: declare {{{', '.join(repr(c) for c in CHECKS)}}} on the class"]
    problems = [f"unknown check {c!r}; the checks are {', '.join(CHECKS)}" for c in contract if c not in CHECKS]
    problems += [f"no {c!r} entry: declare [] with a comment where the check does not apply"
                 for c in CHECKS if c not in contract]
    for check, i, case in each_case(cls):
        problems += [f"{check}-{i}: {p}" for p in _case_problems(check, case)]
    return problems


def _case_problems(check: str, case) -> list[str]:
    """The problems of one case: not a dict, keys no check reads, required keys absent."""
    if not isinstance(case, dict):
        return [f"a case is a dict, not {type(case).__name__}"]
    known = KEYS[check] | COMMON
    problems = [f"unknown key {k!r}; {check} reads {', '.join(sorted(known))}" for k in case if k not in known]
    required = REQUIRED[check] | ({"force"} if check == "propped_friction" and "unsupported" not in case else set())
    problems += [f"no {k!r}" for k in sorted(required - set(case))]
    problems += [f"unknown scenario keyword {k!r}; known: {', '.join(sorted(SCENARIO))}"
                 for k in case.get("scenario", {}) if k not in SCENARIO]
    return problems


def check_case(cls, check: str, case: dict, name: str | None = None) -> None:
    """Run one case of `check` (a CHECKS key) on backend class `cls`; AssertionError where it fails."""
    CHECKS[check](cls, case, name or cls.__name__)


def scenario(finger=None, moment="0 N*m", zeta=None, duration=0.3, interval=0.05, load="moment", box=None,
             friction=0.0):
    """A constant_moment case, gravity off unless load = "weight" (then the moment is 0).

    moment : a quantity string, a schedule table, or (function of the finger, ramp time [s]).
    friction : Coulomb coefficient of the box.
    """
    finger_lines = "".join(f"{k} = {v}\n" for k, v in (finger or {}).items())
    if zeta is not None:
        finger_lines += f"damping_ratio = {zeta}\n"
    if isinstance(moment, tuple):  # the finger decides the moment: probe it first
        value, ramp_s = moment
        probe = make(f"[finger]\n{finger_lines}[actuator]\nmodel = \"constant_moment\"\nmoment = \"0 N*m\"\n")
        moment = ramp(value(probe.finger), ramp_s, max(1.0, duration))
    elif not moment.startswith("{"):
        moment = f'"{moment}"'
    if load == "weight":
        moment, gravity = '"0 N*m"', "[0, 0, -9.81]"
    else:
        gravity = "[0, 0, 0]"
    body = f"[finger]\n{finger_lines}[actuator]\nmodel = \"constant_moment\"\nmoment = {moment}\n"
    body += f"[environment]\ngravity = {gravity}\n"
    if box:
        size, position = box
        body += f"[[obstacles]]\nsize = {list(size)}\nposition = {list(position)}\nfriction = {friction}\n".replace("'", '"')
    return make(body, duration=f"{duration} s", interval=f"{interval} s")


@functools.cache
def slope() -> float:
    """SLOPE's value: 1.05 x the tip slope |w| L^3 / (48 EI) of the default finger in air [rad]: the
    contact normal at the box edge is tilted by at most that, which bounds |F_x| / |F_z|."""
    sc = scenario(load="weight")
    return 1.05 * abs(physics.net_weight_per_length(sc)[2]) * sc.finger.length**3 / (48 * sc.finger.bending_stiffness)


def prop_reaction(sc, a: float) -> float:
    """Small-deflection prop reaction [N] at distance a [m] from the clamp."""
    L = sc.finger.length
    if np.any(sc.environment.gravity):
        w = -physics.net_weight_per_length(sc)[2]
        return w * (6 * L**2 - 4 * L * a + a**2) / (8 * a)
    return 1.5 * actuation.Actuation(sc).moment(sc.simulation.duration, 0.0) / a


def friction_cone(sc, mu: float, a: float) -> float:
    """Largest |F_t| / |F_n| [1] of a Coulomb contact whose normal is tilted by 1.1 x the propped
    finger's slope M a / (4 EI) at a [m]."""
    tilt = math.tan(1.1 * actuation.Actuation(sc).moment(sc.simulation.duration, 0.0) * a
                    / (4 * sc.finger.bending_stiffness))
    return (mu + tilt) / (1 - mu * tilt)


def _expect(ok, message: str) -> None:
    """AssertionError(message) unless ok (explicit, so that `python -O` keeps the checks)."""
    if not ok:
        raise AssertionError(message)


def _run(cls, case: dict, sc, name: str):
    """The case's trace (quick settings first where the case asks for them)."""
    return simulate(sc, name, case.get("settings", {}), quick=case.get("quick", False), backend_class=cls)


def _refused(cls, case: dict, sc, name: str) -> None:
    """AssertionError unless the run raises Unsupported whose message matches case["unsupported"]."""
    try:
        _run(cls, case, sc, name)
    except Unsupported as exc:
        _expect(re.search(case["unsupported"], str(exc)),
                f"refused with {str(exc)!r}, which does not match {case['unsupported']!r}")
        return
    raise AssertionError(f"ran, but the contract says it is refused (Unsupported matching {case['unsupported']!r})")


def _arrays(frame: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The frame's s_m, x_m, z_m [m] as arrays."""
    return tuple(np.asarray(frame[k], float) for k in ("s_m", "x_m", "z_m"))


def check_arc(cls, case: dict, name: str) -> None:
    """(a): the settled shape under a uniform moment against the circular arc of tip angle M L / EI."""
    sc = scenario(**case["scenario"])
    last = _run(cls, case, sc, name).final
    L = sc.finger.length
    theta = model.uniform_moment_tip_angle(sc, sc.simulation.duration)
    s, x, z = _arrays(last)
    radius = L / theta
    tip = last["tip_angle_rad"]
    _expect(tip is not None, "arc: no tip angle reported")
    _expect(abs(tip - theta) <= max(case["tip"] * abs(theta), 1e-12),  # pytest.approx(theta, rel=tip)
            f"arc: tip angle {tip:.6g} rad, the arc's {theta:.6g} rad: relative error {abs(tip / theta - 1):.3g} "
            f"over the bound {case['tip']:g}")
    if "tip_position" in case:
        end = (radius * math.sin(theta), -radius * (1 - math.cos(theta)))
        miss = math.hypot(x[-1] - end[0], z[-1] - end[1])
        _expect(miss < case["tip_position"] * L,
                f"arc: tip {miss / L:.3g} L from the arc's tip, over the bound {case['tip_position']:g} L")
    if "shape" in case:
        arc = radius * np.sin(s / radius), -radius * (1 - np.cos(s / radius))
        worst = np.max(np.hypot(x - arc[0], z - arc[1]))
        _expect(worst < case["shape"] * L,
                f"arc: a point {worst / L:.3g} L from the arc, over the bound {case['shape']:g} L")
    if "radial" in case:
        worst = np.max(np.abs(np.hypot(x, z + radius) / radius - 1))
        _expect(worst < case["radial"], f"arc: distance from the arc's centre off the radius by {worst:.3g} "
                                        f"(relative), over the bound {case['radial']:g}")
    if "curvature" in case:
        _, kappa = curvature_profile(x, z)
        worst = np.max(np.abs(kappa / (theta / L) - 1))
        _expect(np.allclose(kappa, theta / L, rtol=case["curvature"]),
                f"arc: curvature off theta / L by {worst:.3g} (relative), over the bound {case['curvature']:g}")


def _reaction(sc, last: dict, contact, force_bound: float, tangential, what: str) -> None:
    """-F_z between the prop reactions of the contact range's ends, |F_t| within tangential x |F_z|."""
    _expect(last["contact_force_n"] is not None, f"{what}: the backend reports no contact force")
    near, far = contact
    force = np.asarray(last["contact_force_n"], float)
    # R decreases with a: the nearest possible contact bounds it from above, the farthest from below
    low, high = (1 - force_bound) * prop_reaction(sc, far), (1 + force_bound) * prop_reaction(sc, near)
    _expect(low < -force[2] < high, f"{what}: -F_z = {-force[2]:.6g} N, outside ({low:.6g}, {high:.6g}) N: "
                                    f"R = {prop_reaction(sc, far):.6g} N at a = {far:g} m within {force_bound:g}")
    bound = slope() if tangential == SLOPE else tangential
    ratio = max(abs(force[0]), abs(force[1])) / abs(force[2]) if force[2] else math.inf
    _expect(max(abs(force[0]), abs(force[1])) <= bound * abs(force[2]),
            f"{what}: |F_t| / |F_z| = {ratio:.3g}, over the bound {bound:.3g}")


def check_propped(cls, case: dict, name: str) -> None:
    """(b): the prop reaction of a finger resting on a frictionless box."""
    sc = scenario(**case["scenario"])
    last = _run(cls, case, sc, name).final
    L = sc.finger.length
    _reaction(sc, last, case.get("contact", (L, L)), case["force"], case["tangential"], "propped")
    if "tip_held" in case:
        _expect(abs(last["z_m"][-1]) < case["tip_held"],
                f"propped: the tip at z = {last['z_m'][-1]:.3g} m, the support holds it within {case['tip_held']:g} m")


def check_propped_friction(cls, case: dict, name: str) -> None:
    """(d): the prop reaction on a frictional knife edge, within the Coulomb cone."""
    sc = scenario(**case["scenario"])
    if "unsupported" in case:
        return _refused(cls, case, sc, name)
    last = _run(cls, case, sc, name).final
    contact = case.get("contact", KNIFE_CONTACT)
    tangential = case.get("tangential", friction_cone(sc, sc.obstacles[0].friction, contact[1]))
    _reaction(sc, last, contact, case["force"], tangential, "propped_friction")


def check_unshipped(cls, case: dict, name: str) -> None:
    """(c): an unshipped spec gives finite output of the declared fields, or a refusal with its reason."""
    sc = unshipped()
    if "unsupported" in case:
        return _refused(cls, case, sc, name)
    trace = _run(cls, case, sc, name)
    _expect(len(trace.frames) == len(output_times(sc)) + 1,  # t = 0 and every output time
            f"unshipped: {len(trace.frames)} frames, expected {len(output_times(sc)) + 1} (t = 0 and each output time)")
    for f in trace.frames:  # simulate refuses non-finite states; this says what is recorded
        _expect(all(np.all(np.isfinite(v)) for v in _arrays(f)), f"unshipped: a non-finite centreline at t = {f['t_s']:g} s")
        _expect(f["contact_force_n"] is None or len(f["contact_force_n"]) == 3,
                f"unshipped: a contact force of {len(f['contact_force_n'])} components at t = {f['t_s']:g} s")
    s, x, z = _arrays(trace.final)
    tip = trace.final["tip_angle_rad"]
    tip = math.atan2(z[-2] - z[-1], x[-1] - x[-2]) if tip is None else tip
    _expect(tip < 0, f"unshipped: tip angle {tip:.3g} rad; the extensor curls toward +z (negative)")
    if trace.final["contact_force_n"] is None:
        _expect(any("contact force" in n for n in trace.notes), "unshipped: no contact force and no note saying why")
    if "note" in case:
        _expect(any(case["note"] in n for n in trace.notes), f"unshipped: no note contains {case['note']!r}")


CHECKS = {"arc": check_arc, "propped": check_propped, "propped_friction": check_propped_friction,
          "unshipped": check_unshipped}
