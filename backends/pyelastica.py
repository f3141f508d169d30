"""PyElastica backend: the finger as a Cosserat rod with a rectangular section, clamped, explicit
PositionVerlet.

Frame: the rod lies along +x (d3), its normal d1 = +z (thickness) and d2 = d3 x d1 = -y, so
bending in the x–z plane is about d2 and the finger's curl toward -z is a negative rotation about
d2 (kappa[1] < 0, a local torque component [1] of -M).

What `CosseratRod.straight_rod` assumes and what is overridden: it builds a circular section
(A = pi r^2, I = pi r^4 / 4, shear factor 27/28, mass = rho pi r^2 dl). Here the b x h strip's
EI = E b h^3 / 12 (about d2), E h b^3 / 12 (about d1), torsion G beta b h^3, shear 5/6 G b h,
stretch E b h, mass mu dl and rotary inertia rho dl diag(h b^3, b h^3, h b^3 + b h^3) / 12 are
written into the rod's arrays; `radius` = h / 2 is the contact radius.

Clamp: the rod starts half an element behind the clamp (element 0 spans [-dl/2, dl/2], fixed by
OneEndFixedBC), so the first bending point is at s = dl/2 and element k's tangent is the arc's at
its centre s = k dl (staggered, second order); the tip tangent adds half an element of the last
curvature.

Kelvin–Voigt damping c dkappa/dt and the added mass are applied implicitly after PyElastica's
velocity update (a damper): the viscous bending mode's rate 4 c / (dl J) (~1e7 1/s at dl = 2.5 mm)
is far beyond any explicit step.

Contact with the boxes is a penalty on the rod as a capsule (nodes as spheres, box corners against
the element axes); PyElastica 1.0 has no rod–box contact. Details and measurements:
docs/backends/pyelastica.md.
"""
from __future__ import annotations

import numpy as np

from trhbench import model, physics, units
from trhbench.backends.base import Backend, Observation
from trhbench.fields import Integer, Quantity



def _section(finger):
    """Rectangular-section constants: area, I about d1 (width), I about d2 (thickness), torsion J."""
    b, h = finger.width, finger.thickness
    wide, thin = max(b, h), min(b, h)
    torsion = wide * thin**3 / 3 * (1 - 0.63 * thin / wide)  # Roark: J of a b x h rectangle
    return b * h, h * b**3 / 12, b * h**3 / 12, torsion


