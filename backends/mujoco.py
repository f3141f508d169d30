"""MuJoCo 4 backends: a discrete elastic rod (1-D flexcomp) and a rigid-link hinge chain.

Both take the scenario's physics as the backend guide states it. MuJoCo lacks two terms the
finger needs under water: buoyancy (added here as an applied force or `gravcomp`) and added mass
(its fluid model's added-mass acceleration term is disabled in the engine). Added mass enters as
extra body mass, so the engine integrates it implicitly, minus a one-step-lagged force that takes
the spurious tangential part back out (stable because the lagged mass is below the body mass).
"""
from __future__ import annotations

import math
import time

import numpy as np

from trhbench import physics
from trhbench.backends.base import Backend, BodyState, FingerState, Observation, RodEngine, Unsupported, claims
from trhbench.backends.contract_cases import BOX_13, knife
from trhbench.backends.kernels import compiled
from trhbench.physics import actuation
from trhbench.physics import bodies as solids
from trhbench.reference import model
from trhbench.spec import units
from trhbench.spec.fields import Choice, Integer, Quantity

SOLVERS = ("Newton", "CG")
STIFF = "0.99 0.9999 0.001"  # solimp of the edge constraints: impedance near 1, so edges hardly stretch
# Measured first-mode damping ratio of the flex rod per unit of the Kelvin-Voigt value c/EI * omega/2
# (ring-down, n = 8-16, dt 0.5-1 ms: 2.8-3.1): the 1-D flex damping law is not documented.
ROD_DAMPING_GAIN = 3.0
CONTACT_TIMECONST = 5e-3  # (seconds) stiffer contacts chattered on the cube (measured, docs/backends/mujoco.md)
GAUSS = np.polynomial.legendre.leggauss(3)  # chain drag quadrature along a link (nodes, weights on [-1, 1])


def _contact_softness(dt: float) -> str:
    """solref/solimp of the finger's contacts: critically damped, time constant max(5 ms, 2 dt)."""
    return f'solref="{max(CONTACT_TIMECONST, 2 * dt):.9g} 1" solimp="0.9 0.95 0.001"'


def _obstacles_xml(scenario, dt: float) -> str:
    """Fixed box geoms; frictionless boxes get condim 1 (normal force only)."""
    out = []
    for i, ob in enumerate(scenario.obstacles):
        half = " ".join(f"{s / 2:.9g}" for s in ob.size)
        pos = " ".join(f"{p:.9g}" for p in ob.position)
        condim = 3 if ob.friction > 0 else 1
        out.append(f'<geom name="obstacle{i}" type="box" size="{half}" pos="{pos}" contype="0" '
                   f'conaffinity="1" condim="{condim}" friction="{ob.friction:.9g} 0 0" {_contact_softness(dt)} '
                   'rgba=".6 .6 .7 1"/>')
    return "\n".join(out)


def _spectral_radius(omega, zeta, dt: float) -> float:
    """Largest |eigenvalue| of one semi-implicit Euler step (implicit damping, explicit spring) over
    modes of frequencies omega [rad/s] and damping ratios zeta."""
    b = 1 + 2 * zeta * omega * dt
    trace = 1 - (omega * dt) ** 2 / b + 1 / b
    det = 1 / b
    disc = np.sqrt((trace**2 - 4 * det).astype(complex))
    return float(np.max(np.abs(np.concatenate([(trace + disc) / 2, (trace - disc) / 2]))))


def _rod_fluid(xpos, v, a, drag_coef, added, m_a, out):
    """`MujocoRod.fluid_forces` in loop form for numba (the same equations, `gyroscopic` included
    when m_a > 0): xpos (n + 2, 3) all flex vertices [m], v and a (n, 3) the free vertices'
    velocities and accelerations, drag_coef (n,) [kg/m] and added (n,) [kg] per vertex cell; fills
    out (n, 3) [N]."""
    n = v.shape[0]
    ux, uz, ln, vn = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        j = i + 3 if i < n - 1 else i + 2  # flex vertex i + 2's central chord; the last edge at the tip
        dx, dz = xpos[j, 0] - xpos[i + 1, 0], xpos[j, 2] - xpos[i + 1, 2]
        ln[i] = math.hypot(dx, dz)
        ux[i], uz[i] = dx / ln[i], dz / ln[i]
        vn[i] = v[i, 0] * uz[i] - v[i, 2] * ux[i]
        drag = drag_coef[i] * abs(vn[i]) * vn[i]
        along = added[i] * (a[i, 0] * ux[i] + a[i, 2] * uz[i])
        out[i, 0] = ux[i] * along + uz[i] * drag
        out[i, 2] = uz[i] * along - ux[i] * drag
        out[i, 1] = a[i, 1] * added[i]
    if m_a == 0.0:
        return
    for i in range(n):
        hi, lo = (i + 1, i - 1) if i < n - 1 else (i, i - 1)  # chord velocity: free-vertex rows (-1: a pinned vertex)
        dvx = v[hi, 0] - (v[lo, 0] if lo >= 0 else 0.0)
        dvz = v[hi, 2] - (v[lo, 2] if lo >= 0 else 0.0)
        g = added[i] * (dvx * uz[i] - dvz * ux[i]) / ln[i]
        vt = v[i, 0] * ux[i] + v[i, 2] * uz[i]
        out[i, 0] += g * (vt * uz[i] + vn[i] * ux[i])
        out[i, 2] += g * (vn[i] * uz[i] - vt * ux[i])
    for j in range(n):  # free edge j, from vertex j + 1 (the clamp vertex for j = 0) to vertex j + 2
        ex, ez = xpos[j + 2, 0] - xpos[j + 1, 0], xpos[j + 2, 2] - xpos[j + 1, 2]
        le = math.hypot(ex, ez)
        tx, tz = ex / le, ez / le
        mx = (v[j, 0] + (v[j - 1, 0] if j > 0 else 0.0)) / 2
        mz = (v[j, 2] + (v[j - 1, 2] if j > 0 else 0.0)) / 2
        couple = -m_a * le * (mx * tz - mz * tx) * (mx * tx + mz * tz)
        px, pz = couple / le * tz, -couple / le * tx
        out[j, 0] += px
        out[j, 2] += pz
        if j > 0:
            out[j - 1, 0] -= px
            out[j - 1, 2] -= pz


def _chain_fluid(q, qd, tangent, acc, gravity, lengths, added, gauss_s, gauss_kw, force, torque):
    """`MujocoChain.fluid_loads` in loop form for numba (the same equations, in the same order): per
    link its force at the centre, force (n, 3) [N], and torque about +y, torque (n,) [N*m]; gauss_s
    (n, 3) the Gauss points' distances from the joint [m], gauss_kw (n, 3) their drag per |v_n| v_n [kg/m]."""
    phi = w = vx = vz = 0.0
    for k in range(q.shape[0]):
        ln, a = lengths[k], added[k]
        phi, w = phi + q[k], w + qd[k]
        c, s = math.cos(phi), math.sin(phi)
        vn0, vt = -s * vx - c * vz, c * vx - s * vz
        drag = couple = 0.0
        for j in range(3):
            vn = vn0 + w * gauss_s[k, j]
            f = gauss_kw[k, j] * abs(vn) * vn
            drag, couple = drag + f, couple + f * (gauss_s[k, j] - ln / 2)
        vnc = vn0 + w * gauss_s[k, 1]  # the middle Gauss point is the link centre
        g = a * w
        ft, fn = g * vnc, drag + g * vt
        tx, ty, tz = tangent[k, 0], tangent[k, 1], tangent[k, 2]
        lag = a * (acc[k] + tx * gravity[0] + ty * gravity[1] + tz * gravity[2])
        force[k, 0] = lag * tx + (ft * c - fn * s)
        force[k, 1] = lag * ty
        force[k, 2] = lag * tz - (ft * s + fn * c)
        torque[k] = couple - a * vt * vnc
        vx, vz = vx - ln * w * s, vz - ln * w * c


