"""Convergence and speed of the exudyn_beam backend; writes docs/backends/exudyn.md.

Run: .venv/bin/python benchmarks/exudyn_convergence.py   (about five minutes on 2 shared cores)

Measures, against the analytic reference (trhbench.reference.model):
- tip angle and curvature profile vs number of elements (4-64) for both element types, on the
  uniform-moment arc (kappa = M / EI) and on fold_inflation (elastica with gravity), static solver;
- fold_inflation with the dynamic solver vs number of elements (error at t = duration, cost);
- static vs dynamic wall time, real-time factor and errors on the three shipped scenarios;
- adapter overhead: steps/s of the backend's advance loop vs Exudyn's bare SolveDynamic on the
  same model (constant rest curvature, no pre-step function), measured in the same run.
"""
from __future__ import annotations

import platform
import time
import tomllib
from pathlib import Path

import numpy as np

from trhbench import spec
from trhbench.backends import registry
from trhbench.reference import model
from trhbench.run.simulate import Session
from trhbench.spec import output_times

from common import write_doc

NAME = "exudyn_beam"
DOC = Path(__file__).resolve().parent.parent / "docs" / "backends" / "exudyn.md"
ARC = """
id = "arc-v1"
[actuator]
model = "constant_moment"
moment = { times = [0.0, 0.3, 1.0], values = ["0 mN*m", "12 mN*m", "12 mN*m"] }
[environment]
gravity = [0, 0, 0]
[simulation]
duration = "1.0 s"
output_interval = "10 ms"
"""
ELEMENTS = (4, 8, 16, 32, 64)
REPEATS = 3  # timings: best of this many runs (the machine is shared)


def run(sc, **settings):
    """Run a case at the output interval: (last observation, wall time inside advance [s], steps,
    node tangent angles [rad]), timed by the Trace."""
    with Session(sc, NAME, settings, record="final") as session:
        for t in output_times(sc):
            session.step_to(float(t), observe=False)
        obs, angles = session.backend.observe(), session.backend.node_angles_rad
    return obs, session.trace.wall_s, session.trace.steps, angles


def curvature_error(angles, obs, ref) -> float:
    """Max |kappa - kappa_ref| over the elements, relative to max |kappa_ref| (element-mean curvature)."""
    kappa = np.diff(angles) / np.diff(obs.s_m)
    edges = obs.s_m
    kappa_ref = [np.mean(np.interp(np.linspace(a, b, 21), ref.s, ref.curvature)) for a, b in zip(edges, edges[1:])]
    return float(np.max(np.abs(kappa - kappa_ref)) / np.max(np.abs(ref.curvature)))


def convergence(cases):
    """Rows (case, element, n, tip-angle error %, curvature error %, wall s, status), static solver."""
    rows = []
    for label, sc in cases:
        ref = model.equilibrium(sc, sc.simulation.duration)
        for element in ("ancf", "beam2d"):
            for n in ELEMENTS:
                try:
                    obs, wall, _, angles = run(sc, element=element, n_elements=n, solver="static")
                except Exception as exc:  # a failed case is a row of the table, not the end of the study
                    rows.append((label, element, n, None, None, None, type(exc).__name__))
                    continue
                rows.append((label, element, n, 100 * (obs.tip_angle_rad / ref.tip_angle - 1),
                             100 * curvature_error(angles, obs, ref), wall, "ok"))
    return rows


def dynamic_convergence(sc):
    """Rows (n, tip-angle error %, wall s, steps, real-time factor), dynamic solver on fold_inflation."""
    ref = model.equilibrium(sc, sc.simulation.duration)
    rows = []
    for n in ELEMENTS:
        obs, wall, steps, _ = run(sc, n_elements=n)
        rows.append((n, 100 * (obs.tip_angle_rad / ref.tip_angle - 1), wall, steps, sc.simulation.duration / wall))
    return rows


