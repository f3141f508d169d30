"""Static reference of the two-finger pinch (issue 30): two mirrored fingers hold a free box between
their tips, then the box's net weight comes on (its support is removed).

By symmetry the box neither turns nor moves across the mirror plane, and each finger carries half
of it. In finger 0's own frame the box's face is a plane the tip presses on (a unilateral normal
constraint) that is free to slide along itself with the tip: while the contact sticks, the box
moves with the tips, and the finger feels a dead force of half the net weight along the face at
the contact point (down for gravity). Stick holds while |W|/2 <= mu N; past it the box slides out
(dropped). The contact point lies on the rounded tip's cap, r = contact_thickness / 2 from the tip
node along the face's normal, so the tangential force also puts a couple -r T (n x t) on the tip;
the cap rolls on the face, so the box moves by the contact's material displacement,
t . d(node) + (t . J a) d(theta) with a = -r n (J: a quarter turn).

Each equilibrium is the planar elastica with its tip on the plane (`model.Elastica`, solve_bvp),
followed along the load path: the fingers close on the weightless box (the support carries its
weight: a frictionless squeeze whatever mu, normal force N0), then the weight ramps on. The
landing, a slip and a lift-off are found between load steps by root finding on the load time.

The holding limit is where 2 mu N equals the net weight: the largest net weight held at the final
actuation, and the smallest supply pressure (or moment) that holds the body's net weight; both
assume the tips stay on the faces. The error estimate is the difference from the same path and
limits at a 100x tighter solve_bvp tolerance.

Anything other than two mirrored planar fingers on a box has no reference: `static` returns a
`problem` saying the rows are a cross-engine comparison.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import brentq

from trhbench import physics
from trhbench.physics import bodies as solids
from trhbench.physics.torque import ModelRangeError
from trhbench.reference import model
from trhbench.spec import Body, Scenario

MODEL = ("two mirrored planar elasticas (solve_bvp) with their tips on the box's faces, half the net "
         "weight along each face, Coulomb stick, load-path continuation")
CROSS_ENGINE = "no reference: its rows are a cross-engine comparison"
TOL = 1e-8  # solve_bvp tolerance of the reference; the error estimate reruns at TOL / 100
SYMMETRY = 1e-9  # relative tolerance of the mirror-symmetry and planarity checks
N_PATH = 40  # load steps of the path (plus the schedules' knots and the support's times)
STICK = 1e-9  # relative slack of |T| <= mu N


class NoReference(Exception):
    """The scenario is not a symmetric planar pinch of a box: the message says why."""


@dataclass(frozen=True)
class Pinch:
    """A symmetric pinch seen from finger 0, lengths [m], vectors in its (u, v) = (x, -z) plane.

    `local` is finger 0 alone in its frame (`Scenario.in_finger_frame`); the face it touches has
    unit outward `normal` (from the box toward the finger) and `along`, the net weight's direction
    along it; the tip node is on the face when normal . node = `offset` (the face plane plus the
    contact radius `radius`); the box's centre at t = 0 is `centre`, its half sizes `half_along`,
    `half_normal`. The mirror plane is `mirror` . p = `mirror_offset` (finger 0 on its negative
    side). `net_weight` [N] is signed along `along`."""

    scenario: Scenario
    local: Scenario
    body: Body
    normal: np.ndarray
    along: np.ndarray
    offset: float
    radius: float
    centre: np.ndarray
    half_along: float
    half_normal: float
    mirror: np.ndarray
    mirror_offset: float
    net_weight: float

    @property
    def mu(self) -> float:
        return self.body.friction

    def weight_at(self, t: float) -> float:
        """Net weight the fingers carry at time t [s] (the support takes the rest), signed along `along` [N]."""
        return self.net_weight * (1.0 - self.body.support_share(t))


# ----------------------------------------------------------------------------- which scenarios


def symmetric_pinch(scenario: Scenario) -> Pinch:
    """The pinch of `scenario`, or NoReference saying why it is not a symmetric planar one."""
    fingers, bodies = scenario.fingers, scenario.bodies
    if len(fingers) != 2 or len(bodies) != 1 or scenario.obstacles or scenario.loads:
        raise NoReference(f"{len(scenario.all_fingers)} finger(s), {len(bodies)} free body(ies) and "
                          f"{len(scenario.obstacles)} obstacle(s): the pinch reference is two fingers on one body, "
                          "without obstacles or point loads")
    f0, f1 = fingers
    body = bodies[0]
    if body.shape != "box":
        raise NoReference(f"a {body.shape} between the fingers: the pinch reference holds a box by two parallel faces")
    if f0.finger != f1.finger or f0.actuator != f1.actuator:
        raise NoReference("asymmetric grasp: the two fingers differ in their [finger] or [actuator] settings")
    if f0.finger.tip != "rounded":
        raise NoReference("a square tip on the box's face is not modelled by the pinch reference")
    gap = np.subtract(f1.base, f0.base)
    if not np.linalg.norm(gap) > 0:
        raise NoReference("asymmetric grasp: the two fingers share one clamp")
    m = gap / np.linalg.norm(gap)
    mid = (np.asarray(f0.base) + np.asarray(f1.base)) / 2
    _check_mirror(f0, f1, m)
    frame = f0.frame
    lateral = frame[:, 1]
    scale = f0.finger.length
    rotation = solids.rotation_matrix(body.rotation)
    gravity = np.asarray(scenario.environment.gravity, float)
    g = float(np.linalg.norm(gravity))
    checks = ((abs(m @ lateral) <= SYMMETRY, "3-D grasp: the fingers bend in different planes"),
              (abs((np.asarray(body.position) - mid) @ m) <= SYMMETRY * scale,
               "asymmetric grasp: the box's centre is off the fingers' mirror plane"),
              (abs((np.asarray(body.position) - mid) @ lateral) <= SYMMETRY * scale,
               "3-D grasp: the box's centre is off the fingers' bending plane"),
              (g == 0 or abs(gravity @ m) <= SYMMETRY * g, "asymmetric grasp: gravity pulls across the mirror plane"),
              (g == 0 or abs(gravity @ lateral) <= SYMMETRY * g, "3-D grasp: gravity is out of the bending plane"))
    for ok, why in checks:
        if not ok:
            raise NoReference(why)
    return _pinch(scenario, body, m, mid, rotation, gravity)


def _check_mirror(f0, f1, m: np.ndarray) -> None:
    """NoReference unless finger 1 is finger 0 mirrored in the plane normal to m."""
    reflect = lambda v: np.asarray(v) - 2 * (np.asarray(v) @ m) * m
    if (np.linalg.norm(np.asarray(f1.direction) - reflect(f0.direction)) > SYMMETRY
            or np.linalg.norm(np.asarray(f1.curl) - reflect(f0.curl)) > SYMMETRY):
        raise NoReference("asymmetric grasp: the second finger is not the first mirrored between their clamps")


def _pinch(scenario: Scenario, body: Body, m, mid, rotation, gravity) -> Pinch:
    """The Pinch of a symmetric scenario: the box's axes must be the mirror normal, the bending
    plane's normal, and the direction along the face."""
    f0 = scenario.fingers[0]
    frame = f0.frame
    lateral = frame[:, 1]
    axis = lambda v: next((k for k in range(3) if abs(abs(rotation[:, k] @ v) - 1) <= SYMMETRY), None)
    k_n, k_y = axis(m), axis(lateral)
    if k_n is None or k_y is None:
        raise NoReference("asymmetric or 3-D grasp: the box is turned, its faces not parallel to the mirror and "
                          "bending planes")
    k_t = 3 - k_n - k_y
    uv = lambda w: np.array([w @ frame[:, 0], -(w @ frame[:, 2])])  # a world vector in finger 0's (u, v)
    normal = uv(-m)  # the face of finger 0's side faces it
    half_normal, half_along = body.size[k_n] / 2, body.size[k_t] / 2
    centre = uv(np.asarray(body.position) - np.asarray(f0.base))
    radius = f0.finger.collision_radius
    g = float(np.linalg.norm(gravity))
    along = uv(gravity / g) if g > 0 else np.array([-normal[1], normal[0]])
    offset = float(normal @ centre) + half_normal + radius
    if offset >= 0:
        raise NoReference("the finger's clamp is not outside the box's face it is to press on")
    w = float(np.linalg.norm(solids.net_weight(body, scenario)))
    sign = 1.0 if body.mass >= scenario.environment.fluid_density * body.volume else -1.0
    return Pinch(scenario, scenario.in_finger_frame(0), body, normal, along, offset, radius, centre, half_along,
                 half_normal, uv(m), float(uv(m) @ uv(mid - np.asarray(f0.base))), sign * w)