class _Mujoco(RodEngine):
    """Shared build/advance/contact machinery; subclasses write the XML and the per-step loads."""

    requires = ("mujoco",)
    out_of_plane = ""  # note for gravity with a y component
    batch_safe = True  # no process-wide engine state: cases may share one worker process (runner.batches)
    # capsules and the tip sphere take finger.collision_radius

    @classmethod
    def version(cls) -> str:
        import mujoco

        return mujoco.__version__

    # each finger of [[fingers]] is the single finger's model at its placement; free bodies are free joints (Grasp)
    models_several_fingers = models_free_bodies = True
    grasp = None  # the Grasp of a scenario with [[fingers]] or [[bodies]] (built in build())
    prefix = ""  # of this finger's names in the model ("f0_", ... in a Grasp)
    frame = origin = None  # a placed finger's axes (3, 3) and clamp (3,) in the world [m]; None: the world's own
    flex_id = 0  # the rod's flex in the model

    def build(self) -> None:
        import mujoco

        self.mj = mujoco
        self.grasp = None
        if self.scenario.fingers or self.scenario.bodies:
            self.grasp = Grasp(self)
            return
        self.prepare()
        self.model = self.compile(self.xml())
        self.model.opt.timestep = self.fitted_step(self.model.opt.timestep)  # output times fall on steps
        self.data = mujoco.MjData(self.model)
        self.setup()
        self.step_s = self.model.opt.timestep  # setup() may halve it for stability (still a whole number per output)
        mujoco.mj_forward(self.model, self.data)
        self.obstacle_geoms = self.obstacle_ids()

    def obstacle_ids(self) -> set:
        """The obstacles' geom ids."""
        return {self.mj.mj_name2id(self.model, self.mj.mjtObj.mjOBJ_GEOM, f"obstacle{i}")
                for i in range(len(self.scenario.obstacles))}

    def prepare(self) -> None:
        """The finger's actuation and fluid terms, before its XML is written."""
        if physics.has_out_of_plane_gravity(self.scenario):
            self.notes.append(self.out_of_plane)
        self.act, self.theta = actuation.Actuation(self.scenario), 0.0
        self.fluid = self.scenario.fluid_loads_matter
        self.m_a = physics.added_mass_per_length(self.scenario) if self.fluid else 0.0
        if not self.fluid:
            self.notes.append("air: drag and added mass left out (< 1 % of the finger's inertia); buoyancy kept")

    def place(self, placed, prefix: str) -> None:
        """Make this the finger of a Grasp at PlacedFinger `placed`, its names prefixed `prefix`; a
        finger at the single finger's own place keeps the world frame."""
        self.prefix = prefix
        frame, origin = placed.frame, np.asarray(placed.base, float)
        if not (np.array_equal(frame, np.eye(3)) and not np.any(origin)):
            self.frame, self.origin = frame, origin

    def placed_xml(self) -> str:
        """The finger's XML inside a <frame> at its placement."""
        if self.frame is None:
            return self.finger_xml()
        from scipy.spatial.transform import Rotation

        quat = Rotation.from_matrix(self.frame).as_quat(scalar_first=True)
        return (f'<frame pos="{" ".join(f"{x:.17g}" for x in self.origin)}" '
                f'quat="{" ".join(f"{x:.17g}" for x in quat)}">{self.finger_xml()}</frame>')

    def xml(self) -> str:
        raise NotImplementedError

    def finger_xml(self) -> str:
        """The finger's bodies (or flex) in its own frame, clamp at the origin along +x."""
        raise NotImplementedError

    def sensor_xml(self) -> str:
        """The finger's sensors (inside <sensor>)."""
        return ""

    def edit_spec(self, spec) -> None:
        """Changes to the parsed MjSpec that the XML cannot say."""

    def compile(self, xml: str):
        """The MjModel of the XML."""
        return self.mj.MjModel.from_xml_string(xml)

    def step_load(self, t: float) -> None:
        """load(t) of a Grasp's finger: a placed one works in its own frame (local positions read, local
        forces turned into the world)."""
        if self.frame is None:
            self.load(t)
            return
        self.localize()
        self.load(t)
        self.write_world()

    def setup(self) -> None:
        """Adjust the compiled model (masses) before the first step."""

    def load(self, t: float) -> None:
        """Write the actuator, fluid and buoyancy loads of time t [s] into the data."""
        raise NotImplementedError

    def advance(self, t_s: float) -> None:
        """Step to t_s [s], loads refreshed before every step; a blow-up raises RuntimeError."""
        if self.grasp is not None:
            self.grasp.advance(t_s)
            return
        m, d, step, load = self.model, self.data, self.mj.mj_step, self.load
        n = int(round((t_s - d.time) / m.opt.timestep))
        clock, spent = time.perf_counter, 0.0
        for _ in range(n):
            load(d.time)
            t0 = clock()
            step(m, d)
            spent += clock() - t0  # perf_counter pair in locals: ~0.3 us against a with's ~1 us
        self.engine.s += spent
        self.steps += n
        self.check_finite(t_s)

    def check_finite(self, t_s: float) -> None:
        """RuntimeError where MuJoCo's state blew up before t_s [s]."""
        d = self.data
        if d.warning[self.mj.mjtWarning.mjWARN_BADQACC].number > 0 or not np.all(np.isfinite(d.qpos)):
            raise RuntimeError(f"MuJoCo diverged before t = {t_s:g} s (bad qacc); reduce dt")

    def contact_force(self):
        """Net force of the finger on all obstacles, world frame [N]; None without obstacles.

        mj_contactForce gives the force in the contact frame, normal first; the normal points
        from geom1 to geom2 and the force acts on geom2.
        """
        if not self.obstacle_geoms:
            return None
        m, d, f6, total = self.model, self.data, np.zeros(6), np.zeros(3)
        for i in range(d.ncon):
            c = d.contact[i]
            sign = 1.0 if c.geom[1] in self.obstacle_geoms else (-1.0 if c.geom[0] in self.obstacle_geoms else 0.0)
            if sign:
                self.mj.mj_contactForce(m, d, i, f6)
                total += sign * (c.frame.reshape(3, 3).T @ f6[:3])
        return total

    def bare_step(self):
        """mj_step on this model from its initial state with the adapter's last loads frozen (no load() per step)."""
        import functools

        if self.grasp is not None:
            return None  # several fingers' loads: no one frozen set of them stands for the adapter's step
        m, d = self.model, self.data
        xfrc, qfrc = d.xfrc_applied.copy(), d.qfrc_applied.copy()
        self.mj.mj_resetData(m, d)  # the same initial state the adapter started from
        d.xfrc_applied[:], d.qfrc_applied[:] = xfrc, qfrc
        return functools.partial(self.mj.mj_step, m, d)


