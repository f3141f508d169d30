"""Convergence and speed of the pymunk chain backend; writes docs/backends/pymunk.md.

    .venv/bin/python benchmarks/pymunk_convergence.py
    .venv/bin/python benchmarks/pymunk_convergence.py --adapter   # only the adapter against the bare step

Measures, on this machine, in one run: tip-angle and tip-position error against the elastica
reference versus the number of links (settled constant moment with gravity, so that only the
discretisation is measured) and versus the time step (fold inflation), with the observed orders;
the shipped scenarios at the default and quick settings; steps/s and real-time factor (setup
apart); the adapter's step against the bare pymunk step on the same model; and what pymunk's own
DampedRotarySpring damping gives instead of the joint-space Kelvin–Voigt solve.
"""
from __future__ import annotations

import math
import os
import platform
import sys
import time
import tomllib
from pathlib import Path


from trhbench import spec
from trhbench.backends import registry
from trhbench.reference import model

import common
from common import errors, fmt, order, write_doc

NAME = "pymunk"
DOC = Path(__file__).resolve().parent.parent / "docs" / "backends" / "pymunk.md"
SETTLED = """
id = "settled_moment-v1"
[finger]
damping_ratio = 1.0
[actuator]
model = "constant_moment"
moment = "12 mN*m"
[simulation]
duration = "1.5 s"
output_interval = "0.05 s"
"""


