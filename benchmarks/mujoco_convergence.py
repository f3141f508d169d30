"""Convergence and speed of the MuJoCo backends; writes docs/backends/mujoco.md.

Run: .venv/bin/python benchmarks/mujoco_convergence.py   (about a minute on 2 shared cores)
Tip-angle error on fold_inflation against the elastica over elements x timesteps, observed order,
steps/s and real-time factor per setting (setup timed apart), step cost against element count, the
adapter against a bare mj_step loop on the same model, the three scenarios at the defaults, and
the checks that damping, added mass and buoyancy are really there.
"""
from __future__ import annotations

import math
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

from common import write_doc  # benchmarks/ is the script's own folder on sys.path

DOC = Path(__file__).resolve().parent.parent / "docs" / "backends" / "mujoco.md"
ELEMENTS = (5, 10, 20, 40, 80)
TIMESTEPS = {"mujoco_rod": (1e-3, 2e-3, 4e-3), "mujoco_chain": (5e-4, 1e-3, 2e-3)}
SIZE_KEY = {"mujoco_rod": "n_elements", "mujoco_chain": "n_links"}
SCENARIOS = ("fold_inflation", "grasp_cube", "underwater_drag")
CLOCK = time.perf_counter  # the Trace's clock, so bare loops compare with the adapter's wall_s


def simulate(name, sc, settings, record="final"):
    """Run the scenario at its output interval: (the closed backend, its Trace); setup_s and wall_s
    are the Trace's perf_counter seconds."""
    with Session(sc, name, settings, record=record) as run:
        for t in output_times(sc):
            run.step_to(float(t))
    return run.backend, run.trace


def errors(trace, ref):
    """Tip-angle error [%], tip-position error [mm] of the trace's last frame."""
    obs = trace.final
    angle = 100 * (obs["tip_angle_rad"] / ref.tip_angle - 1)
    return angle, 1e3 * math.hypot(obs["x_m"][-1] - ref.x[-1], obs["z_m"][-1] - ref.z[-1])


def convergence(name, sc, ref):
    """Table rows over ELEMENTS x TIMESTEPS, and {(n, dt): tip-angle error [%]}."""
    rows, err = [], {}
    for n in ELEMENTS:
        for dt in TIMESTEPS[name]:
            b, trace = simulate(name, sc, {SIZE_KEY[name]: n, "dt": dt})
            setup, wall = trace.setup_s, trace.wall_s
            used = getattr(b, "n", n)
            if used != n:  # the rod caps n where spacing <= thickness: report it once per n
                rows.append(f"| {n} | {dt * 1e3:g} | not compilable: spacing {sc.finger.length / n * 1e3:.2f} mm "
                            f"<= thickness {sc.finger.thickness * 1e3:g} mm (capped to {used}) | | | | | |")
                break
            angle, pos = errors(trace, ref)
            err[(n, dt)] = angle
            rows.append(f"| {n} | {dt * 1e3:g} | {angle:+.3f} % | {pos:.2f} | {trace.steps / wall:,.0f} | "
                        f"{sc.simulation.duration / wall:.1f} | {1e6 * wall / trace.steps:.0f} | {setup * 1e3:.0f} |")
            print(name, rows[-1], flush=True)
    return rows, err


def cap_rows(name, sc, ref):
    """The rod at its largest compilable n, where the spacing limit stops refinement."""
    cap = registry.load_class(name)(sc, {"n_elements": 2, "dt": 2e-3, "solver": "Newton"}).max_elements()
    rows, err = [], {}
    for dt in TIMESTEPS[name]:
        _, trace = simulate(name, sc, {"n_elements": cap, "dt": dt})
        setup, wall = trace.setup_s, trace.wall_s
        angle, pos = errors(trace, ref)
        err[(cap, dt)] = angle
        rows.append(f"| {cap} (limit) | {dt * 1e3:g} | {angle:+.3f} % | {pos:.2f} | {trace.steps / wall:,.0f} | "
                    f"{sc.simulation.duration / wall:.1f} | {1e6 * wall / trace.steps:.0f} | {setup * 1e3:.0f} |")
        print(name, rows[-1], flush=True)
    return rows, err