class MujocoRod(_Mujoco):
    """1-D flexcomp discrete elastic rod with a box section, first edge pinned inside the clamp.

    Geometry: n free edges of length l = L/n from the clamp (vertex 1, at the origin) to the tip;
    the pinned edge (vertices 0, 1) lies inside the clamp, at x in [-l, 0], so the free length is
    the finger's. MuJoCo gives every vertex the bending compliance of a full Voronoi cell l, but
    the clamp vertex's cell is half inside the clamp: left alone, the rod bends as if clamped at
    x = -l/2 (first-order error: +12.5 % gravity sag at n = 16). A spring of stiffness EI/l^3
    (EI_y/l^3 across) on the first free vertex's slide joints restores the half cell's 2 EI/l. The
    internal moment is then a couple M on the last edge (with the clamp reaction it is a uniform
    internal moment), and the tip angle is the last edge's plus half the last vertex turn.
    """

    # bench validate claims on the 90th percentile, measured on seed 1 (n = 20) at the defaults, with 25 % margin
    # with impratio 1e4 (issue 29; at 1 the held friction crept: force p90 50 % and 29 %); all met on seed 2 at 1e5
    validation_claims = claims(
        tip=dict(free_bending=2, hydrostatics=1, narrow_support=3, tip_on_face=7, frictional_tip=4, frictional_support=5),
        force=dict(narrow_support=5, tip_on_face=15, frictional_tip=11, frictional_support=20),
        traj=dict(motion_in_fluid=(7, 7)),
    )
    settings_schema = {
        "n_elements": Integer(16, "free edges along the finger (capped where spacing <= thickness)", ge=2, le=2000),
        "dt": Quantity(2e-3, "time step", units.TIME, gt=0),
        "solver": Choice("Newton", "constraint solver", SOLVERS),
        "damping_gain": Quantity(ROD_DAMPING_GAIN, "flex damping = c/EI / gain; the measured gain makes the "
                                 "first mode's damping ratio the spec's (1: MuJoCo's raw mapping)", units.NONE, gt=0),
        # 1e5: a held grasp keeps |T/N| = mu and drifts 0.002 %/s on grasp_cube_friction (1e4: 0.03 %/s, force
        # -4.82 against -4.83 %; 1e3: 0.3 %/s; 1: it creeps to the frictionless state, +75 % after 5 s), at no
        # cost in wall time (benchmarks/friction_creep.py); the claims below, measured at 1e4, hold on seed 2 at 1e5
        "impratio": Quantity(1e5, "MuJoCo's opt.impratio: friction-to-normal impedance ratio (larger: "
                             "harder friction, less slip of a held contact)", units.NONE, ge=1, le=1e6),
    }
    quick_settings = {"n_elements": 8, "dt": 4e-3}
    contract = {
        "arc": [dict(settings={"n_elements": 16, "dt": 4e-3}, scenario=dict(moment="20 mN*m", duration=2.0, interval=0.01),
                     tip=0.01, tip_position=0.02, curvature=0.03)],
        "propped": [dict(settings={"n_elements": 8}, scenario=dict(moment="1 mN*m", box=BOX_13, duration=2.0, interval=0.01),
                         force=0.02, tangential=6e-8)],  # 1e-9 N over the largest |F_z| the force bound admits
        # measured -F_z -0.8 % under R at the edge's far end (the finger rests there), |F_x| / |F_z| 0.016
        # (the tilted normal: the soft friction has crept to 0 by 1 s); +29 % every other step with the
        # pyramidal cone (docs/backends/mujoco.md)
        "propped_friction": [dict(settings={"n_elements": 8}, force=0.03, scenario=knife(duration=1.0))],
        "unshipped": dict(quick=True),
    }
    models_out_of_plane_gravity = True
    # point loads: xfrc_applied shared linearly by the two vertices around the load
    out_of_plane = ("gravity has a y component: the 3-D rod may leave the x–z plane; the actuator couple, "
                    "drag and added mass act in the x–z plane only")

    def placed_xml(self) -> str:
        """The finger's XML inside a clamp body at its placement: MuJoCo fixes a clamped rod's first material
        frame (the box section's axes) to the body holding the pinned edge, so the section turns with
        the finger. Inside a <frame> of the world body it stays the world's: a rod curling toward -y
        (its width along x) bent 0.105 rad where the single rod bends 1.34 rad (30 kPa at 0.3 s). The
        vertex bodies are the clamp body's children: their slide joints lie along the finger's axes."""
        if self.frame is None:
            return self.finger_xml()
        from scipy.spatial.transform import Rotation

        quat = Rotation.from_matrix(self.frame).as_quat(scalar_first=True)
        return (f'<body name="{self.prefix}clamp" pos="{" ".join(f"{x:.17g}" for x in self.origin)}" '
                f'quat="{" ".join(f"{x:.17g}" for x in quat)}">{self.finger_xml()}</body>')

    def max_elements(self) -> int:
        """Largest n with spacing L/n above the flex radius' diameter (MuJoCo's compile check)."""
        f = self.scenario.finger
        return int(math.ceil(f.length / (2 * f.collision_radius))) - 1

    def xml(self) -> str:
        # elliptic cone: with the pyramidal one a frictional contact across the strip's width locks the
        # edge twist into a period-2 step chatter at dt 2 ms (+29 % force every other step, measured)
        finger = self.finger_xml()
        return f"""<mujoco>{self.option_xml()}
<worldbody>{_obstacles_xml(self.scenario, self.settings["dt"])}
{finger}</worldbody></mujoco>"""

    def option_xml(self) -> str:
        s = self.settings
        g = " ".join(f"{x:.9g}" for x in self.scenario.environment.gravity)
        return f"""<option timestep="{s['dt']:.9g}" integrator="discrete" solver="{s['solver']}"
  gravity="{g}" cone="elliptic" impratio="{s['impratio']:.9g}"/>"""

    def finger_xml(self) -> str:
        s, f = self.settings, self.scenario.finger
        n = min(s["n_elements"], self.max_elements())
        if n < 2:
            raise Unsupported(f"finger too thick for a flex rod: spacing must exceed the contact thickness "
                              f"{2 * f.collision_radius:g} m, leaving fewer than 2 edges on L = {f.length:g} m")
        if n < s["n_elements"]:
            self.notes.append(f"n_elements capped at {n}: MuJoCo needs spacing > contact thickness ({2 * f.collision_radius:g} m)")
        self.n, self.l = n, f.length / n
        gain = s["damping_gain"]
        tau = f.bending_viscosity / f.bending_stiffness / gain  # stiffness-proportional [s]
        self.notes.append(f"bending damping: flex damping = c/EI / {gain:g} = {tau:.4g} s (gain {ROD_DAMPING_GAIN:g} "
                          "measured by ring-down: the first mode then has the spec's damping ratio)")
        return f"""<flexcomp name="{self.prefix}rod" type="grid" dim="1" count="{n + 2} 1 1" spacing="{self.l:.9g} {self.l:.9g} {self.l:.9g}"
  pos="{(n - 1) * self.l / 2:.9g} 0 0" radius="{f.collision_radius:.9g}" mass="{f.mass_per_length * self.l * (n + 2):.9g}">
 <elasticity young="{f.youngs_modulus:.9g}" poisson="{f.poisson_ratio:.9g}" section="box"
  sectionsize="{f.width / 2:.9g} {f.thickness / 2:.9g}" damping="{tau:.9g}"/>
 <contact contype="1" conaffinity="0" condim="1" friction="0 0 0" selfcollide="none" {_contact_softness(s["dt"])}/>
 <edge equality="true" solref="{2 * s['dt']:.9g} 1" solimp="{STIFF}"/>
 <pin id="0 1"/>
</flexcomp>"""

    def compile(self, xml: str):
        """Compile with a sphere of radius thickness/2 on the tip vertex: the box-section flex collides
        as a flat-ended prism, the shared physics has a rounded tip."""
        spec = self.mj.MjSpec.from_string(xml)
        self.edit_spec(spec)
        return spec.compile()

    def edit_spec(self, spec) -> None:
        """The tip sphere."""
        mj, f = self.mj, self.scenario.finger
        tip = spec.body(f"{self.prefix}rod_{self.n + 1}")
        tc = max(CONTACT_TIMECONST, 2 * self.settings["dt"])
        tip.add_geom(type=mj.mjtGeom.mjGEOM_SPHERE, size=[f.collision_radius, 0, 0], contype=1, conaffinity=0,
                     condim=1, friction=[0, 0, 0], density=0, solref=[tc, 1], solimp=[0.9, 0.95, 0.001, 0.5, 2])

    def setup(self) -> None:
        m, f, n, l = self.model, self.scenario.finger, self.n, self.l
        self.flex_id = self.mj.mj_name2id(m, self.mj.mjtObj.mjOBJ_FLEX, f"{self.prefix}rod")
        self.vert0 = int(m.flex_vertadr[self.flex_id])
        self.bodies = m.flex_vertbodyid[self.vert0 + 2:self.vert0 + n + 2].copy()  # free vertices 2..n+1
        self.cell = np.full(n, l)
        self.cell[-1] = l / 2  # Voronoi length of each free vertex; the tip owns half an edge
        m.body_mass[self.bodies] = (f.mass_per_length + self.m_a) * self.cell
        self.mj.mj_setConst(m, self.data)
        g = np.asarray(self.scenario.environment.gravity)
        weight = physics.net_weight_per_length(self.scenario)
        # MuJoCo weighs the body mass (finger + added mass); correct to weight minus buoyancy
        self.weight_fix = np.outer(self.cell, weight) - np.outer(m.body_mass[self.bodies], g)
        self.views(n)
        self.xfrc[:] = self.weight_fix
        self.tip_weight = self.weight_fix[-2:, ::2].ravel().tolist()
        self.point_loads = self.rod_point_loads()
        rows = {r for k, *_ in self.point_loads for r in (k - 1, k) if r >= 0}
        self.load_rows = sorted(rows - {n - 2, n - 1})  # the tip's two rows are rewritten every step anyway
        self.stiffen_clamp_cell()
        if self.fluid:
            self.notes.append("drag (normal velocity, per vertex cell) and added mass applied by hand: "
                              "flex vertex bodies get no fluid forces from MuJoCo")

    def views(self, n: int) -> None:
        """Numpy views into the MjData buffers used every step (vertex bodies and dofs are contiguous)."""
        m, d, b0 = self.model, self.data, self.bodies[0]
        assert np.all(np.diff(self.bodies) == 1), "flexcomp vertex bodies are expected contiguous"
        dof0 = m.body_dofadr[b0]
        self.world_xfrc = self.xfrc = d.xfrc_applied[b0:b0 + n, :3]
        self.world_xpos = self.xpos = d.flexvert_xpos[self.vert0:self.vert0 + n + 2]
        if self.frame is not None:  # load() reads and writes these in the finger's frame (step_load)
            self.xfrc, self.xpos = np.zeros((n, 3)), np.zeros((n + 2, 3))
            self.localize()
        self.tail = self.xpos[-3:]
        self.qvel = d.qvel[dof0:dof0 + 3 * n].reshape(n, 3)
        self.qacc = d.qacc[dof0:dof0 + 3 * n].reshape(n, 3)
        self.chord, self.fluid_out, self.flip = np.zeros((n, 2)), np.zeros((n, 3)), np.array([1.0, -1.0])
        self.drag_coef = -physics.drag_factor(self.scenario) * self.cell  # F = coef |vn| vn [N], coef < 0
        self.added = self.m_a * self.cell
        self.vert_vel = np.zeros((n + 2, 2))  # (x, z) velocities of all flex vertices; the pinned two stay 0
        self.fluid_kernel = compiled(_rod_fluid) if self.fluid else None  # None: the NumPy path of fluid_forces
        if self.fluid_kernel is not None:  # compile (or load from numba's cache) inside the timed setup
            self.fluid_kernel(self.xpos, self.qvel, self.qacc, self.drag_coef, self.added, self.m_a, self.fluid_out)

    def stiffen_clamp_cell(self) -> None:
        """Springs EI/l^3 on the first free vertex's z (and EI_y/l^3 on its y) slide: with the clamp at
        vertex 1, its turn then costs 2 EI/l per radian, the stiffness of its half cell [0, l/2]."""
        m, f, l = self.model, self.scenario.finger, self.l
        joint = m.body_jntadr[self.bodies[0]]  # slides along x, y, z
        m.jnt_stiffness[joint + 2] = f.bending_stiffness / l**3
        m.jnt_stiffness[joint + 1] = f.youngs_modulus * f.thickness * f.width**3 / 12 / l**3
        self.notes.append("clamp cell: springs on the first free vertex give its half cell's stiffness 2 EI/l "
                          "(linearised about the straight clamp: the clamp vertex turns by ~theta/2n)")

    def tip_angle(self, tail=None) -> float:
        """Tip tangent angle [rad], unwrapped: last edge angle plus half the last vertex turn.

        tail: the last three vertex positions as nested lists (read from the data when None).
        """
        (x0, _, z0), (x1, _, z1), (x2, _, z2) = self.tail.tolist() if tail is None else tail
        a = math.atan2(z1 - z2, x2 - x1)
        turn = (a - math.atan2(z0 - z1, x1 - x0) + math.pi) % (2 * math.pi) - math.pi
        tip = a + 0.5 * turn
        return tip + 2 * math.pi * round((self.theta - tip) / (2 * math.pi))

    def load(self, t: float) -> None:
        tail = self.tail.tolist()
        self.theta = theta = self.tip_angle(tail)
        (x1, _, z1), (x2, _, z2) = tail[1:]
        k = self.act.moment(t, theta) / ((x2 - x1) ** 2 + (z2 - z1) ** 2)
        fx, fz = k * (z2 - z1), k * (x1 - x2)  # couple M on the last edge, toward -z
        if self.fluid:
            np.add(self.weight_fix, self.fluid_forces(), out=self.xfrc)
            w = self.xfrc[-2:, ::2].ravel().tolist()
        else:
            w = self.tip_weight
        self.xfrc[-2:, ::2] = ((w[0] - fx, w[1] - fz), (w[2] + fx, w[3] + fz))
        if self.point_loads:
            self.add_point_loads(t)

    def rod_point_loads(self) -> list:
        """[[loads]] as (free-vertex row k - 1 of the vertex at s = k l, its share 1 - w, the share w of the
        next vertex, magnitude Ramp, direction (x, z), follower); the clamp vertex's share goes to the pin."""
        from trhbench.physics.actuation import Ramp

        out = []
        for ld in self.scenario.loads:
            u = ld.arclength / self.l
            k = min(int(u), self.n - 1)
            out.append((k, u - k, Ramp(ld.force), (ld.direction[0], ld.direction[2]), ld.kind == "follower"))
        return out

    def add_point_loads(self, t: float) -> None:
        """The point loads of time t [s] on the vertices around each; a follower's direction turns with
        its edge (from +x on the straight finger). Rows other than the tip's two are reset first."""
        xfrc, p = self.xfrc, self.xpos
        if not self.fluid:
            xfrc[self.load_rows] = self.weight_fix[self.load_rows]
        for k, w, ramp, (dx, dz), follower in self.point_loads:
            f = ramp(t)
            if follower:
                dx, dz = physics.follower_direction((dx, dz), p[k + 2, 0] - p[k + 1, 0], p[k + 2, 2] - p[k + 1, 2])
            if k > 0:  # vertex k (row k - 1); the clamp vertex (k = 0) is pinned
                xfrc[k - 1, 0] += (1 - w) * f * dx
                xfrc[k - 1, 2] += (1 - w) * f * dz
            xfrc[k, 0] += w * f * dx
            xfrc[k, 2] += w * f * dz

    def fluid_forces(self):
        """Normal drag, the lagged correction that leaves added mass on the normal only, and the added
        mass' gyroscopic forces, (n, 3) [N].

        Unit tangent u at a vertex: its central chord (the last edge at the tip); in-plane normal
        n = (u_z, -u_x) = du/dphi. m_a (a - (a.n) n) = m_a ((a.u) u + a_y y). The added mass is the
        fluid's kinetic energy 1/2 m_a v_n^2 per length (docs/physics.md): force -d/dt(m_a v_n n), of
        which body mass and the correction give -m_a (a.n) n and, since dn/dt = -phi_dot u, the rest
        is m_a phi_dot (v_t n + v_n u) per vertex cell (phi_dot from the chord's velocity); and the
        Munk couple -m_a v_n v_t per length, lumped per edge as a force pair across it.
        """
        p, u, out = self.xpos, self.chord, self.fluid_out
        if self.fluid_kernel is not None:
            self.fluid_kernel(p, self.qvel, self.qacc, self.drag_coef, self.added, self.m_a, out)
            return out
        np.subtract(p[3:, ::2], p[1:-2, ::2], out=u[:-1])
        np.subtract(p[-1, ::2], p[-2, ::2], out=u[-1])
        length = np.hypot(u[:, 0], u[:, 1])
        u /= length[:, None]
        v, a = self.qvel, self.qacc
        vn = v[:, 0] * u[:, 1] - v[:, 2] * u[:, 0]
        drag = self.drag_coef * np.abs(vn) * vn
        along = self.added * np.einsum("ij,ij->i", a[:, ::2], u)
        np.multiply(u, along[:, None], out=out[:, ::2])
        out[:, ::2] += u[:, ::-1] * (drag[:, None] * self.flip)
        np.multiply(a[:, 1], self.added, out=out[:, 1])
        if self.m_a:
            out[:, ::2] += self.gyroscopic(p[1:, ::2], u, length, v[:, ::2], vn)
        return out

    def gyroscopic(self, p, u, length, v, vn):
        """Velocity terms of the Lagrangian added mass on the free vertices, (n, 2) (x, z) [N].

        p: positions of the clamp vertex and the free ones (n + 1, 2); u, length: the vertices' unit
        chords and their lengths; v: free-vertex velocities (n, 2); vn: their normal velocities.
        """
        vv = self.vert_vel
        vv[2:] = v
        dv = np.vstack([vv[3:] - vv[1:-2], vv[-1:] - vv[-2:-1]])  # velocity of each vertex's chord
        rate = (dv[:, 0] * u[:, 1] - dv[:, 1] * u[:, 0]) / length  # phi_dot
        vt = np.einsum("ij,ij->i", v, u)
        g = self.added * rate
        force = np.column_stack([g * (vt * u[:, 1] + vn * u[:, 0]), g * (vn * u[:, 1] - vt * u[:, 0])])
        edge = p[1:] - p[:-1]  # free edges, clamp vertex first
        le = np.hypot(edge[:, 0], edge[:, 1])
        te = edge / le[:, None]
        mid = (vv[1:-1] + vv[2:]) / 2
        vne = mid[:, 0] * te[:, 1] - mid[:, 1] * te[:, 0]
        couple = -self.m_a * le * vne * np.einsum("ij,ij->i", mid, te)  # about +y [N*m]
        pair = (couple / le)[:, None] * np.column_stack([te[:, 1], -te[:, 0]])
        force += pair  # on each edge's outer vertex
        force[:-1] -= pair[1:]  # and its inner one (the clamp vertex's share goes to the pin)
        return force

    def localize(self) -> None:
        """The vertices in the placed finger's frame (its slide joints already lie along its axes)."""
        np.matmul(self.world_xpos - self.origin, self.frame, out=self.xpos)

    def write_world(self) -> None:
        """The vertex forces of load(), in the finger's frame, into the world's xfrc_applied."""
        np.matmul(self.xfrc, self.frame.T, out=self.world_xfrc)

    def observe(self) -> Observation:
        if self.grasp is not None:
            return self.grasp.observe()
        if self.frame is not None:
            self.localize()  # the tip angle reads the frame's copy, else as of the last step_load
        p = self.world_xpos[1:]
        s = np.arange(self.n + 1) * self.l
        return Observation(s, p[:, 0].copy(), p[:, 2].copy(), self.tip_angle(), self.contact_force())