DESIGN = """
## How the backend models the finger

**Frame.** pymunk's (X, Y) is the world (x, z): pymunk Y = world +z. The finger curls toward −z,
i.e. clockwise in pymunk, so the tip angle (positive toward −z) is minus the last link's angle and
the actuator couple is applied as a negative pymunk torque.

**Units.** Chipmunk's tolerances are absolute numbers in its own units (collision slop, error
bias "fraction of error left after one time unit"). The backend works in scaled units — by default
mm, g, ms, so forces come out in newtons — and sets every tolerance from a physical setting: the
pivots' error bias from `correction_time` [s], the contact solve's allowed overlap and push-out
from `collision_slop` [m] and `correction_time`. `tests/backends/test_pymunk.py` runs a contact case with
friction in (mm, g, ms) and in SI and requires the same tip angle (1e-6) and contact force (1e-5).

**Chain (staggered, second order).** n joints at s_j = (j − ½) l, l = L/n, each a
`DampedRotarySpring` of stiffness EI/l covering the arc [s_j − l/2, s_j + l/2], each with a
`PivotJoint`. The half link [0, l/2] belongs to the static clamp (every pymunk constraint needs one
dynamic body; the clamp is the space's static body), then n − 1 full links and a half link at the
tip, all capsules (`Segment` of radius h/2) in one shape-filter group. A uniform internal moment M
bends every joint by M l/EI, so the tip angle M L/EI is exact for any n and the joints lie on the
arc; gravity and contact converge at second order (table above). Link mass μ·length and rotary
inertia of the length × h rectangle.

**Actuator.** M = `Actuation(scenario).moment(t, θ)` with the chain's own tip angle every step. A
torque M on every joint telescopes to one couple on the tip link (the clamp takes the reaction), so
that is what is applied: one attribute per step.

**Kelvin–Voigt damping, added mass and contact: one implicit solve in joint space.**
Chipmunk's damper is the wrong tool here (last table): it applies the spring impulse and then
multiplies the relative spin by exp(−c dt (1/I_a + 1/I_b)), with rotary inertia only. For the
finger's short links c dt / I is 10–50, the factor is ~0, the spring impulse is cancelled and the
joints stop creeping (tip angle stuck far from equilibrium, and no better at dt = 20 µs). So the
springs carry no damping in pymunk; after each `space.step` the joint rates q̇ solve

    (M_s(q) + M_a(q) + dt D) q̇ = Jᵀ W_s u + M_a q̇_prev + Gᵀ λ

with u the links' velocities from pymunk (structural mass), J the chain Jacobian, D = diag(c/l),
M_a the strip's added mass (normal translation m_a·length and rotation m_a·length³/12 per link, none
tangentially), G, λ the contact rows and impulses. The new link velocities J q̇ go back to pymunk
(batch API), whose next step integrates positions with them. Implicit Euler on the damping keeps
the creep rate M/c of the overdamped joint modes at any dt, so dt is set by accuracy (the first
mode's 0.2 s period), not by the 10⁴ rad/s joint modes: for one joint-space mode of frequency ω the
scheme is stable iff ω² (dt² − 2 dt c/EI) ≤ 4, i.e. for any dt ≤ 2 c/EI (26 ms on the default
finger); a larger dt is refused in `build()` with the limit. The damping ratio of the first mode
comes out as the spec's (test: log decrement and period against ζ = 0.2 and ω₁ = 1.875² √(EI/μL⁴)).
The added-mass term is exact for any mass ratio (sea water adds 2× the finger's mass); a test checks
that water stretches time by √((μ + m_a)/μ).

**Pivots.** The joint-space velocities have no pivot-separating part, so they also cancel pymunk's
own drift correction; position integration opens the pivots by O(dt) per step (0.23 mm summed over
20 links at dt = 1 ms, stretching the chain by 0.2 % of L, measured). Each step therefore shifts the
links (positions only, angles kept) so that every pivot closes exactly; the tip position then
converges at second order with the number of links (first table).

**Contact.** pymunk does the collision detection (capsule links against each box's x–z rectangle,
static `Poly`) and reports contact points, normals and depths in `pre_solve`, where the arbiter is
told not to process the collision. The impulses are solved in the same joint-space system by
projected Gauss–Seidel (Signorini: finger velocity away from the box ≥ a push-out of the overlap
beyond the slop; Coulomb cone |λ_t| ≤ μ λ_n with the obstacle's friction). Letting pymunk solve the
contact and then damping the velocities afterwards re-opened the approach velocity every step
(chatter, the tip sliding off the cube); doing the joint-space step inside the step instead let
contact impulses spin the light tip link undamped (the finger folded over the cube). The reported
contact force is the impulse of the finger on the boxes over the last `advance()` divided by its
duration. Obstacles outside the finger's width are ignored (noted).

**Friction on a knife edge.** Bending the propped finger turns its bottom face over a box edge, so
the face slides toward the clamp and the friction on the finger, mu N along +x at h/2 under the
centreline, is a couple h mu N / 2 against the actuator's: small deflection gives
N = 3M / (2a) / (1 + 3 mu h / (4a)), 1.4 % under 3M/(2a) for h = 5 mm, a = 78 mm, mu = 0.3, 4.7 % for
h = 10 mm, a = 48 mm. The chain matches it within 0.1–0.6 % (mu 0.3 and 1, h 2–10 mm, 8–40 links,
`test_knife_edge_prop_carries_the_reaction_less_the_friction_couple`), with |F_x| / |F_z| at mu plus
the edge normal's tilt; frictionless it is within 0.1 % of 3M/(2a). No case measured here (box 1–3 mm
wide at 74.5–78.5 mm, moments 0.4–5 mN*m, ramps 0.05–0.3 s, damping ratio 0.2 and 1) read a force
above 3M/(2a): a reading 9 % high was not reproduced.

**Fluid.** Weight minus buoyancy is the space gravity in air (exact: uniform links) and per-link
forces in a dense medium (the links' structural mass then must not carry the added mass). Drag is
the quadratic normal drag of `model.drag_per_length` on each link's local normal velocity
v·n + ω ξ, 3-point Gauss along the link, as a force and torque. In air (`fluid_loads_matter`
false) drag and added mass are left out with a note.

**Observation.** Centreline: the clamp, the n joints and the tip; tip angle = −(last link's
angle), exact; curvature = joint angle / l at each joint (the chain's own); contact force as above.

**Per-step work.** One `space.step`, one batch read and one batch write of the links' state (velocities
and the pivot-closing positions; the write records are numpy arrays the batch buffers export, filled
in place), the actuator moment, and two compiled calls when numba is installed (it comes with
pyelastica; else the same equations in numpy): the read with the pivot closure, and the joint-space
solve — lower triangle of the mass matrix in O(n^2) from suffix sums of the links' moments, an
in-place Cholesky, the free rates and the contact responses from one triangular solve, projected
Gauss–Seidel on the contact rows. In water a third compiled call writes the weight, drag, added-mass
rates and actuator couple into the load records. The adapter's steps/s stay a fraction of the bare
`space.step` (table above): the joint-space solve is where the damping, added mass and contact live
— physics Chipmunk's damped springs could not do — and it, with the batch read and write around it,
costs 1–3 Chipmunk steps (the table's last column); 0.8 of a bare step would leave it a quarter of
one. Against the adapter before it was compiled (numpy solve, per-step buffer copies, contact path
and fluid loads in numpy), measured side by side in one run (load 7, n = 20 unless said): 2.0x on
fold_inflation (3.98x at n = 10, 2.1x at 40), 5.1x on grasp_cube, 3.7x on underwater_drag, tip angles
of the seven shipped scenarios unchanged to 5e-15 rad and contact forces to 1.5e-14 relative. The compiled calls are cached on disk (numba `cache=True`): the first build after the file changes
compiles them, 8–17 s of setup at load 7, every later one loads them (0.05 s).
"""