def orders(err, dt):
    """Observed order between successive element counts at timestep dt."""
    ns = sorted(n for n, d in err if d == dt)
    out = []
    for a, b in zip(ns, ns[1:]):
        ea, eb = abs(err[(a, dt)]), abs(err[(b, dt)])
        if ea > 0 and eb > 0:
            out.append(f"{a}->{b}: {math.log(ea / eb) / math.log(b / a):.2f}")
    return ", ".join(out)


def settled_orders(name, dt):
    """Tip-angle error [%] per n with fold_inflation's final pressure held to 3 s (the finger at rest,
    as the static reference assumes), and the observed orders between successive n."""
    text = spec.resolve("fold_inflation").read_text(encoding="utf-8")
    text = text.replace('duration = "1.0 s"', 'duration = "3.0 s"')
    sc = spec.from_dict(tomllib.loads(text))
    ref = model.equilibrium(sc, sc.simulation.duration)
    cap = {"mujoco_rod": 16}.get(name, ELEMENTS[-1])
    ns = sorted({min(n, cap) for n in ELEMENTS})
    err = {}
    for n in ns:
        err[(n, dt)] = errors(simulate(name, sc, {SIZE_KEY[name]: n, "dt": dt})[1], ref)[0]
    text = ", ".join(f"n = {n}: {err[(n, dt)]:+.4f} %" for n in ns)
    return text, orders(err, dt)


def bare_ratio(name, scenario_name, repeats=3):
    """Adapter steps/s against a bare mj_step loop on the same model (loads frozen at their last
    values, from the same initial state), best of `repeats` interleaved runs each, and the
    adapter's Python cost per step [us] (best of repeats of `load()` on a frozen state)."""
    import timeit

    import mujoco

    sc = spec.load(spec.resolve(scenario_name))
    adapter = bare = 0.0
    for i in range(repeats):
        with Session(sc, name, {}) as run:
            b = run.backend
            run.step_to(sc.simulation.duration, observe=False)
            adapter = max(adapter, b.steps / run.trace.wall_s)
            m, d = b.model, b.data
            xfrc, qfrc = d.xfrc_applied.copy(), d.qfrc_applied.copy()
            mujoco.mj_resetData(m, d)
            d.xfrc_applied[:], d.qfrc_applied[:] = xfrc, qfrc
            start = CLOCK()
            for _ in range(b.steps):
                mujoco.mj_step(m, d)
            bare = max(bare, b.steps / (CLOCK() - start))
            if i == repeats - 1:  # the Python load on a frozen state, before close() frees the model
                load_s = timeit.repeat(lambda: b.load(sc.simulation.duration), timer=CLOCK, number=500,
                                       repeat=repeats)
    load_us = 1e6 * min(load_s) / 500
    row = (f"| {name} | {scenario_name} | {b.steps} | {adapter:,.0f} | {bare:,.0f} | {adapter / bare:.2f} | "
           f"{load_us:.0f} |")
    print(row, flush=True)
    return row


def scenario_rows(name):
    """The shipped scenarios at the default settings."""
    out = []
    for scn in SCENARIOS:
        sc = spec.load(spec.resolve(scn))
        ref = model.equilibrium(sc, sc.simulation.duration)
        _, trace = simulate(name, sc, {})
        setup, wall = trace.setup_s, trace.wall_s
        angle, pos = errors(trace, ref)
        force = trace.final["contact_force_n"]
        f_text = "" if force is None else f"{force[2]:.4f} / {ref.contact_force[2]:.4f}"
        out.append(f"| {name} | {scn} | {math.degrees(trace.final['tip_angle_rad']):.2f} / "
                   f"{math.degrees(ref.tip_angle):.2f} | {angle:+.2f} % | {pos:.2f} | {f_text} | "
                   f"{sc.simulation.duration / wall:.1f} | {setup * 1e3:.0f} |")
        print(out[-1], flush=True)
    return out


