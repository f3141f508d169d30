"""Convergence and speed of the PyElastica rod backend; writes docs/backends/pyelastica.md.

    .venv/bin/python benchmarks/pyelastica_convergence.py
    .venv/bin/python benchmarks/pyelastica_convergence.py adapter [--before REV]  # one section, printed

Measures, on this machine, in one run: tip-angle and tip-position error against the elastica
reference versus the number of elements (settled constant moment with gravity) and versus the time
step (fold inflation), with the observed orders; the largest stable step; the shipped scenarios at
the default and quick settings; steps/s and real-time factor (setup apart); and the adapter's step
against PyElastica's bare step on the same rod.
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

NAME = "pyelastica"
DOC = Path(__file__).resolve().parent.parent / "docs" / "backends" / "pyelastica.md"
SETTLED = """
id = "settled_moment-v1"
[finger]
damping_ratio = 1.0
[actuator]
model = "constant_moment"
moment = "12 mN*m"
[simulation]
duration = "1.0 s"
output_interval = "0.05 s"
"""
DESIGN = """
## How the backend models the finger

**Frame.** The rod lies along +x (director d3) with d1 = +z (the thickness direction, the strip's
face normal) and d2 = d3 × d1 = −y. Bending in the x–z plane is about d2; the finger's curl toward
−z is a negative rotation about d2 (κ₂ < 0, local torque component −M).

**Section.** `CosseratRod.straight_rod` assumes a circular section: A = πr², I = πr⁴/4, shear
factor 27/28, mass ρπr² dl (checked in pyelastica 1.0.0's `rod/factory_function.py`). The backend
overwrites the rod's arrays for the b × h strip: bend matrix diag(E h b³/12, E b h³/12, G β b h³)
(so EI about d2 is `finger.bending_stiffness`, tested), shear matrix diag(5/6 G A, 5/6 G A, E A),
nodal mass μ·dl (half at the ends), rotary inertia ρ dl diag(h b³, b h³, h b³ + b h³)/12, volume
A dl, and `radius` = h/2 as the contact radius. G = E / (2 (1 + ν)) from the spec; β from Roark's
rectangle formula.

**Clamp (staggered, second order).** The rod starts half an element behind the clamp: element 0
spans [−dl/2, dl/2] and is held by `OneEndFixedBC` (node 0 and its director), dl = L / (n − ½). The
first bending point (voronoi) is then at s = dl/2 and element k's tangent is the arc's at its centre
s = k dl; a plain rod clamped by its first element bends over (n − 1)/n of its length only, a
first-order error (1/n: 2.5 % at 40 elements). The reported tip angle is the last element's plus
half an element of the last curvature (second-order reconstruction of the tangent at s = L); the
centreline is the clamp point and nodes 1…n.

**Observation.** Centreline: the clamp point (centre of element 0) and nodes 1…n at rest arclength
(k − ½) dl; tip angle as above; curvature = −κ₂ of the rod at its voronoi points (the rod's own);
contact force as below.

**Actuator.** A uniform internal moment is a couple at the tip plus the clamp's reaction: the
backend applies M = `Actuation.moment(t, θ)` as an external torque on the last element each step,
θ from the rod's own curvatures. Equal to a rest curvature M/EI for every voronoi (the interior
contributions cancel), without the one-step lag of changing `rest_kappa` after the internal forces.

**Kelvin–Voigt damping, implicitly.** The spec's bending viscosity c (moment c dκ/dt) has an
explicit stability limit of about dl² ρ I / (2c) — 10⁻⁸ s at dl = 2.5 mm — so it is applied as a
damper (after PyElastica's velocity update, before the last position half-step): implicit Euler
(J − dt K) ω_new = J ω_old on the in-plane spins ω₂ of elements 1…n−1, K the viscous
"Laplacian" c / l_voronoi, element 0 clamped, tip free. The matrix is constant and inverted once.
The first mode's damping ratio and period match ζ = 0.2 and ω₁ (test). PyElastica's
`AnalyticalLinearDamper` damps absolute velocities (a different, external physics) and is not used.

**Resolution.** The error against the elastica falls at second order to about 0.02 % and then
stays: the Cosserat rod shears and stretches (shear strain V / (5/6 G A) ~ 1e-4 under the finger's
own weight), which the inextensible, unshearable elastica does not — a modelling floor, not a
discretisation error. The default 20 elements sit at that floor; 40 and 80 cost 4× and 16×.

**Time step.** PositionVerlet is explicit: dt = cfl × min(dl / √(E/ρ), 2/ω_rs), where
ω_rs = √(12 · 5/6 · G/ρ) / h is the rotation–shear mode of one element (independent of dl, it
limits coarse rods: 1.3e-4 s for the default finger). Default cfl 0.5; the largest stable values
are in the table above.

**Contact.** PyElastica 1.0 has rod–plane, rod–cylinder, rod–sphere and rod–rod contact, no box. The
backend applies an honest penalty contact between the rod as a capsule of radius h/2 and each box's
x–z rectangle: the nearest feature is either a node (a sphere, against the rectangle's signed
distance and outward normal) or, between two nodes, a box corner against the element's axis (its
force shared by the two nodes linearly), so a corner cannot slip between coarse nodes.
F_n = max(0, k δ − c_n v_n) with k = `contact_stiffness` (1e5 N/m: 2 µm of overlap under the 0.2 N
grasp) and c_n a fraction of each node's critical damping. Coulomb friction (`friction_law`,
default `anchored`): a stick spring of the same k from where the contact stuck (a node's position,
or the material arclength a corner touched), with the normal damping, capped at μ F_n; beyond the
cap the anchor slides with the contact. A held load then moves the contact by T/k only (0.3 µm),
where the former `tanh` law (μ F_n tanh(|v_t| / `slip_velocity`), still selectable) let it creep
at about slip_velocity: the held grasp_cube_friction read +78 % after 5 s, anchored +4.8 % without
drift, and friction_slide slides at |T/N| = μ (results/friction_creep.md, results/sliding_friction.md).
The reported force is the mean over the last
`advance()` of minus the sum of these forces.