def timestep_study(fold, grasp):
    """Rows (case, dt s, contact stiffness N/m, tip-angle error %, force error % or None, wall s, status)."""
    cases = [(fold, dt, 1e4) for dt in (4e-3, 2e-3, 1e-3, 5e-4)]
    cases += [(grasp, dt, k) for dt in (2e-3, 1e-3) for k in (3e3, 1e4, 3e4, 1e5)]
    rows = []
    for sc, dt, k in cases:
        ref = model.equilibrium(sc, sc.simulation.duration)
        try:
            obs, wall, _, _ = run(sc, dt=dt, contact_stiffness=k)
        except Exception as exc:  # a failed case is a row of the table, not the end of the study
            rows.append((sc.name, dt, k, None, None, None, type(exc).__name__))
            continue
        force = (100 * (obs.contact_force_n[2] / ref.contact_force[2] - 1)) if sc.obstacles else None
        rows.append((sc.name, dt, k, 100 * (obs.tip_angle_rad / ref.tip_angle - 1), force, wall, "ok"))
    return rows


def shipped():
    """Rows (scenario, solver, tip err %, force err % or None, wall s, real-time factor)."""
    rows = []
    for name in ("fold_inflation", "grasp_cube", "underwater_drag"):
        sc = spec.load(spec.resolve(name))
        ref = model.equilibrium(sc, sc.simulation.duration)
        for solver in ("static", "dynamic"):
            walls = []
            for _ in range(REPEATS):
                obs, wall, _, _ = run(sc, solver=solver)
                walls.append(wall)
            force = (100 * (obs.contact_force_n[2] / ref.contact_force[2] - 1)) if sc.obstacles else None
            rows.append((name, solver, 100 * (obs.tip_angle_rad / ref.tip_angle - 1), force, min(walls),
                         sc.simulation.duration / min(walls)))
    return rows


def overheads():
    """Rows (scenario, adapter steps/s, bare steps/s, ratio %) on fold_inflation (see the doc for why only it)."""
    adapter, bare = overhead(spec.load(spec.resolve("fold_inflation")))
    return [("fold_inflation", adapter, bare, 100 * adapter / bare)]


def overhead(sc):
    """(adapter steps/s, bare steps/s): the advance loop vs one bare SolveDynamic on the same model."""
    adapter, bare = [], []
    for _ in range(REPEATS):
        _, wall, steps, _ = run(sc)
        adapter.append(steps / wall)
        with Session(sc, NAME) as session:  # built, never advanced: Exudyn's own solver runs it
            backend = session.backend
            backend.mbs.SetPreStepUserFunction(0)  # same model, constant rest curvature, no Python per step
            backend._set_rest_curvature(backend.act.moment(sc.simulation.duration, 0.0))
            start = time.perf_counter()
            backend.mbs.SolveDynamic(backend.sim)
            bare.append(backend.sim.timeIntegration.numberOfSteps / (time.perf_counter() - start))
    return max(adapter), max(bare)


def table(header, rows, formats):
    """Markdown table."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        out.append("| " + " | ".join("—" if v is None else f.format(v) for f, v in zip(formats, row)) + " |")
    return "\n".join(out)


def main() -> None:
    import exudyn

    arc = spec.from_dict(tomllib.loads(ARC))
    fold = spec.load(spec.resolve("fold_inflation"))
    conv = convergence([("uniform moment (arc)", arc), ("fold_inflation", fold)])
    dyn = dynamic_convergence(fold)
    steps = timestep_study(fold, spec.load(spec.resolve("grasp_cube")))
    ship = shipped()
    over = overheads()
    DOC.parent.mkdir(parents=True, exist_ok=True)
    write_doc(DOC, render(conv, dyn, steps, ship, over, exudyn.__version__))  # keeps the sections other scripts measured
    print(f"wrote {DOC}")


def render(conv, dyn, steps, ship, over, version) -> str:
    cls = registry.load_class(NAME)
    defaults = {k: f.default for k, f in cls.settings_schema.items()}
    return TEMPLATE.format(
        version=version, machine=f"{platform.machine()}, {platform.python_version()}", defaults=defaults,
        quick=cls.quick_settings,
        convergence=table(["case", "element", "n", "tip-angle error %", "curvature error %", "wall s", "status"],
                          conv, ["{}", "{}", "{}", "{:+.4f}", "{:.3f}", "{:.2f}", "{}"]),
        dynamic=table(["n", "tip-angle error % at 1 s", "wall s", "steps", "real-time factor"], dyn,
                      ["{}", "{:+.4f}", "{:.2f}", "{}", "{:.1f}"]),
        shipped=table(["scenario", "solver", "tip-angle error %", "contact-force error %", "wall s",
                       "real-time factor"], ship, ["{}", "{}", "{:+.4f}", "{:+.3f}", "{:.2f}", "{:.1f}"]),
        steps=table(["scenario", "dt s", "contact stiffness N/m", "tip-angle error %", "contact-force error %",
                     "wall s", "status"], steps, ["{}", "{:g}", "{:g}", "{:+.4f}", "{:+.3f}", "{:.2f}", "{}"]),
        overhead=table(["scenario", "adapter steps/s", "bare SolveDynamic steps/s", "adapter / bare %"], over,
                       ["{}", "{:,.0f}", "{:,.0f}", "{:.0f}"]))


TEMPLATE = """# exudyn_beam — Exudyn 2-D beam elements