def session(sc, settings, cls=None):
    return common.session(NAME, sc, settings, cls)


def simulate(sc, settings, until=None, cls=None):
    return common.simulate(NAME, sc, settings, until, cls)


def space_convergence(lines):
    sc = spec.from_dict(tomllib.loads(SETTLED))
    ref = model.equilibrium(sc, sc.simulation.duration)
    ns, tips, poss = [5, 10, 20, 40, 80], [], []
    lines += ["## Convergence in the number of links", "",
              f"Settled constant moment 12 mN·m with gravity (damping ratio 1, 1.5 s, dt = 1 ms): "
              f"reference tip angle {math.degrees(ref.tip_angle):.3f}° (elastica).", "",
              "| n_links | tip angle [°] | tip-angle error [%] | tip-position error [% L] | order (angle) | order (position) |",
              "|---|---|---|---|---|---|"]
    for n in ns:
        _, obs, _, _ = simulate(sc, {"n_links": n, "dt": 1e-3})
        tip, pos, _ = errors(sc, obs, ref)
        tips.append(tip)
        poss.append(pos)
    o_t, o_p = order(ns, tips), order(ns, poss)
    for i, n in enumerate(ns):
        lines.append(f"| {n} | {math.degrees(ref.tip_angle) * (1 + tips[i] / 100):.4f} | {fmt(tips[i])} | "
                     f"{fmt(poss[i])} | {fmt(o_t[i - 1]) if i else ''} | {fmt(o_p[i - 1]) if i else ''} |")
    lines.append("")


def time_convergence(lines):
    sc = spec.load(spec.resolve("fold_inflation"))
    ref = model.equilibrium(sc, sc.simulation.duration)
    dts = [8e-3, 4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4]
    mid, final = [], []
    for dt in dts:
        with session(sc, {"n_links": 20, "dt": dt}) as run:
            mid.append(run.step_to(0.5)["tip_angle_rad"])
            run.step_to(sc.simulation.duration, observe=False)
            final.append(errors(sc, run.backend.observe(), ref)[0])
    self_err = [abs(m - mid[-1]) for m in mid[:-1]]
    o = order(dts[:-1], self_err)
    lines += ["## Convergence in the time step", "",
              "fold_inflation, 20 links. Mid-transient tip angle at t = 0.5 s against the finest step "
              f"(dt = {dts[-1] * 1e3:g} ms), and the final tip-angle error against the elastica.", "",
              "| dt [ms] | θ(0.5 s) [°] | \\|θ − θ_finest\\| at 0.5 s [°] | order | final tip-angle error [%] |",
              "|---|---|---|---|---|"]
    for i, dt in enumerate(dts):
        e = fmt(math.degrees(self_err[i])) if i < len(self_err) else "(reference)"
        lines.append(f"| {dt * 1e3:g} | {math.degrees(mid[i]):.3f} | {e} | "
                     f"{fmt(o[i - 1]) if 0 < i < len(self_err) else ''} | {fmt(final[i])} |")
    lines.append("")