**Fluid.** Weight minus buoyancy (`net_weight_per_length`) on the nodes; quadratic drag from each
node's velocity along d1 (the face normal); added mass normal to the face as the fluid's share
m_a/(μ + m_a) of each node's normal velocity change (exact per node and stable for any mass ratio,
applied in the damper with the velocity before the step). In air they are left out with a note.
"""


def session(sc, settings, cls=None):
    return common.session(NAME, sc, settings, cls)


def simulate(sc, settings, until=None, cls=None):
    return common.simulate(NAME, sc, settings, until, cls)


def space_convergence(lines):
    sc = spec.from_dict(tomllib.loads(SETTLED))
    ref = model.equilibrium(sc, sc.simulation.duration)
    ns, tips, poss, dts = [5, 10, 20, 40, 80], [], [], []
    for n in ns:
        b, obs, _, _ = simulate(sc, {"n_elements": n})
        tip, pos, _ = errors(sc, obs, ref)
        tips.append(tip)
        poss.append(pos)
        dts.append(b.dt)
    o_t, o_p = order(ns, tips), order(ns, poss)
    lines += ["## Convergence in the number of elements", "",
              f"Settled constant moment 12 mN·m with gravity (damping ratio 1, 1 s, cfl 0.5): reference tip "
              f"angle {math.degrees(ref.tip_angle):.3f}° (elastica).", "",
              "| n_elements | dt [µs] | tip-angle error [%] | tip-position error [% L] | order (angle) | order (position) |",
              "|---|---|---|---|---|---|"]
    for i, n in enumerate(ns):
        lines.append(f"| {n} | {dts[i] * 1e6:.3g} | {fmt(tips[i])} | {fmt(poss[i])} | "
                     f"{fmt(o_t[i - 1]) if i else ''} | {fmt(o_p[i - 1]) if i else ''} |")
    lines.append("")


def time_convergence(lines):
    sc = spec.load(spec.resolve("fold_inflation"))
    cfls, mid, dts = [1.0, 0.7, 0.5, 0.35, 0.25], [], []
    for cfl in cfls:
        with session(sc, {"n_elements": 20, "cfl": cfl}) as run:
            mid.append(run.step_to(0.5)["tip_angle_rad"])
            dts.append(run.backend.dt)
    self_err = [abs(m - mid[-1]) for m in mid[:-1]]
    o = order(dts[:-1], self_err)
    lines += ["## Convergence in the time step", "",
              "fold_inflation, 20 elements: mid-transient tip angle at t = 0.5 s against the finest step.", "",
              "| cfl | dt [µs] | θ(0.5 s) [°] | \\|θ − θ_finest\\| [°] | order |", "|---|---|---|---|---|"]
    for i, cfl in enumerate(cfls):
        e = fmt(math.degrees(self_err[i])) if i < len(self_err) else "(reference)"
        lines.append(f"| {cfl} | {dts[i] * 1e6:.3g} | {math.degrees(mid[i]):.4f} | {e} | "
                     f"{fmt(o[i - 1]) if 0 < i < len(self_err) else ''} |")
    lines.append("")


def largest_stable(lines):
    sc = spec.load(spec.resolve("fold_inflation"))
    lines += ["## Largest stable time step", "",
              "fold_inflation run to 0.4 s (through the fast part of the inflation); `ok` = finite and "
              "within 0.5° of the cfl-0.5 run.", "", "| n_elements | cfl | dt [µs] | result |", "|---|---|---|---|"]
    for n in (10, 20, 40):
        with session(sc, {"n_elements": n}) as base:
            theta0 = base.step_to(0.4)["tip_angle_rad"]
        for cfl in (0.7, 1.0, 1.3, 1.7):
            with session(sc, {"n_elements": n, "cfl": cfl}) as run:
                try:
                    theta = run.step_to(0.4)["tip_angle_rad"]
                    result = "ok" if abs(math.degrees(theta - theta0)) < 0.5 else f"wrong ({math.degrees(theta):.1f}°)"
                except (RuntimeError, FloatingPointError, ValueError) as exc:
                    result = f"blew up ({type(exc).__name__})"
            lines.append(f"| {n} | {cfl} | {run.backend.dt * 1e6:.3g} | {result} |")
            if result != "ok":
                break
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
                         f"{setup:.2f} | {b.steps / wall:.0f} | {sc.simulation.duration / wall:.3f} |")
    lines.append("")


def bare_simulator(b, hooks: bool = False):
    """The same rod (section, clamp) in a PyElastica simulator with no forcing or damper, or with
    `hooks` a do-nothing forcing class and damper: what PyElastica's own calls of them cost."""
    import elastica as ea

    class Bare(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping):
        pass

    class NoDamping(ea.DamperBase):
        def dampen_rates(self, system, time) -> None:
            pass

    sim = Bare()
    rod = b.straight_rod()
    sim.append(rod)
    sim.constrain(rod).using(ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,))
    if hooks:
        sim.add_forcing_to(rod).using(ea.NoForces)
        sim.dampen(rod).using(NoDamping)
    sim.finalize()
    return sim