Backend `exudyn_beam` (`backends/exudyn.py`, class `ExudynBeam`), Exudyn {version}. Figures below were
written by `benchmarks/exudyn_convergence.py` ({machine}, 2 shared cores: timings are noisy, ratios
measured in one run). Reproduce with

    .venv/bin/python benchmarks/exudyn_convergence.py

## Model

- The finger is a clamped 2-D beam in Exudyn's X–Y plane, Exudyn (X, Y) = world (x, z). Element
  `ancf` = `ObjectANCFCable2D` (Euler–Bernoulli, cubic Hermite; the clamp fixes position and
  slope_y), `beam2d` = `ObjectBeamGeometricallyExact2D` (linear, shear-flexible with the strip's
  5/6 G A, rotary inertia rho I). EI = `finger.bending_stiffness`, EA = E A, Kelvin–Voigt bending
  damping `finger.bending_viscosity`, mass `finger.mass_per_length`.
- Actuation: rest curvature kappa0 = M / EI on every element (Exudyn sign: -M / EI, since the
  finger curls clockwise in X–Y), M = `Actuation(scenario).moment(t, theta)`.
  Dynamic: set in a pre-step user function from the current tip angle. Static: each output time is
  a static solve whose moment is made consistent with its own tip angle by a secant iteration
  (|d theta| < 1e-9 rad), so theta-dependent flexor/extensor moments are exact in statics.
- Gravity and buoyancy: a mass-proportional load with the effective gravity
  `net_weight_per_length / mu` (weight minus buoyancy).
- Fluid (when `scenario.fluid_loads_matter`, dynamic solver): one `ObjectGenericODE2` over the beam
  nodes whose force user function gives the quadratic normal drag `model.drag_per_length` from each
  node's normal velocity and whose mass-matrix user function adds `added_mass_per_length` on the
  node normal only (m_a l_i n n^T), both implicit. In air they are left out (note). The static
  solver omits them (they vanish at equilibrium).
- Contact: `GeneralContact`, spheres of radius thickness/2 on the free nodes against the 12
  triangles of each box that overlaps the finger's width; penalty `contact_stiffness` each side
  (in series), friction `obstacle.friction`, proportional to the slip speed below `friction_zone`
  (GeneralContact's frictionProportionalZone, 1e-5 m/s: at Exudyn's 1e-3 a held grasp crept 5 %/s;
  results/friction_creep.md). GeneralContact adds no
  Jacobian, so the backend turns on Exudyn's system-wide numerical Jacobian when boxes exist. The
  contact force is minus the sum of GeneralContact's contact forces on the finger's nodes.
- Unsupported (raised in `build`): gravity along y (out of plane); `solver = "static"` with
  friction (statics has no Coulomb friction in GeneralContact).

## Settings

Defaults: `{defaults}`; quick: `{quick}`.

The defaults come from the tables below.