FREE = """id = "free-v1"
[finger]
damping_ratio = {zeta}
[actuator]
model = "constant_moment"
moment = {{ times = [0, 0.05, 0.0501], values = ["1 mN*m", "1 mN*m", "0 N*m"] }}
[environment]
gravity = [0, 0, 0]
medium = "custom"
fluid_density = "{rho} kg/m^3"
fluid_viscosity = "1e-9 Pa*s"
drag_coefficient = 0
[simulation]
duration = "1.2 s"
output_interval = "1 ms"
"""


def ring_down(name, settings, zeta, rho):
    """Free vibration after a released moment: (period [s], damping ratio) of the smoothed tip z."""
    sc = spec.from_dict(tomllib.loads(FREE.format(zeta=zeta, rho=rho)))
    _, trace = simulate(name, sc, settings, record="all")  # output every 1 ms, to 1.2 s
    zs = np.array([f["z_m"][-1] for f in trace.frames[1:]][100:])
    z = np.convolve(zs - zs.mean(), np.ones(15) / 15, mode="valid")  # 15 ms: removes higher-mode ripple
    up = np.nonzero((z[:-1] < 0) & (z[1:] >= 0))[0]
    period = float(np.mean(np.diff(up - z[up] / (z[up + 1] - z[up])))) * 1e-3
    z = np.convolve(zs - zs[-200:].mean(), np.ones(9) / 9, mode="valid")
    peaks = [i for i in range(1, len(z) - 1) if z[i] > max(z[i - 1], 0) and z[i] >= z[i + 1]]
    delta = math.log(z[peaks[0]] / z[peaks[1]])
    return period, delta / math.hypot(2 * math.pi, delta)


def physics_rows():
    """Damping ratio, added-mass frequency drop and buoyancy sag reduction on both models."""
    out = []
    cases = {"mujoco_rod": {"n_elements": 10, "dt": 1e-3}, "mujoco_chain": {"n_links": 10}}
    water = spec.from_dict(tomllib.loads(FREE.format(zeta=0.0, rho=1000.0)))
    mu, m_a = water.finger.mass_per_length, model.added_mass_per_length(water)
    for name, settings in cases.items():
        _, zeta = ring_down(name, settings, 0.1, 0.5)
        _, zeta0 = ring_down(name, settings, 0.0, 0.5)
        t_air, _ = ring_down(name, settings, 0.0, 0.5)
        t_water, _ = ring_down(name, settings, 0.0, 1000.0)
        out.append(f"| {name} | {zeta:.3f} (numerical {zeta0:.3f}) / 0.100 | {t_air / t_water:.3f} / "
                   f"{math.sqrt(mu / (mu + m_a)):.3f} | {sag_ratio(name, settings):.3f} / 0.500 |")
        print(out[-1], flush=True)
    return out


def sag_ratio(name, settings):
    """Gravity sag in a fluid of half the finger's density over the sag in a near-vacuum."""
    text = """id = "sag-v1"
[finger]
youngs_modulus = "30 MPa"
[actuator]
model = "constant_moment"
moment = "0 N*m"
[environment]
medium = "custom"
fluid_density = "{rho} kg/m^3"
fluid_viscosity = "1e-3 Pa*s"
[simulation]
duration = "1.0 s"
"""
    sags = [simulate(name, spec.from_dict(tomllib.loads(text.format(rho=rho))), settings)[1].final["z_m"][-1]
            for rho in (0.5, 575.0)]
    return sags[1] / sags[0]