def step_rates(sims, dt: float, n_steps: int = 200, repeats: int = 15) -> list[float]:
    """PositionVerlet steps per CPU second of each simulator [1/s], the best of `repeats` runs of
    n_steps each, interleaved. CPU time of this thread: the cores are shared with other jobs, whose
    time slices a wall clock would count."""
    import elastica as ea

    step, best = ea.PositionVerlet().step, [math.inf] * len(sims)
    for _ in range(repeats):
        for i, sim in enumerate(sims):
            t, t0 = 0.3, time.thread_time()
            for _ in range(n_steps):
                t = step(sim, t, dt)
            best[i] = min(best[i], (time.thread_time() - t0) / n_steps)
    return [1 / b for b in best]


def adapter_vs_bare(lines):
    rows = []
    for name, n in (("fold_inflation", 20), ("fold_inflation", 40), ("fold_inflation", 80),
                    ("underwater_drag", 20), ("underwater_release", 20)):
        with session(spec.load(spec.resolve(name)), {"n_elements": n}) as run:
            b = run.backend
            run.step_to(0.3, observe=False)  # under water: moving, and pressurised
            adapter, bare, hooks = step_rates([b.sim, bare_simulator(b), bare_simulator(b, hooks=True)], b.dt)
            rows.append((name, n, adapter, bare, hooks))
    lines += ["## Adapter against the bare PyElastica step", "",
              "Same rod (section, clamp, dt), from t = 0.3 s, steps per CPU second (this thread), best of 15 × 200 steps, interleaved. Bare: PositionVerlet on "
              "the rod and its clamp only; hooks: plus a do-nothing forcing class and damper (PyElastica's own "
              "cost of calling any, the ceiling of an adapter that needs them); adapter: the actuator couple, "
              "weight, Kelvin–Voigt damper and, under water, the fluid kernels in those hooks.", "",
              "| scenario | n_elements | adapter steps/s | bare steps/s | hooks / bare | adapter / bare |",
              "|---|---|---|---|---|---|"]
    lines += [f"| {name} | {n} | {a:.0f} | {s:.0f} | {h / s:.2f} | {a / s:.2f} |" for name, n, a, s, h in rows]
    lines.append("")