# ----------------------------------------------------------------------------- one equilibrium


@dataclass
class Equilibrium:
    """One solve of finger 0: the solve_bvp solution, its Elastica, and in contact the normal force
    N >= 0 and tangential force T (along `along`) of the box on the finger [N]."""

    el: model.Elastica
    sol: object
    contact: bool
    normal_force: float = 0.0
    tangential_force: float = 0.0

    @property
    def tip_angle(self) -> float:
        return float(self.sol.p[0])

    def tip(self) -> np.ndarray:
        """The tip node, (u, v) [m]."""
        return self.sol.sol(1.0)[1:3] * self.el.L

    def nodes(self, n: int = 201) -> np.ndarray:
        """Centreline points (u, v) [m], shape (n, 2)."""
        return self.sol.sol(np.linspace(0, 1, n))[1:3].T * self.el.L


def solve(pinch: Pinch, t: float, contact: bool, guess=None, tol: float = TOL, local: Scenario | None = None,
          weight: float | None = None) -> Equilibrium:
    """Finger 0 at the load of time t [s]: free, or with its tip on the face carrying `weight` [N]
    (default the net weight on at t) half along the face; `local` replaces its scenario (the limits)."""
    local = pinch.local if local is None else local
    if not contact:
        el = model.Elastica(local, t)
        return Equilibrium(el, el.solve(guess=guess, tol=tol), False)
    tangential = (pinch.weight_at(t) if weight is None else weight) / 2
    force = tangential * pinch.along
    couple = _cross(-pinch.radius * pinch.normal, force)  # the force acts at the cap's contact point, r from the node
    el = model.Elastica(local, t, tip_force=(force[0], -force[1]), tip_couple=couple)
    sol = el.solve(guess=guess, face=(pinch.normal, pinch.offset), tol=tol)
    return Equilibrium(el, sol, True, float(sol.p[1]) * el.EI / el.L**2, tangential)