def main():
    import mujoco

    sc = spec.load(spec.resolve("fold_inflation"))
    ref = model.equilibrium(sc, sc.simulation.duration)
    tables, orders_text = {}, {}
    for name in ("mujoco_rod", "mujoco_chain"):
        rows, err = convergence(name, sc, ref)
        if name == "mujoco_rod":
            extra, err_cap = cap_rows(name, sc, ref)
            rows, err = rows + extra, {**err, **err_cap}
        tables[name] = rows
        settled, settled_order = settled_orders(name, TIMESTEPS[name][0])
        orders_text[name] = (f"{orders(err, TIMESTEPS[name][0])}. Held at rest to 3 s: {settled}; "
                             f"observed order {settled_order}")
        print(name, orders_text[name], flush=True)
    bare = [bare_ratio(name, scn) for name in ("mujoco_rod", "mujoco_chain")
            for scn in ("fold_inflation", "underwater_drag")]
    scen = scenario_rows("mujoco_rod") + scenario_rows("mujoco_chain")
    phys = physics_rows()
    write_doc(DOC, render(mujoco.__version__, ref, tables, orders_text, bare, scen, phys))
    print(f"wrote {DOC}")


def render(version, ref, tables, orders_text, bare, scen, phys) -> str:
    head = ("| n | dt [ms] | tip-angle error | tip position error [mm] | steps/s | real-time factor | "
            "us/step | setup [ms] |\n|---|---|---|---|---|---|---|---|")
    machine = f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}"
    return TEMPLATE.format(
        version=version, machine=machine, date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        ref_deg=math.degrees(ref.tip_angle), head=head,
        rod="\n".join(tables["mujoco_rod"]), chain="\n".join(tables["mujoco_chain"]),
        rod_order=orders_text["mujoco_rod"], chain_order=orders_text["mujoco_chain"],
        rod_dt=TIMESTEPS["mujoco_rod"][0] * 1e3, chain_dt=TIMESTEPS["mujoco_chain"][0] * 1e3,
        bare="\n".join(bare), scen="\n".join(scen), phys="\n".join(phys))