class MujocoChain(_Mujoco):
    """Rigid links on hinge joints (pseudo-rigid body, joints at the cell centres).

    n joints sit at s = (i + 1/2) l, l = L/n, each with stiffness EI/l and damping c/l; the first
    half link [0, l/2] is the clamp, the last link is half as long. A uniform internal moment is a
    torque M on every joint. Contact: capsules of radius thickness/2. Fluid: the shared physics'
    quadratic drag on the local normal velocity, 3-point Gauss along each link, applied by hand
    (MuJoCo's ellipsoid model drags a link on its centre velocity and spin separately, which is not
    the strip's drag, and adds gyroscopic terms of its own ellipsoid's virtual mass); buoyancy via
    gravcomp; added mass as body mass with a lagged tangential correction.
    """

    settings_schema = {
        "n_links": Integer(10, "hinge joints (links) along the finger", ge=2, le=2000),
        "dt": Quantity(1e-3, "time step", units.TIME, gt=0),
        "solver": Choice("Newton", "constraint solver", SOLVERS),
        # discrete: the contact solve and the implicit damping share one metric (M + hD); under
        # implicitfast the contacts are solved in M, 12x the tip's real tangential mobility, and the
        # tip held far beyond Coulomb (frictional_tip force median +100 %, docs/backends/mujoco.md)
        "integrator": Choice("discrete", "integrator (joint damping implicit in all; discrete solves the "
                             "contacts in the same damped metric, the others in M alone)",
                             ("discrete", "implicitfast", "implicit")),
        # elliptic: the pyramid's soft edges slide at |T/N| 0.156-0.178 for mu 0.3 (0.22 under discrete)
        "cone": Choice("elliptic", "friction cone (MuJoCo's opt.cone)", ("pyramidal", "elliptic")),
        "noslip_iterations": Integer(0, "MuJoCo's no-slip post-solve iterations (removes the soft "
                                     "contacts' slip: held friction creeps without it)", ge=0, le=10000),
        # 1e5 (under discrete): a held grasp keeps its force flat (1: +69 % after 5 s; 100: +0.4 %/s); a held
        # edge's tangential force creeps 1 %/s at 1e4 (2 of 20 frictional_support cases not settled), 0.1 %/s at 1e5
        "impratio": Quantity(1e5, "MuJoCo's opt.impratio: friction-to-normal impedance ratio (larger: "
                             "harder friction, less slip of a held contact; elliptic cone only)", units.NONE, ge=1, le=1e6),
    }
    quick_settings = {"n_links": 6}
    contract = {
        "arc": [dict(settings={"n_links": 8}, scenario=dict(moment="20 mN*m", duration=2.0, interval=0.01),
                     tip=1e-3, tip_position=0.02, curvature=0.01)],
        "propped": [dict(settings={"n_links": 10}, scenario=dict(moment="1 mN*m", box=BOX_13, duration=2.0, interval=0.01),
                         force=0.02, tangential=6e-8)],
        # measured -1.5 % under R at the edge's far end (the finger rests there), |F_x| / |F_z| 0.31: the face
        # slid at mu during the ramp and holds it (implicitfast, pyramidal: +0.1 %, 0.013, the friction crept away)
        "propped_friction": [dict(settings={"n_links": 10}, force=0.03, scenario=knife(duration=1.0))],
        "unshipped": dict(quick=True),
    }
    # point loads: mj_applyFT at the force's point on its link, every step
    why_not = {"models_out_of_plane_gravity": "the chain's hinges turn about y only"}
    # bench validate claims on the 90th percentile, measured on seed 1 (n = 20) at the defaults, with 25 % margin;
    # the frictional families since issue 29's fix (discrete, elliptic, impratio 1e5): frictional_tip p90
    # tip 0.374 / force 3.66 %, frictional_support 1.52 / 3.93 %, all 40 settled (implicitfast, elliptic, 1e4:
    # frictional_tip force median +100 %; the old defaults: p90 46 % and 28 %, half of them not settled)
    validation_claims = claims(
        tip=dict(free_bending=0.1, hydrostatics=0.5, narrow_support=5, tip_on_face=2, frictional_tip=0.5,
                 frictional_support=2),
        force=dict(narrow_support=3, tip_on_face=3, frictional_tip=5, frictional_support=5),
        traj=dict(motion_in_fluid=(0.5, 0.5)),
    )
    friction_caveat = (
        "MuJoCo's friction is a soft constraint: a held tangential force creeps at about 0.1 %/s of itself "
        "at impratio 1e5 (1 %/s at 1e4, measured on frictional_support_1_5), so holds much longer than the "
        "scenarios' seconds drift (docs/backends/mujoco.md, issue 29)")

    def xml(self) -> str:
        finger = self.finger_xml()
        return f"""<mujoco>{self.option_xml()}
<worldbody>{_obstacles_xml(self.scenario, self.settings["dt"])}
{finger}</worldbody><sensor>{self.sensor_xml()}</sensor></mujoco>"""

    def option_xml(self) -> str:
        s = self.settings
        g = " ".join(f"{x:.9g}" for x in self.scenario.environment.gravity)
        return f"""<option timestep="{s['dt']:.9g}" integrator="{s['integrator']}" solver="{s['solver']}"
  gravity="{g}" cone="{s['cone']}" noslip_iterations="{s['noslip_iterations']}" impratio="{s['impratio']:.9g}"/>"""

    def finger_xml(self) -> str:
        n = self.n = self.settings["n_links"]
        chain = physics.staggered_chain(self.scenario.finger.length, n)
        self.l, self.lengths = chain.link, chain.lengths
        body, close = "", ""
        for i, ln in enumerate(self.lengths):
            body += self._link_xml(i, ln, self.l / 2 if i == 0 else self.l)
            close += "</body>"
        return body + close

    def sensor_xml(self) -> str:
        return "".join(f'<accelerometer site="{self.prefix}c{i}"/>' for i in range(self.n)) if self.fluid else ""

    def _link_xml(self, i: int, ln: float, offset: float) -> str:
        """Body i at its joint, `offset` [m] along the parent link; its capsule and inertia."""
        f, sc = self.scenario.finger, self.scenario
        mass = (f.mass_per_length + self.m_a) * ln
        # the added mass as a line mass m_a ln along the link (a consistent inertia, A + B >= C for any
        # m_a): m_a ln^3 / 12 about y, the strip's normal flow, and about z, which the planar chain never turns
        rot_added = self.m_a * ln**3 / 12
        iyy = f.mass_per_length * ln * (ln**2 + f.thickness**2) / 12 + rot_added
        ixx = f.mass_per_length * ln * (f.width**2 + f.thickness**2) / 12
        izz = f.mass_per_length * ln * (ln**2 + f.width**2) / 12 + rot_added
        buoy = (self.m_a + sc.environment.fluid_density * f.area) / (f.mass_per_length + self.m_a)
        p = self.prefix
        return f"""<body name="{p}link{i}" pos="{offset:.9g} 0 0" gravcomp="{buoy:.9g}">
 <joint name="{p}j{i}" type="hinge" axis="0 1 0" stiffness="{f.bending_stiffness / self.l:.9g}"
  damping="{f.bending_viscosity / self.l:.9g}"/>
 <inertial pos="{ln / 2:.9g} 0 0" mass="{mass:.9g}" diaginertia="{ixx:.9g} {iyy:.9g} {izz:.9g}"/>
 <geom type="capsule" fromto="0 0 0 {ln:.9g} 0 0" size="{f.collision_radius:.9g}" contype="1" conaffinity="0"
  condim="1" friction="0 0 0" mass="0" {_contact_softness(self.settings["dt"])}/>
 <site name="{p}c{i}" pos="{ln / 2:.9g} 0 0"/>
"""

    def views(self, n: int) -> None:
        """Numpy views into the MjData buffers used every step (link bodies are contiguous)."""
        m, d, b0, (q0, v0) = self.model, self.data, self.bodies[0], self.joint_addresses()
        assert np.all(np.diff(self.bodies) == 1), "link bodies are expected contiguous"
        self.qpos, self.qfrc = d.qpos[q0:q0 + n], d.qfrc_applied[v0:v0 + n]
        self.xfrc, self.tangent = d.xfrc_applied[b0:b0 + n, :3], d.xmat[b0:b0 + n, 0::3]  # link x axes
        self.acc = d.sensordata[self.sensor_address():].reshape(-1, 3)[:n]
        self.added = self.m_a * self.lengths
        self.qvel, self.xtrq = d.qvel[v0:v0 + n], d.xfrc_applied[b0:b0 + n, 3:]
        self.world_xfrc, self.world_xtrq, self.world_tangent = self.xfrc, self.xtrq, self.tangent
        if self.frame is not None:  # the fluid loads read and write these in the finger's frame (step_load)
            self.xfrc, self.xtrq, self.tangent = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
            self.gravity = self.frame.T @ self.gravity
        half = self.lengths[:, None] / 2
        self.gauss_s, self.gauss_w = half * (1 + GAUSS[0]), half * GAUSS[1]  # from each joint [m], weights [m]
        self.drag_k = physics.drag_factor(self.scenario)  # [kg/m^2]
        # per link: length [m], added mass [kg], and per Gauss point its distance from the joint [m],
        # drag per |v_n| v_n [kg/m] and distance from the link centre [m], as floats for fluid_loads
        self.links = [(ln, a, [(g, -self.drag_k * gw, g - ln / 2) for g, gw in zip(gs, gws)])
                      for ln, a, gs, gws in zip(self.lengths.tolist(), self.added.tolist(),
                                                self.gauss_s.tolist(), self.gauss_w.tolist())]
        self.gauss_kw = np.array([[kw for _, kw, _ in points] for _, _, points in self.links]).reshape(n, 3)
        self.fluid_kernel = compiled(_chain_fluid) if self.fluid else None  # None: the float loop of fluid_loads
        if self.fluid_kernel is not None:  # compile (or load from numba's cache) inside the timed setup
            self.fluid_loads()

    def joint_addresses(self) -> tuple[int, int]:
        """The first qpos and dof address of this finger's hinges."""
        m = self.model
        j0 = m.body_jntadr[self.bodies[0]]
        return int(m.jnt_qposadr[j0]), int(m.jnt_dofadr[j0])

    def sensor_address(self) -> int:
        """The first sensordata address of this finger's accelerometers (0 without sensors)."""
        m = self.model
        site = self.mj.mj_name2id(m, self.mj.mjtObj.mjOBJ_SITE, f"{self.prefix}c0")
        mine = np.flatnonzero((m.sensor_objid == site) & (m.sensor_objtype == self.mj.mjtObj.mjOBJ_SITE))
        return int(m.sensor_adr[mine[0]]) if mine.size else 0

    def stable_timestep(self) -> None:
        """Halve dt until every joint mode is stable: implicitfast integrates the joint damping
        implicitly but the joint springs explicitly, so an undamped stiff mode bounds dt."""
        from scipy.linalg import eigh

        m, d, f = self.model, self.data, self.scenario.finger
        self.mj.mj_forward(m, d)
        mass = np.zeros((m.nv, m.nv))
        self.mj.mj_fullM(m, d, mass)
        (_, v0), j0, n = self.joint_addresses(), m.body_jntadr[self.bodies[0]], self.n
        mass = mass[v0:v0 + n, v0:v0 + n]  # the finger's own block (another finger or a free body is another tree)
        omega = np.sqrt(np.maximum(eigh(np.diag(m.jnt_stiffness[j0:j0 + n]), mass, eigvals_only=True), 0.0))
        zeta = f.bending_viscosity / f.bending_stiffness * omega / 2  # stiffness-proportional damping
        dt, base = m.opt.timestep, m.opt.timestep
        while _spectral_radius(omega, zeta, dt) > 1 + 1e-12:
            dt /= 2
        if dt < base:
            m.opt.timestep = dt
            self.notes.append(f"dt reduced from {base:g} s to {dt:g} s: the stiffest joint mode "
                              f"({omega.max():.4g} rad/s) is unstable with explicit springs at {base:g} s")

    def setup(self) -> None:
        m, n = self.model, self.n
        self.bodies = np.array([self.mj.mj_name2id(m, self.mj.mjtObj.mjOBJ_BODY, f"{self.prefix}link{i}") for i in range(n)])
        self.stable_timestep()
        self.gravity = np.asarray(m.opt.gravity).copy()
        self.spring = None
        if self.settings["integrator"] == "discrete":
            # the joint springs stay explicit, applied in load() as under implicitfast: discrete would put
            # h^2 K into the metric (implicit springs, numerical damping of the free motion); this way the
            # contact-free step is the one implicitfast takes (fold_inflation to 1e-14 deg); bare_step freezes
            # the last spring torque with the other loads (a timing loop: the same engine work per step)
            j0 = m.body_jntadr[self.bodies[0]]
            self.spring = float(m.jnt_stiffness[j0])
            assert np.all(m.jnt_stiffness[j0:j0 + n] == self.spring), "the chain's joints share one stiffness EI/l"
            m.jnt_stiffness[j0:j0 + n] = 0.0
        self.views(n)
        self.point_loads = self.point_loads_of()
        if self.fluid:
            self.notes.append("fluid: quadratic drag on the local normal velocity (3-point Gauss per link) "
                              "applied by hand, MuJoCo's fluid model off; buoyancy by gravcomp; added mass as "
                              "body mass with a lagged tangential correction")

    def tip_angle(self) -> float:
        """Tip angle [rad]: the sum of the hinge angles (positive about +y curls toward -z)."""
        return math.fsum(self.qpos.tolist())

    def localize(self) -> None:
        """The link axes in the placed finger's frame."""
        np.matmul(self.world_tangent, self.frame, out=self.tangent)

    def write_world(self) -> None:
        """The link forces and torques of the fluid loads, in the finger's frame, into the world's xfrc_applied."""
        if self.fluid:
            np.matmul(self.xfrc, self.frame.T, out=self.world_xfrc)
            np.matmul(self.xtrq, self.frame.T, out=self.world_xtrq)

    def load(self, t: float) -> None:
        self.theta = theta = math.fsum(self.qpos.tolist())
        if self.spring is None:
            self.qfrc.fill(self.act.moment(t, theta))
        else:  # the joint springs, explicit (setup)
            np.multiply(self.qpos, -self.spring, out=self.qfrc)
            self.qfrc += self.act.moment(t, theta)
        if self.fluid:
            self.fluid_loads()
        for body, arm, ramp, (dx, dz), follower in self.point_loads:
            self.point_load(t, body, arm, ramp, dx, dz, follower)

    def point_loads_of(self):
        """Per [[loads]] force: its link body, its distance along the link from the joint [m], its
        schedule, direction (x, z) and kind; a force on the clamp's half link [0, l/2] moves nothing."""
        chain = physics.staggered_chain(self.scenario.finger.length, self.n)
        return [(int(self.bodies[c.link]), c.along, c.ramp, c.direction, c.follower)
                for c in physics.chain_loads(self.scenario, chain, self.notes)]

    def point_load(self, t, body, arm, ramp, dx, dz, follower) -> None:
        """Add one point force's generalised force to qfrc_applied (mj_applyFT at its point on the
        link, from the last step's link frame); a follower's direction turns with the link."""
        f = ramp(t)
        if not f:
            return
        d = self.data
        axis = d.xmat[body].reshape(3, 3)[:, 0]
        if follower:  # rest direction (dx, dz) in the link's (tangent, -normal) frame: rotate by the link angle
            c, s = axis[0], -axis[2]
            dx, dz = c * dx + s * dz, -s * dx + c * dz
        self.mj.mj_applyFT(self.model, d, np.array([f * dx, 0.0, f * dz]), np.zeros(3), d.xpos[body] + arm * axis,
                           body, d.qfrc_applied)

    def fluid_loads(self) -> None:
        """Write the link loads of the water: the lagged added-mass correction, the drag and the added
        mass' gyroscopic terms, as a force at each link centre and a torque about it [N, N*m], world frame.

        Correction: m_a ln (a.t) t, since added mass acts on the normal only; a.t from the
        accelerometers of the last step (local x reads (a - g).t) and t from that step's link frames;
        the chain is planar, so a - (a.n) n = (a.t) t.

        Planar chain: link k turns by phi_k = q_0 + ... + q_k about +y, tangent t = (cos, -sin) and
        normal n = dt/dphi = (-sin, -cos) in (x, z); a point s along the link from its joint moves
        with V_k + s w_k n, V_k the joint's velocity. Drag per length -k |v_n| v_n n at 3 Gauss points.
        Added mass (docs/physics.md): the fluid's kinetic energy 1/2 m_a v_n^2 per length, i.e. the
        force -d/dt(m_a v_n n) and the Munk couple -m_a v_n v_t. Body mass and the lagged correction
        give its -m_a (a.n) n; since dn/dt = -w t, the rest is m_a w (v_t n + v_n t) per length,
        integrated over the link: m_a l w (v_t n + v_nc t) at the centre (v_nc the centre's normal
        velocity) and the couple -m_a l v_t v_nc.

        Compiled (`_chain_fluid`, the same loop): engine share 0.26 -> 0.54 on underwater_drag. Without
        numba, plain floats in one loop: for the chain's few links this costs half what NumPy's per-call
        overhead does (docs/backends/mujoco.md), and it grows with the links as mj_step does.
        """
        if self.fluid_kernel is not None:
            self.fluid_kernel(self.qpos, self.qvel, self.tangent, self.acc[:, 0], self.gravity, self.lengths,
                              self.added, self.gauss_s, self.gauss_kw, self.xfrc, self.xtrq[:, 1])
            return
        q, qd = self.qpos.tolist(), self.qvel.tolist()
        frames, acc, (gx, gy, gz) = self.tangent.tolist(), self.acc[:, 0].tolist(), self.gravity.tolist()
        phi = w = vx = vz = 0.0  # running link angle, spin and joint velocity V_k (x, z)
        force, torque = [], []
        for k, (ln, a, points) in enumerate(self.links):
            phi, w = phi + q[k], w + qd[k]
            c, s = math.cos(phi), math.sin(phi)
            vn0, vt = -s * vx - c * vz, c * vx - s * vz  # V_k on the link's normal and tangent
            drag = couple = 0.0
            for gs, kw, arm in points:
                vn = vn0 + w * gs
                f = kw * abs(vn) * vn  # [N] along n
                drag, couple = drag + f, couple + f * arm
            vnc = vn0 + w * points[1][0]  # the middle Gauss point is the link centre
            g = a * w
            ft, fn = g * vnc, drag + g * vt
            tx, ty, tz = frames[k]
            lag = a * (acc[k] + tx * gx + ty * gy + tz * gz)
            force.append((lag * tx + (ft * c - fn * s), lag * ty, lag * tz - (ft * s + fn * c)))
            torque.append(couple - a * vt * vnc)
            vx, vz = vx - ln * w * s, vz - ln * w * c
        self.xfrc[:] = force
        self.xtrq[:, 1] = torque

    def observe(self) -> Observation:
        """Centreline at the cell boundaries s = k l: the clamp, the link midpoints and the tip.

        Uniform spacing, on the arc to second order; sampled at the joints instead (spacing l/2 at
        both ends) a finite-difference curvature reads +33 % at the end joints.
        """
        if self.grasp is not None:
            return self.grasp.observe()
        d, n = self.data, self.n
        last = d.xmat[self.bodies[-1]].reshape(3, 3)[:, 0]
        tip = d.xpos[self.bodies[-1]] + self.lengths[-1] * last
        clamp = [0.0, 0.0, 0.0] if self.origin is None else self.origin
        pts = np.vstack([clamp, d.xipos[self.bodies[:-1]], tip])  # xipos: link centres
        s = np.arange(n + 1) * self.l
        return Observation(s, pts[:, 0].copy(), pts[:, 2].copy(), self.tip_angle(), self.contact_force())