def accuracy_speed(lines):
    sc = spec.load(spec.resolve("fold_inflation"))
    ref = model.equilibrium(sc, sc.simulation.duration)
    lines += ["## fold_inflation: accuracy against speed", "",
              "| n_links | dt [ms] | tip-angle error [%] | tip-position error [% L] | steps/s | real-time factor |",
              "|---|---|---|---|---|---|"]
    for n, dt in [(5, 5e-3), (10, 5e-3), (10, 2e-3), (20, 2e-3), (20, 1e-3), (40, 1e-3)]:
        b, obs, _, wall = simulate(sc, {"n_links": n, "dt": dt})
        tip, pos, _ = errors(sc, obs, ref)
        lines.append(f"| {n} | {dt * 1e3:g} | {fmt(tip)} | {fmt(pos)} | {b.steps / wall:.0f} | "
                     f"{sc.simulation.duration / wall:.1f} |")
    lines.append("")


def scenarios(lines):
    cls = registry.load_class(NAME)
    lines += ["## Shipped scenarios", "",
              "| scenario | settings | tip angle [°] (ref) | tip-angle error [%] | tip-position error [% L] | "
              "contact-force error [%] | setup [s] | steps/s | real-time factor |",
              "|---|---|---|---|---|---|---|---|---|"]
    for name in ("fold_inflation", "grasp_cube", "underwater_drag"):
        sc = spec.load(spec.resolve(name))
        ref = model.equilibrium(sc, sc.simulation.duration)
        for label, settings in (("default", {}), ("quick", dict(cls.quick_settings))):
            b, obs, setup, wall = simulate(sc, settings)
            tip, pos, force = errors(sc, obs, ref)
            lines.append(f"| {name} | {label} | {math.degrees(obs.tip_angle_rad):.3f} "
                         f"({math.degrees(ref.tip_angle):.3f}) | {fmt(tip)} | {fmt(pos)} | {fmt(force)} | "
                         f"{setup:.3f} | {b.steps / wall:.0f} | {sc.simulation.duration / wall:.1f} |")
    lines.append("")


def _timed_chain():
    """PymunkChain with perf_counter totals [s] of trhbench's physics around each Chipmunk step: the
    joint-space solve (damping, added mass, contact, with the state read and written back) and the
    fluid loads."""
    from trhbench.backends.pymunk import PymunkChain

    class Timed(PymunkChain):
        def build(self):
            super().build()
            self.physics_s = 0.0

        def _correct_velocities(self):
            t0 = time.perf_counter()
            super()._correct_velocities()
            self.physics_s += time.perf_counter() - t0

        def _apply_loads(self, moment):
            t0 = time.perf_counter()
            super()._apply_loads(moment)
            self.physics_s += time.perf_counter() - t0

    return Timed