class PyElasticaRod(Backend):
    """Cosserat rod in PyElastica: box section, clamp, tip couple, penalty box contact, fluid loads."""

    requires = ("elastica",)
    quasi_static = False
    models_drag = models_added_mass = models_buoyancy = models_out_of_plane_gravity = True
    models_obstacles = models_friction = reports_contact_force = True
    models_contact_thickness = True  # the contact capsule takes finger.collision_radius
    settings_schema = {
        "n_elements": Integer(20, "rod elements (the first one half behind the clamp)", ge=4),
        "dt": Quantity(None, "time step of PositionVerlet; default cfl times the explicit limit", units.TIME, gt=0),
        "cfl": Quantity(0.5, "time step as a fraction of min(dl / sqrt(E / rho), 2 / omega of an element's rotation–shear mode)",
                        units.NONE, gt=0),
        "contact_stiffness": Quantity(1e5, "penalty stiffness of the capsule against a box", units.STIFFNESS, gt=0),
        "contact_damping_ratio": Quantity(0.5, "normal contact damping, fraction of a node's critical damping",
                                          units.NONE, ge=0),
        "slip_velocity": Quantity(1e-3, "regularisation velocity of Coulomb friction", units.VELOCITY, gt=0),
    }
    quick_settings = {"n_elements": 10}

    @classmethod
    def version(cls) -> str:
        from importlib.metadata import version

        return f"pyelastica {version('pyelastica')}"

    def build(self) -> None:
        import elastica as ea

        sc, st = self.scenario, self.settings
        f = sc.finger
        self.n = st["n_elements"]
        self.dl = f.length / (self.n - 0.5)
        self.dt = self.fitted_step(st["dt"] if st["dt"] is not None else st["cfl"] * self._explicit_limit())
        self.actuation = model.Actuation(sc)
        self.t = 0.0

        class Simulator(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping):
            pass

        self.sim = Simulator()
        self.rod = self._rod(ea)
        self.sim.append(self.rod)
        self.sim.constrain(self.rod).using(ea.OneEndFixedBC, constrained_position_idx=(0,),
                                           constrained_director_idx=(0,))
        self.loads = FingerLoads(self)
        forwarder, damper = _elastica_classes(ea)
        self.sim.add_forcing_to(self.rod).using(forwarder, target=self.loads)
        self.sim.dampen(self.rod).using(damper, target=self.loads)
        self.loads.finalize(self.rod)
        self.sim.finalize()
        self.stepper = ea.PositionVerlet()
        self.notes += self.loads.notes
        self.note_adapter_physics("the actuator couple, weight, buoyancy, drag, added mass, box contact and the "
                                  "implicit Kelvin–Voigt bending viscosity, in forcing classes PyElastica calls")
        self.notes.append(f"box section written over straight_rod's circular one; dt = {self.dt:.3g} s; actuator "
                          "as a tip couple (= uniform internal moment); Kelvin–Voigt bending viscosity implicit "
                          "on the in-plane spins")

    def _explicit_limit(self) -> float:
        """Shortest explicit time scale [s]: an element's axial wave transit dl / sqrt(E / rho), or the
        rotation–shear mode of one element, omega = sqrt(12 k G / rho) / h, whatever dl (2 / omega)."""
        f = self.scenario.finger
        g = f.youngs_modulus / (2 * (1 + f.poisson_ratio))
        axial = self.dl / np.sqrt(f.youngs_modulus / f.density)
        shear_rotation = 2 * f.thickness / np.sqrt(12 * 5 / 6 * g / f.density)
        return float(min(axial, shear_rotation))

    def _rod(self, ea):
        """Straight rod from x = -dl/2 to L along +x with the strip's section written over the circular one."""
        f = self.scenario.finger
        rod = ea.CosseratRod.straight_rod(
            self.n, np.array([-self.dl / 2, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]),
            self.n * self.dl, f.thickness / 2, f.density, youngs_modulus=f.youngs_modulus,
            shear_modulus=f.youngs_modulus / (2 * (1 + f.poisson_ratio)))
        self._box_section(rod)
        return rod

    def _box_section(self, rod) -> None:
        f = self.scenario.finger
        area, i1, i2, torsion = _section(f)
        e, g, dl = f.youngs_modulus, f.youngs_modulus / (2 * (1 + f.poisson_ratio)), self.dl
        rod.shear_matrix[:] = np.diag([5 / 6 * g * area, 5 / 6 * g * area, e * area])[:, :, None]
        rod.bend_matrix[:] = np.diag([e * i1, e * i2, g * torsion])[:, :, None]
        inertia = f.density * dl * np.diag([i1, i2, i1 + i2])
        rod.mass_second_moment_of_inertia[:] = inertia[:, :, None]
        rod.inv_mass_second_moment_of_inertia[:] = np.linalg.inv(inertia)[:, :, None]
        rod.volume[:] = area * dl
        rod.mass[:] = f.mass_per_length * dl
        rod.mass[[0, -1]] = f.mass_per_length * dl / 2
        rod.radius[:] = f.collision_radius

    # ------------------------------------------------------------------ stepping

    def advance(self, t_s: float) -> None:
        n_steps = int(round((t_s - self.t) / self.dt))
        self.loads.reset_window()
        step, sim, t, dt = self.stepper.step, self.sim, self.t, self.dt
        with self.engine:  # PyElastica's do_step, with the forcing classes it calls
            for _ in range(n_steps):
                t = step(sim, t, dt)
        if not np.all(np.isfinite(self.rod.position_collection)):
            raise RuntimeError(f"PyElastica rod blew up before t = {t_s:g} s (dt = {dt:g} s too large?)")
        self.steps += n_steps
        self.t = t_s

    # ------------------------------------------------------------------ output

    def observe(self) -> Observation:
        pos = self.rod.position_collection
        clamp = 0.5 * (pos[:, 0] + pos[:, 1])
        s = np.concatenate([[0.0], (np.arange(1, self.n + 1) - 0.5) * self.dl])
        x = np.concatenate([[clamp[0]], pos[0, 1:]])
        z = np.concatenate([[clamp[2]], pos[2, 1:]])
        force = self.loads.mean_contact_force() if self.scenario.obstacles else None
        kappa = -self.rod.kappa[1].copy()  # at the voronoi points s = dl/2, 3 dl/2, ...; toward -z positive
        return Observation(s, x, z, self.loads.tip_theta(self.rod), force, s[1:-1].copy(), kappa)

    def close(self) -> None:
        self.sim = self.rod = self.loads = None

    def straight_rod(self):
        """A new straight, unloaded CosseratRod with this backend's strip section and elements (benchmarks)."""
        import elastica as ea

        return self._rod(ea)