TEMPLATE = """# MuJoCo backends: `mujoco_rod` and `mujoco_chain`

Measured by `benchmarks/mujoco_convergence.py` on {date} (MuJoCo {version}, {machine}, one core of a
2-core machine shared with other jobs). Times are the wall seconds of `trhbench.run.simulate`'s Trace
(`time.perf_counter`, setup = build, run = inside advance only), the clock the runner records; on
the busy machine they also count the time other jobs held the core, so compare within a table.
Reproduce with

    .venv/bin/python benchmarks/mujoco_convergence.py

## The two models

**`mujoco_rod`** — MuJoCo 4's discrete elastic rod: a 1-D `flexcomp` (`dim="1"`, `type="grid"`)
with `<elasticity young poisson section="box" sectionsize="b/2 h/2">`, inextensible edges
(`<edge equality="true">`, solref 2 dt, solimp 0.99/0.9999 so they stretch < 0.1 %), integrator
`discrete`, solver Newton (CG selectable).

- *Clamp.* The first edge is pinned (`<pin id="0 1"/>`) and lies inside the clamp, x in [-l, 0], so
  the free length is the finger's (REFERENCE.md's (n-1)/n came from counting the pinned edge in the
  finger). MuJoCo gives every vertex the compliance of a full Voronoi cell, but the clamp vertex's
  cell is half inside the clamp: left alone the rod bends as if clamped at x = -l/2, a first-order
  error (development runs: small-load gravity sag +26.5 % at n = 8, +12.9 % at n = 16). A spring
  EI/l^3 on the first free vertex's z slide (EI_y/l^3 on y) gives that vertex its half cell's
  stiffness 2 EI/l; the full-gravity sag against the elastica then converged at second order
  (+6.1, +1.5, +0.42 % at n = 4, 8, 16).
- *Actuation.* The internal moment M = Actuation.moment(t, theta) (theta: the rod's own tip angle,
  each step) is a couple M on the last edge, as a force pair on its two vertex bodies
  (`data.xfrc_applied`); with the clamp's reaction that is a uniform internal moment. Tip angle:
  the last edge's angle plus half the last vertex turn (the tangent at the tip vertex).
- *Resolution limit.* MuJoCo requires spacing > 2 x the flex radius, and a box section forces the
  radius to the minor half-size, so **n < L / thickness**: at most 16 edges on the default
  0.1 m x 6 mm finger. 20, 40 and 80 elements do not compile; the backend caps n with a note.
- *Remaining error.* Second order: about -phi^2/3 per vertex turn phi (the rod's discrete
  curvature), -1.4 % on fold inflation's 168 deg at n = 16.
- *Contact.* The box-section flex collides as a flat-ended prism; a sphere of radius thickness/2 on
  the tip vertex gives the shared physics' rounded tip.
- *Damping.* `<elasticity damping>` is stiffness-proportional but its 1-D law is not documented:
  damping = c/EI gave first-mode damping ratios 2.8-3.1 x the Kelvin-Voigt value (ring-down,
  n = 8-16, dt 0.5-1 ms). The backend divides by a gain of 3.0, so the first mode has the spec's
  damping ratio (checked below and in the tests).
- *Fluid.* Flex vertex bodies get no meaningful MuJoCo fluid forces: drag is applied by hand per
  vertex cell from the local normal velocity (`model.drag_per_length`), buoyancy as a constant
  applied force (net weight per length minus MuJoCo's weight of the body mass).

**`mujoco_chain`** — rigid links on hinge joints about y, joints at the cell centres
s = (i + 1/2) l (pseudo-rigid body: second order in n); stiffness EI/l, damping c/l per joint;
the pneumatic moment as the torque M on every joint (`qfrc_applied`); capsules of radius
thickness/2 for contact; integrator implicitfast (joint damping implicit). Joint springs are
explicit, so `build()` halves dt until every joint mode is stable (a note says so; it happens
for undamped fingers).

- *Fluid.* MuJoCo's own ellipsoid model (`option density/viscosity`, `fluidshape="ellipsoid"`) on a
  box of the strip's size per link: blunt drag 2 C_D / pi (MuJoCo's blunt term is
  C rho pi a b |v| v on the projected ellipse, the strip's drag is 1/2 C_D rho b l v^2), angular
  drag calibrated at build on a one-link model to the exact C_D rho b |w| w l^4 / 64 of a spinning
  strip, slender drag, Kutta and Magnus lift off (the shared physics has none), its linear viscous
  term kept. Buoyancy: `gravcomp` on every link.

**Added mass (both).** MuJoCo's fluid model has its added-mass acceleration term disabled. Both
backends add m_a = `model.added_mass_per_length` to the body masses (the engine integrates it
implicitly; the rotational m_a l^3/12 of a link goes into its inertia) and apply, one step lagged,
m_a l (a - (a.n) n): this takes the spurious tangential part out again, and is stable because the
lagged mass m_a is below the body mass mu + m_a (an explicit -m_a a force is not: m_a is 2.1 x the
finger's own mass in sea water). The weight of the added mass is cancelled with the buoyancy. The
lagged term uses the last step's unconstrained-plus-contact acceleration, so in contact it is an
estimate. In air (fluid_loads_matter false) drag and added mass are left out with a note.

**Contacts.** Obstacles are fixed box geoms; frictionless ones get condim 1. Contact solref
max(5 ms, 2 dt), solimp 0.9/0.95: stiffer contacts chattered on grasp_cube (development runs, chain:
force standard deviation over the last 0.2 s 0.14 N with solref 2 ms and solimp 0.99, 3e-8 N with
5 ms and 0.9; means within 3 % of each other). The contact force is the sum of `mj_contactForce`
over contacts with an obstacle, rotated to the world frame, signed as the force on the obstacle.

## Settings

| backend | setting | default | quick | why the default |
|---|---|---|---|---|
| mujoco_rod | n_elements | 16 | 8 | the largest n MuJoCo compiles on the default finger (spacing > thickness); -1.4 % on fold inflation, the only n under the 2 % target |
| mujoco_rod | dt | 2 ms | 4 ms | end state insensitive to dt (table below); 2 ms keeps the contact time constant at 5 ms (2 dt above it softened grasp_cube: +2.8 % tip angle at 3 ms, +5.0 % at 4 ms) |
| mujoco_rod | solver | Newton | | the edge equality constraints need it to converge in few iterations |
| mujoco_rod | damping_gain | 3.0 | | measured (below): first-mode damping ratio equal to the spec's |
| mujoco_chain | n_links | 10 | 6 | -0.04 % on fold inflation; 5 links give -0.24 %, and more links cost without a visible gain at 1 s |
| mujoco_chain | dt | 1 ms | | end state insensitive to dt; halved automatically when a joint mode would be unstable |
| mujoco_chain | solver, integrator | Newton, implicitfast | | joint damping implicit |

## Convergence on fold_inflation (reference: elastica, {ref_deg:.2f} deg)

`mujoco_rod` (default n = 16, dt = 2 ms):

{head}
{rod}

Observed order of the tip-angle error at dt = {rod_dt:g} ms: {rod_order}. The timestep barely
matters for the end state (the rod is at rest); it sets the cost and the numerical damping.

`mujoco_chain` (default n = 10, dt = 1 ms):

{head}
{chain}

Observed order of the tip-angle error at dt = {chain_dt:g} ms: {chain_order}. At 1 s the chain is
not quite at rest (about +0.03 %, the floor of the table from n = 20 on), hence the run held to 3 s
for the order. The chain's tip angle is exact for a uniform moment at any n (n joints each turn
M l / EI); what remains is gravity's second-order error.

Step cost: the us/step column against n above (rod: flex elasticity plus the edge constraints in
the Newton solver; chain: O(n) hinge dynamics).

## Adapter against a bare `mj_step` loop (same model, default settings)

The bare loop starts from the same initial state with the adapter's last loads frozen; best of 3
interleaved runs each. The last column is the adapter's own Python cost per step (`load()` on a
frozen state, best of 3).

| backend | scenario | steps | adapter steps/s | bare steps/s | ratio | load() [us] |
|---|---|---|---|---|---|---|
{bare}

Where the ratio is below the 80 % target the cause is the per-step Python work, measured in the last
column: under water the hand-applied fluid loads of the rod (drag from the normal velocity at every
vertex plus the added-mass correction, about twenty small NumPy calls) and the chain's added-mass
correction; in air the chain's step is so cheap (a 10-link chain) that the loop itself, the
actuator model (`Actuation.moment`, shared code) and one `qfrc_applied` write are a visible share.
Going further would need the loads in C (an `mjcb_passive` callback compiled, not in Python).

## Shipped scenarios at the default settings

| backend | scenario | tip angle [deg] / reference | error | tip position error [mm] | contact F_z [N] / reference | real-time factor | setup [ms] |
|---|---|---|---|---|---|---|---|
{scen}

## The physics is really there

Damping ratio from a ring-down (spec 0.1, light fluid; "numerical": with damping_ratio 0), the
period ratio air/water against sqrt(mu / (mu + m_a)) (added mass; drag off), and the gravity sag
in a fluid of half the finger's density over the sag in a near-vacuum (buoyancy) on a 10x stiffer
finger:

| backend | damping ratio / spec | T_air / T_water / expected | sag ratio / expected |
|---|---|---|---|
{phys}

## Not modelled, or estimated

- The rod's resolution stops at n < L / thickness (MuJoCo's spacing check); thicker fingers get
  fewer edges (n >= 2, else `Unsupported`).
- The rod's clamp spring is linearised about the straight clamp (the clamp vertex turns by about
  theta / 2n); the rod's damping gain is a measured calibration.
- Drag on the rod is the normal drag of the shared physics only; the chain's is MuJoCo's ellipsoid
  model (also resists tangential and oblique motion, plus a small linear viscous term).
- The lagged added-mass correction is one step late and uses the acceleration of the last step.
- The chain is planar (hinges about y): out-of-plane loads are ignored; the rod is 3-D.
"""


if __name__ == "__main__":
    main()