def adapter_row(name, n, steps=400, blocks=7):
    """Steps/s of advance() and of space.step() alone on the same model, best of `blocks` interleaved
    blocks, and the adapter step's parts [us] in the fastest of `blocks` blocks of a second, timed run
    (`_timed_chain`).

    The bare loop steps a second copy of the space, set to the adapter's moving state before each
    block (Chipmunk's broadphase work depends on it), at dt = 10 us: without the joint-space solve
    the undamped springs are unstable at the adapter's dt, and a step's cost does not depend on dt.
    """
    sc = spec.load(spec.resolve(name))
    with session(sc, {"n_links": n}) as run, session(sc, {"n_links": n}) as copy:
        b, space, dt_bare = run.backend, copy.backend.space, 1e-5 / run.backend.u.T
        run.step_to(0.4, observe=False)  # a bent, moving state
        adapter, bare = [], []
        for _ in range(blocks):
            wall = run.trace.wall_s
            run.step_to(run.t + steps * b.dt_s, observe=False)
            adapter.append(steps / (run.trace.wall_s - wall))
            for src, dst in zip(b.bodies, copy.backend.bodies):
                dst.position, dst.angle, dst.velocity, dst.angular_velocity = (
                    src.position, src.angle, src.velocity, src.angular_velocity)
            t0 = time.perf_counter()
            for _ in range(steps):
                space.step(dt_bare)
            bare.append(steps / (time.perf_counter() - t0))
    with session(sc, {"n_links": n}, _timed_chain()) as run:
        run.step_to(0.4, observe=False)
        b, tr, best = run.backend, run.trace, None
        for _ in range(blocks):
            w0, e0, p0 = tr.wall_s, tr.engine_s, b.physics_s
            run.step_to(run.t + steps * b.dt_s, observe=False)
            parts = [(tr.wall_s - w0) * 1e6 / steps, (tr.engine_s - e0) * 1e6 / steps, (b.physics_s - p0) * 1e6 / steps]
            best = parts if best is None or parts[0] < best[0] else best
    wall_us, step_us, physics_us = best
    return name, n, max(adapter), max(bare), step_us, physics_us, wall_us - step_us - physics_us


def adapter_vs_bare(lines):
    """The adapter against the bare pymunk step, with the adapter step's parts."""
    rows = [adapter_row("fold_inflation", n) for n in (10, 20, 40)]
    rows += [adapter_row(name, 20) for name in ("grasp_cube", "underwater_drag")]
    lines += [ADAPTER_HEADING, "",
              "Same space (links, pivots, springs), best of 7 interleaved blocks of 400 steps in one run; the adapter "
              "runs from t = 0.4 s. The bare loop is `space.step` alone (on a copy set to the adapter's moving state "
              "before each block, at dt = 10 µs since the undamped "
              "springs are unstable at the adapter's dt without the joint-space solve; the cost of a step does not "
              "depend on dt): no actuator, no Kelvin–Voigt/added-mass/contact solve — not the physics, only the "
              "engine's cost per step. The parts of the adapter's step [µs] come from a second run with trhbench's "
              "physics timed (the fastest of 7 blocks): Chipmunk's step (with the contact-collecting callback), "
              "the joint-space solve with the state read and written back through `pymunk.batch` and the fluid "
              "loads, and the rest (actuator moment, the loop).", "",
              "| scenario | n_links | adapter steps/s | bare space.step steps/s | adapter / bare | Chipmunk step [µs] "
              "| trhbench physics [µs] | rest [µs] | physics / Chipmunk step |", "|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {name} | {n} | {a:.0f} | {s:.0f} | {a / s:.2f} | {st:.1f} | {ph:.1f} | {r:.1f} | {ph / st:.2f} |"
              for name, n, a, s, st, ph, r in rows]
    lines.append("")


ADAPTER_HEADING = "## Adapter against the bare pymunk step"


def rewrite_adapter_section() -> None:
    """Replace the adapter section of the existing doc (up to the next heading) with new measurements."""
    lines = []
    adapter_vs_bare(lines)
    text = DOC.read_text(encoding="utf-8")
    start = text.index(ADAPTER_HEADING)
    end = text.index("\n## ", start)
    stamp = (f"Re-measured alone ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, 1-min load "
             f"{os.getloadavg()[0]:.1f}): `.venv/bin/python benchmarks/pymunk_convergence.py --adapter`.")
    DOC.write_text(text[:start] + "\n".join(lines).rstrip() + "\n\n" + stamp + "\n" + text[end:], encoding="utf-8")