def _cross(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


# ----------------------------------------------------------------------------- the load path


@dataclass
class Path:
    """The pinch followed along the load path (`follow`): the state ("open": not touching, "held",
    "dropped"), the last equilibrium, the box's displacement along `along` from t = 0 [m] and the
    times [s] of the landing and of the drop, and the equilibrium and box displacement at the
    weight's onset (the squeeze)."""

    pinch: Pinch
    tol: float = TOL
    state: str = "open"
    t: float = 0.0
    eq: Equilibrium | None = None
    box_shift: float = 0.0
    landed_at: float | None = None
    dropped_at: float | None = None
    squeeze: Equilibrium | None = None
    shift_at_onset: float | None = None
    closed_at: float | None = None  # when the fingers, having dropped the box, meet each other (not followed on)
    last_held: Equilibrium | None = None  # the latest equilibrium with the tip on the face
    let_go_at: float | None = None  # when the fingers last left the weightless box [s]

    def step(self, t: float) -> None:
        """Equilibrium at the load of time t [s], continued from the last one."""
        before = self.t
        if self.closed_at is not None:
            return
        if self.state == "held":
            self._held_step(t)
        else:
            self._free_step(t)
        if self.onset is not None and before <= self.onset <= t and self.shift_at_onset is None:
            self.squeeze, self.shift_at_onset = (self.eq if self.state == "held" else None), self.box_shift
        self.t = t

    @property
    def onset(self) -> float | None:
        """When the weight starts to come on [s] (0 without a support); None without a net weight."""
        if self.pinch.net_weight == 0:
            return None
        removed = self.pinch.body.support_removed_at
        return 0.0 if removed is None else removed

    def _free_step(self, t: float) -> None:
        p = self.pinch
        eq = solve(p, t, False, self._guess(), self.tol)
        if self.state == "open" and p.weight_at(t) != 0:  # nothing holds the box once its weight comes on
            self.state, self.dropped_at = "dropped", self.onset
        if self.state == "open" and self._gap(eq) < 0:  # the tip reached the face's plane: find when
            landed = _root(lambda s: self._gap(solve(p, s, False, self._guess(), self.tol)), self.t, t)
            self.eq = solve(p, landed, False, self._guess(), self.tol)
            self._land(landed)
            self.t = landed
            return self._held_step(t)
        if self.state == "dropped" and self._fingers_meet(eq):
            self.closed_at = t  # the reference has no finger-on-finger contact: the path ends here
            return
        self.eq = eq
        self._check_fingers_apart(eq)

    def _land(self, t: float) -> None:
        """The tip touches the face at time t [s]: the contact must be on the face, by the tip's cap."""
        self.landed_at = t if self.landed_at is None else self.landed_at
        self.state = "held"
        self.eq = self.last_held = solve(self.pinch, t, True, self.eq.sol, self.tol)
        self._check_geometry(self.eq)

    def _held_step(self, t: float) -> None:
        p = self.pinch
        eq = solve(p, t, True, self.eq.sol, self.tol)
        if eq.normal_force < 0 and eq.tangential_force == 0:  # weightless, the box lets go of the fingers: it stays
            lifted = _root(lambda s: solve(p, s, True, self.eq.sol, self.tol).normal_force, self.t, t)
            self._hold(solve(p, lifted, True, self.eq.sol, self.tol))
            self.state, self.t, self.let_go_at = "open", lifted, lifted
            return self._free_step(t)
        if _slips(p, eq):
            slipped = _root(lambda s: _stick_margin(p, solve(p, s, True, self.eq.sol, self.tol)), self.t, t)
            self._hold(solve(p, slipped, True, self.eq.sol, self.tol))
            self.state, self.dropped_at = "dropped", slipped
            return self._free_step(t)
        self._hold(eq)

    def _hold(self, eq: Equilibrium) -> None:
        """Accept a held equilibrium: while the contact sticks the box moves with the cap's contact point."""
        p = self.pinch
        if p.mu > 0:
            arm = -p.radius * p.normal  # tip node to contact point
            turn = np.array([-arm[1], arm[0]])  # its rate per unit rotation of the tip
            self.box_shift += float(p.along @ (eq.tip() - self.eq.tip()) + (p.along @ turn) * (eq.tip_angle - self.eq.tip_angle))
        self.eq = self.last_held = eq
        self._check_geometry(eq)

    def _guess(self):
        return None if self.eq is None else self.eq.sol

    def _gap(self, eq: Equilibrium) -> float:
        """How far the tip node is outside its position on the face [m] (negative: past the face's plane)."""
        return float(self.pinch.normal @ eq.tip()) - self.pinch.offset

    def contact_on_face(self, eq: Equilibrium) -> float:
        """Where the contact point lies on the face, along `along` from the box's centre line [m]."""
        p = self.pinch
        return float(p.along @ (eq.tip() - p.radius * p.normal - p.centre)) - self.box_shift

    def _check_geometry(self, eq: Equilibrium) -> None:
        """ModelRangeError unless the finger touches the box only with its tip's cap on the face."""
        p = self.pinch
        tangent = np.array([math.cos(eq.tip_angle), math.sin(eq.tip_angle)])
        if tangent @ p.normal > 1e-9:
            raise ModelRangeError("the finger meets the box's face with its side, not its tip: outside the pinch reference")
        if abs(self.contact_on_face(eq)) > p.half_along:
            raise ModelRangeError("the tip's contact leaves the box's face (beyond its edge): outside the pinch reference")
        q = eq.nodes()[:-1] - (p.centre + self.box_shift * p.along)
        distance, _, _ = physics.box_signed_distance(q @ p.along, q @ p.normal, p.half_along, p.half_normal)
        if np.min(distance) < p.radius * (1 - 1e-6):
            raise ModelRangeError("the finger's body meets the box, not only its tip: outside the pinch reference")
        self._check_fingers_apart(eq)

    def _check_fingers_apart(self, eq: Equilibrium) -> None:
        if self._fingers_meet(eq):
            raise ModelRangeError("the two fingers touch each other, which the pinch reference does not model")

    def _fingers_meet(self, eq: Equilibrium) -> bool:
        """True where finger 0 reaches its mirror image (its surface, r from the centreline, on the mirror plane)."""
        return bool(np.max(eq.nodes() @ self.pinch.mirror) - self.pinch.mirror_offset > -self.pinch.radius)


def _slips(p: Pinch, eq: Equilibrium) -> bool:
    return _stick_margin(p, eq) < -STICK * max(abs(eq.tangential_force), 1e-300)


def _stick_margin(p: Pinch, eq: Equilibrium) -> float:
    """mu N - |T| [N]: negative once the friction cannot carry the tangential load."""
    return p.mu * eq.normal_force - abs(eq.tangential_force)


def _root(f, a: float, b: float) -> float:
    """Where f changes sign in [a, b] (f(a) of one sign, f(b) of the other)."""
    return float(brentq(f, a, b, xtol=1e-12 * max(abs(b), 1.0), rtol=1e-12))


def load_times(pinch: Pinch, n_path: int = N_PATH) -> np.ndarray:
    """The load path's times [s]: n_path steps to the duration, the actuator's knots and the
    support's removal and release."""
    end = pinch.scenario.simulation.duration
    body = pinch.body
    extra = [] if body.support_removed_at is None else [body.support_removed_at,
                                                        body.support_removed_at + body.support_release_time]
    times = np.union1d(np.linspace(0.0, end, n_path + 1), [t for t in physics.schedule_knots(pinch.local) + extra if t < end])
    return times


def follow(pinch: Pinch, tol: float = TOL, n_path: int = N_PATH) -> Path:
    """The pinch along its load path, to the end of the simulation."""
    path = Path(pinch, tol)
    for t in load_times(pinch, n_path):
        path.step(float(t))
    return path


# ----------------------------------------------------------------------------- the holding limit


def max_net_weight(pinch: Pinch, start: Equilibrium, tol: float = TOL) -> float:
    """The largest net weight [N] the fingers hold at the final actuation (where 2 mu N = W along
    the path of growing W), from the squeeze at that actuation; 0 where they do not touch the box."""
    t = pinch.scenario.simulation.duration
    sign = 1.0 if pinch.net_weight >= 0 else -1.0
    last = [solve(pinch, t, True, start.sol, tol, weight=0.0)]
    if last[0].normal_force <= 0 or pinch.mu == 0:
        return 0.0

    def margin(w: float) -> float:
        last[0] = solve(pinch, t, True, last[0].sol, tol, weight=sign * w)
        return _stick_margin(pinch, last[0])

    return _bracketed_root(margin, 2 * pinch.mu * last[0].normal_force, 1.25, held_above=False)


def min_actuation(pinch: Pinch, start: Equilibrium, tol: float = TOL) -> float | None:
    """The smallest supply pressure [Pa] (a constant_moment actuator: moment [N*m]) held constant that
    holds the body's net weight at the end, where 2 mu N = W; None where no pressure in the
    actuator model's range holds it."""
    t = pinch.scenario.simulation.duration
    act = pinch.local.actuator
    key = "moment" if act.model == "constant_moment" else "pressure"
    final = getattr(act, key)[1][-1]
    final = final if final > 0 else (1e3 if key == "pressure" else 1e-3)  # a scale to search from
    last = [start]

    def margin(value: float) -> float:
        local = replace(pinch.local, actuator=replace(act, **{key: ((0.0,), (value,))}))
        last[0] = solve(pinch, t, True, last[0].sol, tol, local=local, weight=pinch.net_weight)
        return _stick_margin(pinch, last[0])

    try:
        return _bracketed_root(margin, final, 1.1, held_above=True)
    except (ModelRangeError, ValueError):  # past the flexor's range, or solve_bvp lost the branch
        return None


def _bracketed_root(f, x: float, grow: float, held_above: bool, most: int = 200) -> float:
    """The root of f, positive on the held side (above the root when `held_above`: an actuation;
    below it: a weight), searched from x > 0 in steps of a factor `grow` until f changes sign, then
    brentq; 0 where the held side reaches down to 0."""
    inside, start = f(x) > 0, x
    up = inside != held_above
    for _ in range(most):
        nxt = x * grow if up else x / grow
        if (f(nxt) > 0) != inside:
            return _root(f, *sorted((x, nxt)))
        x = nxt
        if not up and x < 1e-4 * start:  # still on the same side this near 0
            return 0.0
    raise ModelRangeError("no holding limit found within the search")


# ----------------------------------------------------------------------------- the reference


def static(scenario: Scenario) -> dict:
    """The pinch reference as a dict (`trhbench.reference.static` for scenarios with [[fingers]] or
    [[bodies]]): per finger its forces and shape, the box's drop, the holding limit and the error
    estimate; or a `problem` (not a symmetric pinch, or outside the model)."""
    try:
        pinch = symmetric_pinch(scenario)
    except NoReference as exc:
        return {"problem": f"{exc}; {CROSS_ENGINE}"}
    try:
        coarse, fine = outcome(pinch, TOL), outcome(pinch, TOL / 100)
    except (ModelRangeError, ValueError) as exc:  # ValueError: brentq without a sign change (an event lost)
        return {"problem": f"pinch reference: {exc}"}
    if coarse["state"] != fine["state"]:
        return {"problem": "pinch reference: the grasp is at its holding limit to within the solver's tolerance "
                           f"({coarse['state']} at tol {TOL:g}, {fine['state']} at {TOL / 100:g})"}
    return _reference(pinch, coarse, fine)


def outcome(pinch: Pinch, tol: float = TOL, n_path: int = N_PATH) -> dict:
    """The pinch's figures at solve_bvp tolerance `tol`: state, forces per finger [N], tip angle
    [deg], the box's drop [m] since the weight came on, event times [s] and the holding limit."""
    path = follow(pinch, tol, n_path)
    held = path.state == "held"
    eq = path.eq
    limit_from = path.last_held or eq
    key = "min_moment_nm" if pinch.local.actuator.model == "constant_moment" else "min_pressure_pa"
    return {"state": path.state, "path": path, "tip_angle_deg": math.degrees(eq.tip_angle),
            "normal_force_n": eq.normal_force if held else 0.0,
            "tangential_force_n": eq.tangential_force if held else 0.0,
            "drop_m": path.box_shift - (path.box_shift if path.shift_at_onset is None else path.shift_at_onset)
            if held else None,
            "squeeze_normal_force_n": None if path.squeeze is None else path.squeeze.normal_force,
            "landed_at_s": path.landed_at, "dropped_at_s": path.dropped_at, "let_go_at_s": path.let_go_at,
            "fingers_meet_at_s": path.closed_at,
            "max_net_weight_n": max_net_weight(pinch, limit_from, tol), key: min_actuation(pinch, limit_from, tol)}


ESTIMATED = ("tip_angle_deg", "normal_force_n", "tangential_force_n", "drop_m", "squeeze_normal_force_n",
             "landed_at_s", "dropped_at_s", "max_net_weight_n", "min_pressure_pa", "min_moment_nm")


def _reference(pinch: Pinch, out: dict, fine: dict) -> dict:
    """The reference dict: the top-level fields every reference has (per finger: its tip angle and
    the box's force on it), the pinch's own under `pinch`, and the error estimate."""
    error = {k: abs(out[k] - fine[k]) for k in ESTIMATED if isinstance(out.get(k), float) and isinstance(fine.get(k), float)}
    error["how"] = (f"difference from the same load path and limits at solve_bvp tolerance {TOL / 100:g} (the "
                    f"reference uses {TOL:g}); events and limits by brentq to 1e-12")
    n, t = out["normal_force_n"], out["tangential_force_n"]
    figures = {k: out[k] for k in ESTIMATED + ("state", "let_go_at_s", "fingers_meet_at_s") if k in out}
    figures.update(held=out["state"] == "held", net_weight_n=pinch.net_weight, friction=pinch.mu,
                   fingers=_fingers(pinch, out["path"]), box_displacement_m=_box_displacement(pinch, out["path"]))
    return {"model": MODEL, "tip_angle_deg": out["tip_angle_deg"], "contact_force_n": math.hypot(n, t),
            "contact_normal_force_n": n, "contact_tangential_force_n": t, "contact": _describe(pinch, out),
            "error": error, "pinch": figures}


def _world(pinch: Pinch, uv) -> np.ndarray:
    """Points (u, v) of finger 0's frame, shape (n, 2), in the world, shape (n, 3) [m]."""
    uv = np.atleast_2d(uv)
    return pinch.scenario.fingers[0].to_world(np.column_stack([uv[:, 0], 0 * uv[:, 0], -uv[:, 1]]))


def world_direction(pinch: Pinch, uv) -> np.ndarray:
    """A direction (u, v) of finger 0's frame in the world, shape (3,)."""
    return pinch.scenario.fingers[0].frame @ np.array([uv[0], 0.0, -uv[1]])


def _mirrored(pinch: Pinch, points) -> np.ndarray:
    """World points of finger 0 mirrored onto finger 1's side."""
    f0, f1 = pinch.scenario.fingers
    m = np.subtract(f1.base, f0.base) / np.linalg.norm(np.subtract(f1.base, f0.base))
    mid = (np.asarray(f0.base) + np.asarray(f1.base)) / 2
    return points - 2 * np.outer((points - mid) @ m, m)


def _fingers(pinch: Pinch, path: Path) -> list[dict]:
    """Each finger's final forces [N], tip angle [deg], contact point and centreline (world) [m]."""
    eq, held = path.eq, path.state == "held"
    shape = _world(pinch, eq.nodes(101))
    contact = _world(pinch, eq.tip() - pinch.radius * pinch.normal)[0] if held else None
    out = []
    for points, point in ((shape, contact), (_mirrored(pinch, shape), None if contact is None else _mirrored(pinch, contact[None])[0])):
        out.append({"normal_force_n": eq.normal_force if held else 0.0,
                    "tangential_force_n": eq.tangential_force if held else 0.0,
                    "tip_angle_deg": math.degrees(eq.tip_angle),
                    "contact_point_m": None if point is None else point.tolist(),
                    "shape": {"x_m": points[:, 0].tolist(), "y_m": points[:, 1].tolist(), "z_m": points[:, 2].tolist()}})
    return out


@dataclass(frozen=True)
class Snapshot:
    """The pinch at a path's current load, world frame: per finger its centreline `shapes` (n, 3) [m],
    tip angle [rad] and the force of the finger on the box split into its `normal` and `tangential`
    parts (3,) [N]; the box's centre [m], or None once dropped (the reference does not follow it)."""

    shapes: tuple
    tip_angle_rad: float
    normal: tuple
    tangential: tuple
    box_centre: np.ndarray | None


def snapshot(path: Path, points: int = 41) -> Snapshot:
    """Where `path` stands now (after its last `step`), as a quasi-static engine reports it."""
    pinch, eq = path.pinch, path.eq
    held = path.state == "held"
    shape = _world(pinch, eq.nodes(points))
    normal = -eq.normal_force * world_direction(pinch, pinch.normal) if held else np.zeros(3)  # the face faces the finger
    tangential = -eq.tangential_force * world_direction(pinch, pinch.along) if held else np.zeros(3)
    mirror = lambda v: _mirrored(pinch, v[None])[0] - _mirrored(pinch, np.zeros((1, 3)))[0]
    shift = _box_displacement(pinch, path)
    centre = None if shift is None else np.asarray(pinch.body.position, float) + shift
    plain = lambda v: v + 0.0  # no -0.0 in a record
    return Snapshot((shape, _mirrored(pinch, shape)), eq.tip_angle, (plain(normal), plain(mirror(normal))),
                    (plain(tangential), plain(mirror(tangential))), centre)


def _box_displacement(pinch: Pinch, path: Path) -> list | None:
    """The box centre's displacement from t = 0, world [m] (None once dropped)."""
    if path.state != "held" and path.dropped_at is not None:
        return None
    along = _world(pinch, pinch.along)[0] - np.asarray(pinch.scenario.fingers[0].base)
    return (path.box_shift * along + 0.0).tolist()  # + 0.0: no -0.0 in the record


def _describe(pinch: Pinch, out: dict) -> str:
    mu = f"mu = {pinch.mu:g}"
    if out["state"] == "held":
        return (f"box held between the two fingertips ({mu}): per finger N = {out['normal_force_n']:.4g} N, "
                f"T = {out['tangential_force_n']:.4g} N (half the net weight {pinch.net_weight:.4g} N)")
    if out["state"] == "dropped":
        why = "before the fingers reached it" if out["landed_at_s"] is None or out["dropped_at_s"] <= out["landed_at_s"] \
            else "2 mu N fell below the net weight"
        closed = "" if out["fingers_meet_at_s"] is None else \
            f"; the fingers meet at t = {out['fingers_meet_at_s']:.4g} s, where the reference stops following them"
        return f"box dropped at t = {out['dropped_at_s']:.6g} s ({why}; {mu}){closed}"
    return "the fingers have not reached the box (it is weightless on its support or in the fluid)"