class FingerLoads:
    """Every per-step load of the finger: actuator tip couple, weight - buoyancy, drag, penalty box
    contact (forces), and the implicit Kelvin–Voigt and added-mass rate updates (damper)."""

    def __init__(self, backend: PyElasticaRod):
        sc, st = backend.scenario, backend.settings
        self.outside = backend.engine.outside()  # these loads are trhbench's Python, not PyElastica's step
        self.scenario, self.settings, self.dl, self.dt = sc, st, backend.dl, backend.dt
        self.actuation, self.n = backend.actuation, backend.n
        self.notes = []
        self.fluid = sc.fluid_loads_matter
        if not self.fluid:
            self.notes.append("air: drag and added mass below 1 % of the finger's loads, left out")
        if physics.has_out_of_plane_gravity(sc):
            self.notes.append("gravity's y component acts on the rod but the planar references ignore it")
        self.boxes = physics.in_plane_boxes(sc)
        if len(self.boxes) < len(sc.obstacles):
            self.notes.append("obstacles outside the finger's width ignored (never touched in plane)")
        if self.boxes:
            self.notes.append("box contact: penalty on the rod's nodes as spheres of radius h/2 "
                              f"(k = {st['contact_stiffness']:g} N/m), Coulomb friction regularised by tanh")
        if self.fluid:
            self.notes.append("drag from the nodes' velocity normal to the strip; added mass as the fluid's share "
                              "of each normal velocity change (implicit, exact per node)")
        self.contact_force_sum, self.contact_time = np.zeros(3), 0.0

    def finalize(self, rod) -> None:
        """Per-node constants from the built rod (copies: PyElastica moves its arrays at finalize)."""
        sc, st = self.scenario, self.settings
        lengths = np.full(self.n + 1, self.dl)
        lengths[[0, -1]] = self.dl / 2
        self.node_len = lengths
        self.weight = np.outer(physics.net_weight_per_length(sc), lengths)  # (3, n + 1) [N]
        self.voronoi = rod.rest_voronoi_lengths.copy()
        m_node = rod.mass.copy()
        self.c_contact = 2 * st["contact_damping_ratio"] * np.sqrt(st["contact_stiffness"] * m_node)
        ma = physics.added_mass_per_length(sc) if self.fluid else 0.0
        self.added_ratio = ma / (sc.finger.mass_per_length + ma)  # share of a normal impulse the fluid takes
        self.m_a = ma
        self.kv = self._kelvin_voigt(rod)
        self.v_before = np.zeros_like(rod.velocity_collection)
        self.contact_now = np.zeros(3)

    def _kelvin_voigt(self, rod) -> np.ndarray:
        """Implicit-Euler update matrix of the in-plane spins omega[1, 1:] under c dkappa/dt, (n-1, n-1).

        J_i dw_i/dt = m_i - m_{i-1}, m_i = c (w_{i+1} - w_i) / l_i (voronoi i between elements i, i+1),
        element 0 clamped and the tip free: (J - dt K) w_new = J w_old.
        """
        c, dt = self.scenario.finger.bending_viscosity, self.dt
        j = rod.mass_second_moment_of_inertia[1, 1, 1:]
        g = c / self.voronoi  # (n - 1,) conductance of voronoi i = 0 .. n-2 (between elements i, i+1)
        k = np.zeros((self.n - 1, self.n - 1))
        for i in range(self.n - 1):  # unknown i is element i + 1
            k[i, i] -= g[i]
            if i + 1 < self.n - 1:
                k[i, i] -= g[i + 1]
                k[i, i + 1] += g[i + 1]
                k[i + 1, i] += g[i + 1]
        return np.linalg.solve(np.diag(j) - dt * k, np.diag(j))

    def reset_window(self) -> None:
        self.contact_force_sum[:], self.contact_time = 0.0, 0.0

    # ------------------------------------------------------------------ forcing

    def tip_theta(self, rod) -> float:
        """Tip tangent angle [rad] toward -z: the rotations across the voronoi points, plus half an
        element of the last curvature (the last element's tangent is the arc's at its centre)."""
        kappa = rod.kappa[1]
        return float(-(kappa @ self.voronoi) - kappa[-1] * self.dl / 2)

    def apply_forces(self, rod, time) -> None:
        vel, pos = rod.velocity_collection, rod.position_collection
        if self.fluid:
            self.v_before[:] = vel
        force = rod.external_forces
        force += self.weight
        if self.fluid:
            force += self._drag(rod, vel)
            if self.m_a:
                force += self._gyroscopic(rod, vel)
        if self.boxes:
            contact = self._contact(pos, vel)
            force += contact
            self.contact_now = -contact.sum(axis=1)
            self.contact_force_sum += self.contact_now * self.dt
            self.contact_time += self.dt

    def apply_torques(self, rod, time) -> None:
        moment = self.actuation.moment(float(time), self.tip_theta(rod))
        rod.external_torques[1, -1] -= moment  # curl toward -z: negative about d2 = -y
        if self.fluid and self.m_a:
            rod.external_torques += self._munk_couple(rod)

    def _node_normals(self, rod) -> np.ndarray:
        """Unit d1 (the strip's face normal) at the nodes, (3, n + 1)."""
        d1 = rod.director_collection[0]  # (3, n) world components of d1 per element
        nodes = np.empty((3, self.n + 1))
        nodes[:, 1:-1] = 0.5 * (d1[:, 1:] + d1[:, :-1])
        nodes[:, 0], nodes[:, -1] = d1[:, 0], d1[:, -1]
        return nodes / np.linalg.norm(nodes, axis=0)

    def _drag(self, rod, vel) -> np.ndarray:
        """Quadratic drag from the velocity normal to the strip's face at each node [N], (3, n + 1)."""
        normal = self._node_normals(rod)
        vn = np.einsum("ij,ij->j", vel, normal)
        return normal * (physics.drag_per_length(self.scenario, vn) * self.node_len)

    def _gyroscopic(self, rod, vel) -> np.ndarray:
        """Velocity terms of the Lagrangian added mass at the nodes [N], (3, n + 1).

        The added mass is the fluid's kinetic energy 1/2 m_a v_n^2 per length (docs/physics.md): force
        -d/dt(m_a v_n n). dampen_rates gives its -m_a (a.n) n; with dn/dt = -(dt/dt . n) t the rest
        is m_a (v_t dt/dt + v_n (dt/dt . n) t) per length, dt/dt the rate of the node's unit chord.
        """
        pos = rod.position_collection
        chord = np.empty((3, self.n + 1))
        chord[:, 1:-1], chord[:, 0], chord[:, -1] = pos[:, 2:] - pos[:, :-2], pos[:, 1] - pos[:, 0], pos[:, -1] - pos[:, -2]
        rate = np.empty_like(chord)
        rate[:, 1:-1], rate[:, 0], rate[:, -1] = vel[:, 2:] - vel[:, :-2], vel[:, 1] - vel[:, 0], vel[:, -1] - vel[:, -2]
        length = np.linalg.norm(chord, axis=0)
        t = chord / length
        t_dot = (rate - t * np.einsum("ij,ij->j", rate, t)) / length
        normal = self._node_normals(rod)
        vt, vn = np.einsum("ij,ij->j", vel, t), np.einsum("ij,ij->j", vel, normal)
        return self.m_a * self.node_len * (vt * t_dot + vn * np.einsum("ij,ij->j", t_dot, normal) * t)

    def _munk_couple(self, rod) -> np.ndarray:
        """The Lagrangian added mass' Munk couple -m_a v_n v_t per length, per element in the local
        frame [N*m], (3, n); about t x n, the axis of the turn that raises phi along n = d1."""
        vel, d = rod.velocity_collection, rod.director_collection
        mid = 0.5 * (vel[:, 1:] + vel[:, :-1])
        t, normal = d[2], d[0]
        couple = -self.m_a * self.dl * np.einsum("ij,ij->j", mid, normal) * np.einsum("ij,ij->j", mid, t)
        world = couple * np.cross(t, normal, axis=0)
        return np.einsum("ijk,jk->ik", d, world)

    def _contact(self, pos, vel) -> np.ndarray:
        """Penalty contact of the rod as a capsule (radius h/2) with the boxes in x–z [N], (3, n + 1).

        A capsule's nearest feature to a convex box is a node (a sphere, against the box's signed
        distance) or, between two nodes, a box corner against the element's axis; the corner's force
        is shared by the element's two nodes linearly. Normal: k delta + c * approach speed, never
        pulling; friction: Coulomb, regularised by tanh(|v_t| / slip_velocity).
        """
        radius = self.scenario.finger.collision_radius
        out = np.zeros_like(pos)
        x, z = pos[0], pos[2]
        for box in self.boxes:
            dist, nx, nz = box.signed_distance(x, z)
            touching = dist < radius
            if touching.any():
                f = self._penalty(radius - dist, nx, nz, vel[0], vel[2], box.friction, self.c_contact) * touching
                out[0] += f[0]
                out[2] += f[1]
            if dist.min() < radius + 1.5 * self.dl:  # else no corner can reach an element's axis
                self._corner_contacts(out, x, z, vel, box, radius)
        return out

    def _corner_contacts(self, out, x, z, vel, box, radius) -> None:
        """Box corners touching an element's axis between its nodes (0 < t < 1), into `out`."""
        mu = box.friction
        ex, ez = np.diff(x), np.diff(z)
        length2 = ex * ex + ez * ez
        for kx, kz in box.corners():
            t = ((kx - x[:-1]) * ex + (kz - z[:-1]) * ez) / length2
            qx, qz = x[:-1] + t * ex - kx, z[:-1] + t * ez - kz
            dist = np.hypot(qx, qz)
            hit = (t > 0) & (t < 1) & (dist < radius)
            if not hit.any():
                continue
            i, t, dist = np.nonzero(hit)[0], t[hit], dist[hit]
            nx, nz = qx[hit] / dist, qz[hit] / dist
            vx = (1 - t) * vel[0, i] + t * vel[0, i + 1]
            vz = (1 - t) * vel[2, i] + t * vel[2, i + 1]
            c = (1 - t) * self.c_contact[i] + t * self.c_contact[i + 1]
            f = self._penalty(radius - dist, nx, nz, vx, vz, mu, c)
            for row, comp in ((0, f[0]), (2, f[1])):
                np.add.at(out[row], i, (1 - t) * comp)
                np.add.at(out[row], i + 1, t * comp)

    def _penalty(self, depth, nx, nz, vx, vz, mu, c):
        """Penalty force (fx, fz) [N] at contact points of overlap `depth` with outward normal n."""
        st = self.settings
        vn = vx * nx + vz * nz
        fn = np.maximum(st["contact_stiffness"] * depth - c * vn, 0.0)
        fx, fz = fn * nx, fn * nz
        if mu > 0:
            vtx, vtz = vx - vn * nx, vz - vn * nz
            speed = np.hypot(vtx, vtz)
            scale = mu * fn * np.tanh(speed / st["slip_velocity"]) / np.maximum(speed, 1e-12)
            fx, fz = fx - scale * vtx, fz - scale * vtz
        return np.array([fx, fz])

    # ------------------------------------------------------------------ damping

    def dampen_rates(self, rod, time) -> None:
        """Implicit Kelvin–Voigt on the in-plane spins; the fluid's share of each normal velocity change."""
        omega = rod.omega_collection
        omega[1, 1:] = self.kv @ omega[1, 1:]
        if self.fluid:
            vel = rod.velocity_collection
            normal = self._node_normals(rod)
            dv_n = np.einsum("ij,ij->j", vel - self.v_before, normal)
            vel -= normal * (self.added_ratio * dv_n)

    # ------------------------------------------------------------------ output

    def mean_contact_force(self) -> np.ndarray:
        """Mean force of the finger on the obstacles over the last advance() [N], world (x, y, z)."""
        if self.contact_time <= 0:
            return np.zeros(3)
        return self.contact_force_sum / self.contact_time


def _elastica_classes(ea):
    """PyElastica forcing and damper classes that call into a FingerLoads (built with the engine)."""

    class Forwarder(ea.NoForces):
        def __init__(self, target: FingerLoads):
            super().__init__()
            self.target = target

        def apply_forces(self, system, time=0.0) -> None:
            with self.target.outside:
                self.target.apply_forces(system, time)

        def apply_torques(self, system, time=0.0) -> None:
            with self.target.outside:
                self.target.apply_torques(system, time)

    class Damper(ea.DamperBase):
        def __init__(self, target: FingerLoads, **kwargs):
            super().__init__(**kwargs)
            self.target = target

        def dampen_rates(self, system, time) -> None:
            with self.target.outside:
                self.target.dampen_rates(system, time)

    return Forwarder, Damper