def native_damping(lines):
    """pymunk's own DampedRotarySpring damping c/l instead of the joint-space solve."""
    from trhbench.backends.pymunk import PymunkChain

    class NativeDamping(PymunkChain):
        def build(self):
            super().build()
            c = self.scenario.finger.bending_viscosity / self.link / (self.u.torque * self.u.T)
            for con in self.space.constraints:
                if isinstance(con, self._pm.DampedRotarySpring):
                    con.damping = c

        def _correct_velocities(self):
            self._read_state()  # the actuator still sees the tip angle

    sc = spec.from_dict(tomllib.loads(SETTLED.replace("1.5 s", "1.0 s").replace("damping_ratio = 1.0",
                                                                                 "damping_ratio = 0.2")))
    ref = model.equilibrium(sc, sc.simulation.duration)
    lines += ["## pymunk's own damper instead of the joint-space solve", "",
              "Settled constant moment with gravity at the default damping ratio 0.2, 20 links, 1 s. "
              "Chipmunk applies each spring's impulse and then scales the relative spin by exp(−c dt (1/I_a + 1/I_b)) "
              "with the two links' rotary inertia only; for short links that factor is ~0 (c dt / I of 10–50), "
              "so the spring's impulse is cancelled every step and the joints cannot creep.", "",
              "| damping | dt [ms] | tip angle at 1 s [°] | error against the elastica [%] |", "|---|---|---|---|"]
    for label, cls, dt in (("joint-space Kelvin–Voigt (this backend)", None, 1e-3),
                           ("DampedRotarySpring damping c/l", NativeDamping, 1e-4),
                           ("DampedRotarySpring damping c/l", NativeDamping, 2e-5)):
        try:
            _, obs, _, _ = simulate(sc, {"n_links": 20, "dt": dt}, cls=cls)
            tip = errors(sc, obs, ref)[0]
            lines.append(f"| {label} | {dt * 1e3:g} | {math.degrees(obs.tip_angle_rad):.3f} | {fmt(tip)} |")
        except Exception as exc:  # a blow-up is a result here
            lines.append(f"| {label} | {dt * 1e3:g} | failed: {exc} | — |")
    lines += ["", f"Reference tip angle {math.degrees(ref.tip_angle):.3f}°.", ""]


def header():
    import pymunk

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    cls = registry.load_class(NAME)
    defaults = {k: f.default for k, f in cls.settings_schema.items()}
    return ["# pymunk backend (`pymunk`, class `PymunkChain`)", "",
            "Generated by `.venv/bin/python benchmarks/pymunk_convergence.py` — do not edit by hand; the "
            "design notes are in the second half of this page, after the measurements.", "",
            f"Machine: {platform.machine()}, {os.cpu_count()} cores shared with other jobs (1-min load "
            f"{load:.1f} at the start), Python {platform.python_version()}, pymunk {pymunk.version} "
            f"(Chipmunk {pymunk.chipmunk_version}). Timings are noisy on a shared machine: compare ratios "
            "within one run.", "",
            f"Defaults: {defaults}; quick: {cls.quick_settings}.", ""]


def main():
    if sys.argv[1:] == ["--adapter"]:
        rewrite_adapter_section()
        return
    lines = header()
    for section in (space_convergence, time_convergence, accuracy_speed, scenarios, adapter_vs_bare, native_damping):
        t0 = time.perf_counter()
        section(lines)
        print(f"{section.__name__}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    write_doc(DOC, "\n".join(lines) + "\n" + DESIGN)
    print(f"wrote {DOC}", file=sys.stderr)


if __name__ == "__main__":
    main()