def before_after(rev: str) -> None:
    """Print the adapter at git revision `rev` against this one and the bare step, in one run
    (steps per CPU second at the defaults from t = 0.3 s)."""
    import importlib.util
    import subprocess
    import tempfile

    source = subprocess.run(["git", "show", f"{rev}:backends/pyelastica.py"], capture_output=True, text=True,
                            check=True, cwd=DOC.parent.parent.parent).stdout
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:
        f.write(source)
    loader = importlib.util.spec_from_file_location("pyelastica_before", f.name)
    old = importlib.util.module_from_spec(loader)
    loader.loader.exec_module(old)
    print(f"| scenario | {rev} steps/s | now steps/s | bare steps/s | {rev} / bare | now / bare |\n|---|---|---|---|---|---|")
    for name in ("fold_inflation", "underwater_drag", "underwater_release"):
        sc = spec.load(spec.resolve(name))
        with session(sc, {}, old.PyElasticaRod) as then, session(sc, {}) as now:
            then.step_to(0.3, observe=False)
            now.step_to(0.3, observe=False)
            b = now.backend
            a, c, s = step_rates([then.backend.sim, b.sim, bare_simulator(b)], b.dt)
            print(f"| {name} | {a:.0f} | {c:.0f} | {s:.0f} | {a / s:.2f} | {c / s:.2f} |", flush=True)


def header():
    from importlib.metadata import version

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    cls = registry.load_class(NAME)
    defaults = {k: f.default for k, f in cls.settings_schema.items()}
    return ["# PyElastica backend (`pyelastica`, class `PyElasticaRod`)", "",
            "Generated by `.venv/bin/python benchmarks/pyelastica_convergence.py` — do not edit by hand; the "
            "design notes follow the measurements.", "",
            f"Machine: {platform.machine()}, {os.cpu_count()} cores shared with other jobs (1-min load "
            f"{load:.1f} at the start), Python {platform.python_version()}, pyelastica {version('pyelastica')}, "
            f"numba {version('numba')}. Timings are noisy on a shared machine: compare ratios within one run.", "",
            f"Defaults: {defaults}; quick: {cls.quick_settings}.", ""]


def main():
    if sys.argv[1:2] == ["adapter"]:  # that section alone, printed; or --before REV against REV's adapter
        if sys.argv[2:3] == ["--before"]:
            return before_after(sys.argv[3])
        lines = []
        adapter_vs_bare(lines)
        print("\n".join(lines))
        return
    lines = header()
    for section in (space_convergence, time_convergence, largest_stable, scenarios, adapter_vs_bare):
        t0 = time.perf_counter()
        section(lines)
        print(f"{section.__name__}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    write_doc(DOC, "\n".join(lines) + "\n" + DESIGN)
    print(f"wrote {DOC}", file=sys.stderr)


if __name__ == "__main__":
    main()