# ----------------------------------------------------------------------------- several fingers, free bodies


def _body_xml(index: int, body, dt: float) -> str:
    """A free body of [[bodies]]: a free joint and one geom of its shape, mass and friction (condim 1
    when frictionless), the fingers' contact softness; MuJoCo takes its inertia from the solid."""
    from scipy.spatial.transform import Rotation

    half = [s / 2 for s in body.size]
    size = {"box": half, "sphere": half[:1], "cylinder": half[:2]}[body.shape]
    pos = " ".join(f"{x:.17g}" for x in body.position)
    quat = " ".join(f"{x:.17g}" for x in Rotation.from_rotvec(body.rotation).as_quat(scalar_first=True))
    return (f'<body name="body{index}" pos="{pos}" quat="{quat}"><freejoint/>'
            f'<geom name="body{index}" type="{body.shape}" size="{" ".join(f"{x:.17g}" for x in size)}" '
            f'mass="{body.mass:.17g}" contype="1" conaffinity="1" condim="{3 if body.friction > 0 else 1}" '
            f'friction="{body.friction:.17g} 0 0" {_contact_softness(dt)} rgba=".8 .5 .3 1"/></body>')


class Grasp:
    """Placed fingers ([[fingers]]) and free bodies ([[bodies]]) in one MuJoCo model (issue 30).

    Each finger is the single finger's model: an instance of the backend's own class on that finger
    alone in its frame (`Scenario.in_finger_frame`), its XML at its placement (`placed_xml`) and its
    names prefixed; its per-step loads are the single finger's `load`, reading its
    state and writing its forces in its own frame (`step_load`). Each body is a free joint with one
    geom of its shape, mass and friction. On the bodies trhbench applies, every step, the net weight
    (gravity less buoyancy) less the support's share at mid-step (`Body.support_share`), and in a
    dense medium quadratic drag (`trhbench.physics.bodies.drag`, explicit); the added mass of
    translation is body mass (its weight taken back out). MuJoCo solves every contact: a finger on
    an obstacle, a finger on a body (the body's friction: MuJoCo takes the larger of the two geoms',
    the fingers' being 0), a body on an obstacle or another body (the larger friction). The fingers
    do not touch each other (each finger's geoms collide with no other finger's).
    """

    def __init__(self, backend: _Mujoco):
        mj, sc, cls = backend.mj, backend.scenario, type(backend)
        self.backend, self.mj, self.scenario = backend, mj, sc
        self.fingers = []
        for i, placed in enumerate(sc.all_fingers):
            local = sc.in_finger_frame(i)
            if physics.has_out_of_plane_gravity(local) and cls.models_out_of_plane_gravity is False:
                raise Unsupported(f"gravity has a component across fingers[{i}]'s bending plane "
                                  f"({cls.why_not.get('models_out_of_plane_gravity', 'a planar finger model')})")
            finger = cls(local, backend.settings)
            finger.mj = mj
            finger.place(placed, f"f{i}_")
            finger.prepare()
            self.fingers.append(finger)
        m, d = self.compile()
        for finger in self.fingers:
            finger.model, finger.data, finger.obstacle_geoms = m, d, set()
            finger.setup()
            backend.notes += [n for n in finger.notes if n not in backend.notes]
        backend.step_s = m.opt.timestep  # a chain's setup may halve it for stability
        self.setup_bodies()
        mj.mj_forward(m, d)
        self.sides = self.contact_sides()
        n = len(self.fingers)
        self.normal, self.friction, self.on_obstacles = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        self.window, self.f6 = 0, np.zeros(6)
        backend.note_adapter_physics("the bodies' net weight, support" + (", drag and added mass" if self.fluid else ""))
        if not self.fluid:
            backend.notes.append("air: the bodies' drag and added mass left out, as the fingers'")
        if n > 1:
            backend.notes.append("the fingers do not touch each other (no finger-finger contact in the model)")

    def compile(self):
        """The model of every finger, body and obstacle, its step fitted to the output interval."""
        backend, sc, dt = self.backend, self.scenario, self.backend.settings["dt"]
        parts = [_body_xml(j, b, dt) for j, b in enumerate(sc.bodies)] + [f.placed_xml() for f in self.fingers]
        sensors = "".join(f.sensor_xml() for f in self.fingers)
        xml = (f"<mujoco>{backend.option_xml()}\n<worldbody>{_obstacles_xml(sc, dt)}\n" + "\n".join(parts)
               + f"</worldbody><sensor>{sensors}</sensor></mujoco>")
        spec = self.mj.MjSpec.from_string(xml)
        for finger in self.fingers:
            finger.edit_spec(spec)
        m = backend.model = spec.compile()
        m.opt.timestep = backend.fitted_step(m.opt.timestep)
        backend.data = self.mj.MjData(m)
        return m, backend.data

    def setup_bodies(self) -> None:
        """The bodies' ids and dofs, their added mass as body mass, and the force [N] that leaves each its
        net weight: MuJoCo weighs the body mass."""
        mj, m, sc = self.mj, self.backend.model, self.scenario
        self.fluid = sc.fluid_loads_matter
        self.body_ids = [mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, f"body{j}") for j in range(len(sc.bodies))]
        self.body_dofs = [int(m.jnt_dofadr[m.body_jntadr[b]]) for b in self.body_ids]
        g = np.asarray(sc.environment.gravity, float)
        for body, b in zip(sc.bodies, self.body_ids):
            if self.fluid:
                m.body_mass[b] += solids.added_mass(body, sc)
        mj.mj_setConst(m, self.backend.data)
        self.net_weight = [solids.net_weight(body, sc) for body in sc.bodies]
        self.weighed = [m.body_mass[b] * g for b in self.body_ids]

    def contact_sides(self) -> dict:
        """{("geom" or "flex", id): ("finger", i), ("body", j) or ("obstacle",)} for every collider."""
        m, sides = self.backend.model, {}
        for i, finger in enumerate(self.fingers):
            sides.update({("geom", int(g)): ("finger", i) for g in np.flatnonzero(np.isin(m.geom_bodyid, finger.bodies))})
            if hasattr(finger, "vert0"):
                sides[("flex", finger.flex_id)] = ("finger", i)
        for j, b in enumerate(self.body_ids):
            sides.update({("geom", int(g)): ("body", j) for g in np.flatnonzero(m.geom_bodyid == b)})
        sides.update({("geom", int(g)): ("obstacle",) for g in self.backend.obstacle_ids()})
        return sides

    def advance(self, t_s: float) -> None:
        """Step to t_s [s]: each finger's loads and the bodies' before every step, each finger's contact
        forces summed after it."""
        backend, step = self.backend, self.mj.mj_step
        m, d = backend.model, backend.data
        n = int(round((t_s - d.time) / m.opt.timestep))
        half = m.opt.timestep / 2
        for tally in (self.normal, self.friction, self.on_obstacles):
            tally.fill(0.0)
        clock, spent = time.perf_counter, 0.0
        for _ in range(n):
            t = d.time
            for finger in self.fingers:
                finger.step_load(t)
            self.body_loads(t + half)  # the support's ramp at mid-step: its impulse is exact
            t0 = clock()
            step(m, d)
            spent += clock() - t0
            self.tally()
        self.window = n
        backend.engine.s += spent
        backend.steps += n
        backend.check_finite(t_s)

    def body_loads(self, t: float) -> None:
        """Net weight less the support's share at time t [s] and, in a dense medium, drag, on each body."""
        sc, d = self.scenario, self.backend.data
        for body, b, dof, weight, weighed in zip(sc.bodies, self.body_ids, self.body_dofs, self.net_weight, self.weighed):
            force = weight * (1.0 - body.support_share(t)) - weighed
            if self.fluid:
                force = force + solids.drag(body, sc, d.qvel[dof:dof + 3], d.xmat[b].reshape(3, 3))
            d.xfrc_applied[b, :3] = force

    def side(self, contact, k: int):
        """What side k of a contact belongs to (`contact_sides`), None for anything else."""
        g = int(contact.geom[k])
        return self.sides.get(("geom", g) if g >= 0 else ("flex", int(contact.flex[k])))

    def tally(self) -> None:
        """Add this step's force of each finger on the bodies (its normal and friction parts) and on
        the obstacles [N]. mj_contactForce gives it in the contact frame, normal first, on side 1."""
        m, d, f6 = self.backend.model, self.backend.data, self.f6
        for i in range(d.ncon):
            c = d.contact[i]
            a, b = self.side(c, 0), self.side(c, 1)
            if a is None or b is None or (a[0] == "finger") == (b[0] == "finger"):
                continue  # not a finger against a body or an obstacle
            finger, other, sign = (a[1], b, 1.0) if a[0] == "finger" else (b[1], a, -1.0)
            self.mj.mj_contactForce(m, d, i, f6)
            frame = c.frame.reshape(3, 3)
            normal, friction = sign * f6[0] * frame[0], sign * (f6[1:3] @ frame[1:])
            if other[0] == "body":
                self.normal[finger] += normal
                self.friction[finger] += friction
            else:
                self.on_obstacles[finger] += normal + friction

    def observe(self) -> Observation:
        """Finger 0's observation, with every finger's FingerState and every body's BodyState."""
        from scipy.spatial.transform import Rotation

        d, scale = self.backend.data, 1.0 / self.window if self.window else 0.0  # mean over the last advance()
        states = []
        for i, finger in enumerate(self.fingers):
            obs = finger.observe()
            states.append(FingerState(obs.s_m, obs.x_m, obs.z_m, obs.tip_angle_rad, self.normal[i] * scale,
                                      self.friction[i] * scale))
            if i == 0:
                first = obs
                first.contact_force_n = self.on_obstacles[0] * scale if self.scenario.obstacles else None
        first.fingers, first.bodies = states, [
            BodyState(d.xpos[b].copy(), Rotation.from_matrix(d.xmat[b].reshape(3, 3)).as_rotvec(), d.qvel[dof:dof + 3].copy())
            for b, dof in zip(self.body_ids, self.body_dofs)]
        return first