- `element = "ancf"`: Euler–Bernoulli like the elastica reference. `beam2d` carries the strip's
  shear compliance (about 4 % more gravity sag on this 6 mm thick finger) and its linear elements
  keep their chord at the element length, so its positions converge only as 1/n^2.
- `n_elements = 16`: past convergence on every case (static tip angle within 0.001 %, curvature
  profile within 0.002 % of the largest curvature on fold_inflation), and the node spheres of the
  contact model stay about one diameter apart (6.25 mm for 6 mm thickness), so box edges cannot
  slip between them. 8 elements already meet the targets (0.5 % uniform moment, 2 % fold).
- `solver = "dynamic"`: it models every term of every spec (inertia, drag, added mass, friction),
  it is faster than the static solver whenever there is contact (the static solve needs the
  numerical Jacobian and a secant loop per output time), and at t = duration its tip angle is
  within 0.04 % of the static equilibrium on the shipped scenarios (that gap is the finger's own
  residual motion, the same for every time step, see below).
- `dt = 1 ms` with `contact_stiffness = 1e4 N/m`: the fold_inflation error hardly depends on dt
  (the residual motion dominates), so the contact decides. With k each side (k/2 in series) and
  the node mass m = mu L / n, the penalty contact worked up to omega dt = sqrt(k / 2m) dt of about
  5 (3e4 N/m at 1 ms: 4.2; 1e4 N/m at 2 ms: 4.8) and failed at 7.6 (1e5 N/m at 1 ms: the finger
  passes through the face, and the backend raises "contact lost" rather than report a number) and
  8.4 (3e4 N/m at 2 ms: the contact chatters and the force at t = duration is zero). 1e4 N/m at
  1 ms (omega dt = 2.4) keeps a factor 2 of margin; its penetration (F / 5e3 N/m, 39 um on
  grasp_cube) limits the contact-force error to about -0.2 %, independent of n.
- Newton tolerances 1e-8 (relative and absolute, residual in N): 1e-10 absolute is below the
  round-off floor of 64 ANCF elements.
- `quick_settings` (8 elements, dt = 2 ms) run a shipped case in well under a second.

## Convergence, static solver

{convergence}

Curvature error: element-mean curvature from the node angles against the reference's, max over
the finger, relative to the largest reference curvature.

## fold_inflation, dynamic solver (generalised-alpha, spectral radius 0.8, dt = 1 ms)

{dynamic}

The error at t = duration includes the finger's residual motion after 0.4 s of hold (the
reference is the static equilibrium).

## Time step and contact stiffness, dynamic solver, 16 elements

{steps}

## Shipped scenarios at the defaults: static vs dynamic

{shipped}

Real-time factor = simulated time / wall time of the advance() calls (best of 3).

## Adapter overhead

Defaults, dynamic solver: the backend's advance loop (output every 10 ms, a pre-step user function
setting the rest curvature from the tip angle every step) against Exudyn's bare `SolveDynamic` over
the whole duration on the same model with a constant rest curvature and no pre-step function
(best of 3 each, measured in the same run).

{overhead}

Only fold_inflation: the bare run applies the final moment from t = 0 (a step, not the ramp),
which on fold_inflation costs the same Newton work per step (no contact, no velocity-dependent
loads), while under water (drag from the faster motion) or with contact (an impact) the bare
run would do different work per step and the ratio would not measure the adapter.

## Known limits

- Contact spheres sit on the nodes only: with fewer than L / thickness elements a box edge can pass
  between two spheres (the backend adds a note then; keep n >= L / thickness with obstacles).
- No self-contact (sphere–sphere contact is off): a finger curled past a full turn would overlap.
- Penalty contact: with a stiffer penalty or a longer time step than the table shows, the contact
  chatters or is lost; a node inside a box raises an error.
- Static solver: no friction (raises Unsupported), no drag or added mass (they vanish at
  equilibrium); the first solve ramps gravity in 20 load steps, a failed load step is halved.
- The renderer is never started; no graphics are created.
"""


if __name__ == "__main__":
    main()
