"""MLS-MPM (Taichi) of the finger's side section: x–z plane, thickness resolved, plane stress.

The finger is a block of particles L x h (depth b along y) of fixed-corotated hyperelastic material
with plane-stress Lamé parameters, so that the small-strain bending stiffness is the beam's
EI = E b h^3 / 12 (plane strain would be 1 / (1 - nu^2) stiffer). Each particle's deformation
gradient is the finite difference of its lattice neighbours' positions (or, optionally, MPM's
integrated one). The actuator moment is an active nominal stress along the material fibre in two
outer layers, a couple with no net axial force. Bending viscosity, drag, added mass and buoyancy
act through a centreline recovered every step from the particles (bins by rest x). The clamp holds
the grid so that the velocity vanishes for x <= 0. A particle whose surface touches a box obstacle is a
Coulomb point contact, its impulse spread to the grid by its own weights (projected Gauss-Seidel); the
impulses are the contact force. A rounded tip is a cap of particles.
"""

import math
import os
import time

import numpy as np

from trhbench import physics
from trhbench.backends.base import Backend, Observation, Unsupported
from trhbench.backends.contract_cases import arc_tip_moment, knife, sink_moment
from trhbench.physics import actuation
from trhbench.reference import model
from trhbench.spec import units
from trhbench.spec.fields import Choice, Integer, Quantity

_TAICHI = {"generation": 0}  # this process's ti.init: "want" {arch, precision}, "got" arch, "generation"
MAX_BOXES = 8  # obstacles a compiled kernel holds; more raise Unsupported
BIG = 1e30  # [m] the gap of a particle touching nothing
SWEEPS = 4  # Gauss-Seidel sweeps of the particle contacts per step (warm started)
BLOCK = 64  # steps per launch in the serial schedule (the actuator is linearised in the tip angle within one)
MIN_BOX_CELLS = 2  # grid cells a box must span in x and z for its boundary nodes to hold the finger (contact = grid)


def _init_taichi(arch: str, precision: str) -> tuple[str, str]:
    """ti.init once per process (again only if arch or precision change); returns (arch got, note)."""
    import taichi as ti

    want = {"arch": arch, "precision": precision}
    note = ""
    if "want" in _TAICHI and _TAICHI["want"] != want:
        ti.reset()  # invalidates fields of earlier instances: one configuration lives at a time
        note = "taichi re-initialised (arch or precision changed in this process)"
        del _TAICHI["want"]
        _TAICHI["generation"] += 1
    if "want" not in _TAICHI:
        fp = ti.f64 if precision == "f64" else ti.f32
        ti.init(arch=ti.cuda if arch == "cuda" else ti.cpu, default_fp=fp, log_level=ti.WARN)
        got = ti.lang.impl.current_cfg().arch
        _TAICHI.update(want=want, got="cuda" if got == ti.cuda else "cpu")
    return _TAICHI["got"], note


class TaichiMpm(Backend):
    """2-D MLS-MPM (quadratic B-splines, APIC) of the finger in the x–z plane, written in Taichi."""

    requires = ("taichi",)
    quasi_static, models_out_of_plane_gravity = False, False
    models_drag = models_added_mass = models_buoyancy = True
    models_obstacles = models_friction = reports_contact_force = True
    models_square_tip = True  # finger.tip: the block's own end face, or a cap of particles (rounded)
    why_not = {"models_out_of_plane_gravity": "the model is the finger's 2-D side section (x–z)"}
    validation_subset = 5  # bench validate: the first 5 cases of each family (about 30 s a case at the defaults)
    settings_schema = {
        "cells_per_thickness": Integer(4, "grid cells across the finger thickness (dx = h / n)", ge=2, le=64),
        "particles_per_cell": Integer(3, "particles per cell along each axis", ge=1, le=4),
        "cfl": Quantity(0.5, "time step as a fraction of dx / c_p (c_p the plane-stress P-wave speed)",
                        units.NONE, gt=0, le=1),
        "active_layer": Quantity(0.25, "thickness of each of the two active layers as a fraction of the "
                                 "finger thickness", units.NONE, gt=0, le=0.5),
        "damped_degree": Integer(3, "polynomial degree of the curvature rate the bending viscosity "
                                 "acts on (higher modes get MPM's own dissipation only)", ge=0, le=8),
        "gradient": Choice("bspline", "weight gradient of the stress divergence and of the deformation "
                           "update: bspline (exact, reproduces the bending field) or mls (Taichi's "
                           "mpm99 estimate 4 w (x_i - x_p) / dx^2; 10 % soft under a body load)",
                           ("bspline", "mls")),
        "deformation": Choice("lattice", "deformation gradient of each particle: integrated (MPM's "
                              "F <- (I + dt grad v) F) or lattice (from the particle lattice's current "
                              "positions by finite differences)", ("integrated", "lattice")),
        "clamp": Choice("face", "face: grid shifted half a cell so the velocity vanishes at x <= 0; nodes: "
                        "nodes x <= 0 held (velocity nonzero up to x = 0)", ("face", "nodes")),
        "contact": Choice("particles", "box contact: particles (each surface particle touching a box is a "
                          "Coulomb point contact at the finger's surface, solved on the grid) or grid (the "
                          "nodes inside a box are held: the particles feel it up to 1.5 dx away)",
                          ("particles", "grid")),
        "schedule": Choice("auto", "kernel launches: serial (blocks of up to 64 steps per launch, one "
                           "thread), parallel (one multi-threaded launch per step) or auto (serial on the CPU, "
                           "parallel on CUDA)", ("auto", "serial", "parallel")),
        "mass_scale": Quantity(1.0, "factor on the inertia (not the weight) to take longer steps; "
                               "quasi-static scenarios only, 1 = none", units.NONE, ge=1),
        "arch": Choice("cpu", "Taichi backend; cuda falls back to cpu when absent (recorded in notes)",
                       ("cpu", "cuda")),
        "precision": Choice("auto", "floating-point precision of the fields; auto: f32, but f64 where the "
                            "fluid loads matter (f32 blew up in underwater_drag)", ("auto", "f32", "f64")),
    }
    quick_settings = {"cells_per_thickness": 2, "cfl": 0.5}
    contract = {
        # the grid clamp smears the root over half a cell dx = h / 4: shape within dx / 2 = L / 40
        "arc": [dict(settings={"cells_per_thickness": 4}, tip=0.025, shape=0.025,
                     scenario=dict(finger=dict(length=0.05, thickness=0.01), zeta=0.5, duration=0.12, interval=0.01,
                                   moment=(arc_tip_moment(math.pi / 2), 0.05)))],
        "propped": [dict(settings={"cells_per_thickness": 3}, force=0.05, tangential=0.05,
                         scenario=dict(finger=dict(length=0.06, thickness=0.006), zeta=0.5, duration=0.25,
                                       interval=0.01, moment=(sink_moment(0.003), 0.05),
                                       box=(("20 mm", "40 mm", "20 mm"), ("65 mm", "0 mm", "-13 mm"))))],
        # point contacts at the surface particles: the 2 mm edge (1.2 cells of dx = h / 3) measured -1.0 %
        # against its far end, |F_x| / |F_z| 0.26. The grid boundary refuses it (measured there: no force
        # frictionless, 0.61 R with friction)
        "propped_friction": [dict(settings={"cells_per_thickness": 3}, force=0.03, scenario=knife()),
                             dict(settings={"cells_per_thickness": 3, "contact": "grid"}, scenario=knife(),
                                  unsupported="under 2 grid cells")],
        "unshipped": dict(settings={"cells_per_thickness": 3}, note="drag"),
    }

    @classmethod
    def version(cls) -> str:
        from importlib import metadata

        return "taichi " + metadata.version("taichi")  # importing taichi would print its banner into `bench list`

    # ------------------------------------------------------------------ build
    def build(self) -> None:
        sc, st = self.scenario, self.settings
        self._check_supported()
        self.precision = st["precision"]
        if self.precision == "auto":
            self.precision = "f64" if sc.fluid_loads_matter else "f32"
        arch, note = _init_taichi(st["arch"], self.precision)
        self.arch, self.generation = arch, _TAICHI["generation"]
        self.serial = st["schedule"] == "serial" or (st["schedule"] == "auto" and arch == "cpu")
        self.notes.append(f"taichi arch {arch} (asked {st['arch']}), {self.precision} (asked {st['precision']})")
        if note:
            self.notes.append(note)
        self.act = actuation.Actuation(sc)
        self._geometry()
        self._material()
        self._fields()
        self._init_particles()
        t0 = time.perf_counter()
        self._compile()
        self.jit_s = time.perf_counter() - t0
        self._reset_state()
        self._notes()

    def _check_supported(self) -> None:
        sc, st = self.scenario, self.settings
        if st["mass_scale"] > 1 and sc.fluid_loads_matter:
            raise Unsupported("mass_scale > 1 changes the dynamics that drag and added mass act on")
        if len(physics.in_plane_boxes(sc)) > MAX_BOXES:
            raise Unsupported(f"more than {MAX_BOXES} obstacles across the finger's width")
        dx = sc.finger.thickness / st["cells_per_thickness"]
        for b in physics.in_plane_boxes(sc) if st["contact"] == "grid" else ():
            across = min(b.x_hi - b.x_lo, b.z_hi - b.z_lo)
            if across < MIN_BOX_CELLS * dx:  # measured: a 2 mm edge on a 1.67 mm grid carried no force
                raise Unsupported(f"obstacle {b.index} is {across * 1e3:.3g} mm across, under {MIN_BOX_CELLS} grid "
                                  f"cells (dx = {dx * 1e3:.3g} mm): the grid boundary cannot resolve it; "
                                  f"cells_per_thickness >= {math.ceil(MIN_BOX_CELLS * sc.finger.thickness / across)} or contact = particles would")

    def _geometry(self) -> None:
        """Grid spacing, domain, bins and particle lattice [m]."""
        f, st = self.scenario.finger, self.settings
        self.L, self.h, self.b = f.length, f.thickness, f.width
        self.dx = self.h / st["cells_per_thickness"]
        self.n_bins = max(3, int(round(self.L / self.dx)))  # centreline bins along the rest x
        ppc = st["particles_per_cell"]
        self.n_px, self.n_pz = ppc * self.n_bins, ppc * st["cells_per_thickness"]
        self.n_lattice = self.n_px * self.n_pz  # the finger's block; a rounded tip adds cap particles after it
        self._lattice()
        reach = 1.1 * self.L + 4 * self.dx  # the finger stays within its length of the clamp
        self.n0 = int(math.ceil(reach / self.dx))  # node index of the origin on both axes
        self.n_grid = 2 * self.n0 + 1
        # grid coordinates (x, z) of the world origin; with the face clamp the nodes sit at x = (k + 1/2) dx,
        # so that holding the nodes x <= dx / 2 makes the interpolated velocity vanish exactly for x <= 0
        self.origin = (self.n0 - 0.5 if st["clamp"] == "face" else float(self.n0), float(self.n0))
        self.chunk_bins = max(4, self.n_bins // 8)  # bins per P2G chunk: >= 4 cells between same colours
        self.n_chunks = -(-self.n_bins // self.chunk_bins)
        self.p_vol = (self.L / self.n_px) * (self.h / self.n_pz) * self.b  # [m^3] particle volume

    def _material(self) -> None:
        """Plane-stress Lamé parameters [Pa], masses [kg], time step [s], loads per particle."""
        sc, st, f = self.scenario, self.settings, self.scenario.finger
        E, nu = f.youngs_modulus, f.poisson_ratio
        self.mu = E / (2 * (1 + nu))
        self.lam = E * nu / (1 - nu**2)  # plane stress: sigma_yy = 0 through the width
        self.p_mass = f.density * self.p_vol * st["mass_scale"]
        c_p = math.sqrt(E / (1 - nu**2) / (f.density * st["mass_scale"]))
        interval = sc.simulation.output_interval
        self.dt = self.step_s = interval / math.ceil(interval / (st["cfl"] * self.dx / c_p))
        per_bin = self.n_lattice / self.n_bins
        self.ds = self.L / self.n_bins
        w = physics.net_weight_per_length(sc)
        self.p_weight = (w[0] * self.ds / per_bin, w[2] * self.ds / per_bin)  # [N] per particle
        self.fluid = sc.fluid_loads_matter
        self.p_added_mass = physics.added_mass_per_length(sc) * self.ds / per_bin if self.fluid else 0.0
        self.drag_k = physics.drag_factor(sc) * self.ds / per_bin
        self.c_visc = f.bending_viscosity
        self.degree = self._stable_degree(st["damped_degree"], f.mass_per_length * st["mass_scale"] * self.ds)
        self.damping = self._damping_operator(self.degree)

    def _stable_degree(self, degree: int, bin_mass: float) -> int:
        """Highest degree <= `degree` whose viscous force keeps the explicit update stable: the fastest
        decay rate lambda of the straight centreline (bins of mass `bin_mass` [kg]) with dt lambda < 1
        (the limit is 2)."""
        diff = (np.eye(self.n_bins - 1, self.n_bins, 1) - np.eye(self.n_bins - 1, self.n_bins)) / self.ds
        for d in range(degree, -1, -1):
            rate = np.linalg.eigvalsh(diff.T @ self._damping_operator(d) @ diff)[-1] / bin_mass
            if self.dt * rate < 1.0:
                return d
        raise Unsupported(f"bending viscosity c = {self.c_visc:.3g} N*m^2*s is too stiff for the explicit "
                          f"step dt = {self.dt:.3g} s even on the uniform-curvature mode")

    def _damping_operator(self, degree: int) -> np.ndarray:
        """Symmetric matrix K (n_bins - 1, n_bins - 1) [N*m*s] of the Rayleigh dissipation
        R = 1/2 c int kappa_dot^2 ds = 1/2 phi_dot^T K phi_dot, where kappa_dot is the derivative of the
        least-squares polynomial (degree + 1 in s, zero at the clamp) through the segment angle rates."""
        sigma = np.arange(1, self.n_bins) * self.ds / self.L
        powers = np.arange(1, min(degree + 1, self.n_bins - 2) + 1)
        fit = np.linalg.pinv(sigma[:, None] ** powers[None, :])
        nodes, weights = np.polynomial.legendre.leggauss(16)
        q = (nodes + 1) / 2
        slope = powers[None, :] * q[:, None] ** (powers[None, :] - 1) / self.L  # d/ds of each basis
        gram = slope.T @ (slope * (weights[:, None] / 2 * self.L))
        return self.c_visc * fit.T @ gram @ fit

    def _fields(self) -> None:
        import taichi as ti

        n, g, nb = self.n_particles, self.n_grid, self.n_bins
        vec, mat = ti.Vector.field, ti.Matrix.field
        self.x, self.v = vec(2, float, n), vec(2, float, n)
        self.C, self.F = mat(2, 2, float, n), mat(2, 2, float, n)
        self.p_bin, self.p_act = ti.field(int, n), ti.field(float, n)
        self.p_load = ti.field(float, n)  # 1 for the block's particles, 0 for a rounded tip's cap
        self.p_nbr = ti.Vector.field(8, int, n)  # lattice neighbours (see _lattice)
        self.p_nrm = ti.Vector.field(2, float, n)  # rest outward normal of a surface particle, else zero
        self.grid = vec(3, float, (g, g))  # momentum [kg*m/s] then velocity [m/s] (x, z), and mass [kg]
        self.chunk_box = ti.Vector.field(4, int, self.n_chunks)  # node range of each P2G chunk
        self.overlap = ti.field(int, ())  # 1 when same-colour particle chunks share grid nodes
        self.grid_a = vec(3, float, (g, g))  # added-mass tensor (xx, xz, zz) [kg]
        self.grid_n = vec(2, float, (g, g))  # mass gradient sum m_p grad w [kg/m]: -it points into the finger
        self.c_p, self.n_c = ti.field(int, n), ti.field(int, ())  # particles touching a box this step, count
        self.c_n, self.c_mu = vec(2, float, n), ti.field(float, n)  # their contact normal [-], friction [-]
        self.c_vmin = ti.field(float, n)  # and the least normal velocity [m/s] each may have
        self.p_gap = ti.field(float, n)  # gap [m] of each particle's centre to the box it touches (BIG: none)
        self.cell_gap, self.cell_p = ti.field(float, (g, g)), ti.field(int, (g, g))  # nearest gap, its particle
        self.p_lam = vec(2, float, n)  # normal, tangential contact impulse [N*s] of each particle's last step
        self.grid_inv = vec(3, float, (g, g))  # inverse mass tensor (xx, xz, zz) [1/kg], zero where held
        self.bin_sum = vec(4, float, nb)  # sums of x, z, vx, vz over a bin's particles
        self.bin_c, self.bin_u = vec(2, float, nb), vec(2, float, nb)  # centre [m], velocity [m/s]
        self.bin_n = vec(2, float, nb)  # unit normal (x, z)
        self.bin_f = vec(2, float, nb)  # drag + net weight per particle [N]
        self.bin_moment = ti.field(float, nb)  # actuator couple [N*m] carried by the active layers
        self.seg_rate = ti.field(float, nb)  # tangent-angle rate of each segment [rad/s]
        self.seg_g = vec(2, float, nb)  # d(segment angle rate) / d(velocity of its outer bin) [1/m]
        self.seg_torque = ti.field(float, nb)  # viscous generalised force of each segment [N*m]
        self.damp_op = ti.field(float, (nb, nb))
        self.boxes = vec(5, float, MAX_BOXES)  # x_lo, x_hi, z_lo, z_hi, friction [m, m, m, m, -]
        self.n_boxes = len(physics.in_plane_boxes(self.scenario))
        self.box_impulse = vec(2, float, ())  # momentum removed by the boxes since the last observe [N*s]
        self.bbox = ti.Vector.field(4, int, ())  # node index range touched: i_lo, i_hi, j_lo, j_hi
        self.bin_box = ti.Vector.field(4, int, nb)  # node range touched by each bin's particles
        self.col_lo, self.col_hi = ti.field(int, g), ti.field(int, g)  # node rows j touched in each column i
        self.theta = ti.field(float, ())
        self.escaped = ti.field(int, ())  # 1 once a particle left the grid (or became NaN)

    def _lattice(self) -> None:
        """Rest positions [m] and lattice neighbours of every particle. The block is n_px x n_pz particles
        (index ix * n_pz + iz); a rounded tip (finger.tip) continues the lattice beyond x = L into the
        half disc of radius h / 2 about (L, 0). nbr[p] holds the particles 1 and 2 steps away along -x, +x,
        -z, +z (-1 where there is none): the deformation gradient is their finite difference."""
        dX, dZ = self.L / self.n_px, self.h / self.n_pz
        cols = self.n_px
        if self.scenario.finger.tip == "rounded" and physics.in_plane_boxes(self.scenario):  # contact only
            cols += int(math.ceil(self.h / 2 / dX))
        ix, iz = np.meshgrid(np.arange(cols), np.arange(self.n_pz), indexing="ij")
        x0, z0 = (ix + 0.5) * dX, (iz + 0.5) * dZ - self.h / 2
        keep = (ix < self.n_px) | ((x0 - self.L) ** 2 + z0**2 <= (self.h / 2) ** 2)
        index = np.full(ix.shape, -1)
        index[keep] = np.arange(keep.sum())  # ix-major: the block first, then the cap columns
        self.rest = np.stack([x0[keep], z0[keep]], axis=1)
        self.n_particles = len(self.rest)
        padded = np.pad(index, 2, constant_values=-1)
        i, k = ix[keep] + 2, iz[keep] + 2
        self.nbr = np.stack([padded[i - 1, k], padded[i + 1, k], padded[i - 2, k], padded[i + 2, k],
                             padded[i, k - 1], padded[i, k + 1], padded[i, k - 2], padded[i, k + 2]], axis=1)

    def _init_particles(self) -> None:
        """Bins, the active-layer factor [1/m^3] (nominal stress per N*m), the loaded particles, the boxes."""
        x0, z0 = self.rest[:, 0], self.rest[:, 1]
        block = np.arange(self.n_particles) < self.n_lattice
        layer = self.settings["active_layer"] * self.h
        active = block & (np.abs(z0) > self.h / 2 - layer - 1e-12 * self.h)
        rows = np.unique(z0[active])
        # nominal stress s = M / (b sum_rows dz |z|): the two layers' forces give a couple M, no net force
        arm = self.b * np.sum((self.h / self.n_pz) * np.abs(rows))
        self.layer_rows, self.layer_arm = rows.size // 2, arm
        self.p_act.from_numpy(self._real(np.where(active, -np.sign(z0) / arm, 0.0)))
        self.p_bin.from_numpy(np.minimum((x0 / self.ds).astype(np.int32), self.n_bins - 1))
        # the cap is contact geometry: no weight, fluid load or viscous force (the reference's rod ends at L)
        self.p_load.from_numpy(self._real(block))
        self.p_nbr.from_numpy(self.nbr.astype(np.int32))
        # a particle lacking a lattice neighbour on a side is on the surface there: its rest outward normal
        missing = self.nbr[:, [0, 1, 4, 5]] < 0  # -x, +x, -z, +z
        out = missing.astype(float) @ np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
        norm = np.linalg.norm(out, axis=1, keepdims=True)
        self.p_nrm.from_numpy(self._real(np.divide(out, norm, out=np.zeros_like(out), where=norm > 0)))
        self.damp_op.from_numpy(self._real(np.pad(self.damping, ((0, 1), (0, 1)))))
        boxes = np.zeros((MAX_BOXES, 5))
        for k, b in enumerate(physics.in_plane_boxes(self.scenario)):
            boxes[k] = b.x_lo, b.x_hi, b.z_lo, b.z_hi, b.friction
        self.boxes.from_numpy(self._real(boxes))

    def _real(self, arr) -> np.ndarray:
        """`arr` in the fields' float type (no precision warnings from Taichi)."""
        return np.asarray(arr, dtype=np.float64 if self.precision == "f64" else np.float32)

    def _reset_state(self) -> None:
        """Particles at rest, straight; bins, bbox and the first tip angle computed."""
        self.x.from_numpy(self._real(self.rest))
        self._k_reset()
        self.t_step, self.steps, self.theta_now = 0, 0, 0.0
        self.force = np.zeros(3)  # [N] mean force on the boxes over the last advance() interval
        self.step_wall_s = 0.0

    def _notes(self) -> None:
        st = self.settings
        self.notes += [
            f"MLS-MPM plane stress (EI = E b h^3/12; plane strain would be {1 / (1 - self.scenario.finger.poisson_ratio**2):.3g}x stiffer), "
            f"fixed-corotated, dx = {self.dx * 1e3:.3g} mm, {st['particles_per_cell']}^2 particles per cell, "
            f"{self.n_particles} particles, dt = {self.dt:.3g} s",
            f"actuator: active nominal stress +-M / ({self.layer_arm:.3g} m^3) along the fibre in two "
            f"layers of {self.layer_rows} particle rows (h_a = {st['active_layer']:g} h), a pure couple",
            f"bending viscosity c as a Rayleigh dissipation of the centreline's curvature rate, fitted by a "
            f"degree-{self.degree} polynomial" + ("" if self.degree == st["damped_degree"] else
                                                   f" (asked {st['damped_degree']}; lowered for explicit stability)"),
            f"deformation gradient {st['deformation']}" + (" (finite differences of the particle lattice)"
                                                           if st["deformation"] == "lattice" else " (F <- (I + dt grad v) F)"),
            "clamp: " + ("velocity zero for x <= 0 (nodes x <= dx/2 held, grid shifted half a cell)"
                         if st["clamp"] == "face" else "nodes x <= 0 held"),
            f"{'serial blocks of up to ' + str(BLOCK) + ' steps per launch' if self.serial else 'one parallel launch per step'}"
            + (", actuator moment linear in the tip angle within a block" if self.serial else ""),
            f"JIT compile {self.jit_s:.2f} s (in setup)",
            f"{self.n_particles} particles",
        ]
        self.rate_note = len(self.notes) - 1
        if self.fluid:
            self.notes.append("drag, added mass (normal direction) and buoyancy from the recovered centreline")
        else:
            self.notes.append("medium below 1 % of the finger's density: drag and added mass left out, buoyancy kept")
        if st["mass_scale"] > 1:
            self.notes.append(f"mass scaling x{st['mass_scale']:g} on the inertia (weight unscaled): "
                              "quasi-static results only, dynamics slowed")
        if self.scenario.obstacles:
            self.notes.append(("contact: Coulomb point contacts at the surface particles (one per grid cell), "
                               f"{SWEEPS} Gauss-Seidel sweeps a step, warm started" if st["contact"] == "particles"
                               else "contact: nodes inside a box held (Coulomb)")
                              + "; force: the impulses, averaged over each advance() interval")
        if self.n_particles > self.n_lattice:
            self.notes.append(f"rounded tip: {self.n_particles - self.n_lattice} cap particles beyond x = L "
                              "(inertia, no weight or fluid load: the reference's rod ends at L)")

    # ------------------------------------------------------------------ kernels
    def _compile(self) -> None:
        """Define the kernels on this instance's fields and run each once (JIT, timed as setup)."""
        import taichi as ti

        self._define_kernels(ti)
        self.x.from_numpy(self._real(self.rest))
        self._k_reset()
        if self.serial:
            self._k_block(self._real(np.zeros(BLOCK)), 1, 0.0, 0.0)
        else:
            self._k_step(0.0)
        ti.sync()

    def _define_kernels(self, ti) -> None:
        x, v, C, F = self.x, self.v, self.C, self.F
        p_bin, p_act = self.p_bin, self.p_act
        grid, grid_a, grid_n, overlap, chunk_box = self.grid, self.grid_a, self.grid_n, self.overlap, self.chunk_box
        c_p, n_c, c_n, c_mu, p_lam, grid_inv = self.c_p, self.n_c, self.c_n, self.c_mu, self.p_lam, self.grid_inv
        c_vmin, p_gap, cell_gap, cell_p = self.c_vmin, self.p_gap, self.cell_gap, self.cell_p
        n_chunks, chunk_p, chunk_bins = self.n_chunks, self.chunk_bins * self.n_lattice // self.n_bins, self.chunk_bins
        bin_sum, bin_c, bin_u, bin_n, bin_f = self.bin_sum, self.bin_c, self.bin_u, self.bin_n, self.bin_f
        bin_moment, seg_rate, damp_op = self.bin_moment, self.seg_rate, self.damp_op
        seg_g, seg_torque = self.seg_g, self.seg_torque
        boxes, box_impulse, bbox, bin_box, theta = self.boxes, self.box_impulse, self.bbox, self.bin_box, self.theta
        col_lo, col_hi = self.col_lo, self.col_hi
        n_p, n_b, n_boxes, n_grid = self.n_particles, self.n_bins, self.n_boxes, self.n_grid
        origin = ti.Vector(list(self.origin))
        clamp_i = self.n0  # the last held node column: x = dx / 2 (face) or x = 0 (nodes)
        escaped, inside = self.escaped, -(self.n0 - 3) * self.dx  # [m] lowest coordinate kept
        dx, inv_dx, dt = self.dx, 1.0 / self.dx, self.dt
        mu, lam, p_mass, p_vol = self.mu, self.lam, self.p_mass, self.p_vol
        fluid, p_ma, drag_k, c_visc = self.fluid, self.p_added_mass, self.drag_k, self.c_visc
        per_bin, ds, half_h = self.n_lattice / self.n_bins, self.ds, self.h / 2
        per_bin_i, n_lat = self.n_lattice // self.n_bins, self.n_lattice
        p_load, p_nbr, p_nrm = self.p_load, self.p_nbr, self.p_nrm
        weight = ti.Vector(list(self.p_weight))
        stress_k = -dt * p_vol * 4 * inv_dx * inv_dx
        reach = 1.5 * dx  # [m] how far into a box the particles outside it touch nodes
        # contiguous particle ranges per thread: neighbours share grid nodes, so interleaved chunks contend
        share = self.n_particles / (2 * (os.cpu_count() or 1))
        chunk = 2 ** max(6, int(math.floor(math.log2(share)))) if share >= 64 else 64  # power of two
        gpu = self.arch == "cuda"
        serial = self.serial
        mls = self.settings["gradient"] == "mls"
        lattice = self.settings["deformation"] == "lattice"
        dX, dZ = self.L / self.n_px, self.h / self.n_pz
        by_particle = self.settings["contact"] == "particles"
        r_c = 0.5 * min(dX, dZ)  # [m] a particle's reach to its surface: the outer ones sit this far inside it
        half_w = 0.6 * max(dX, dZ)  # [m] half the surface a particle stands for (neighbours overlap a little)
        chunk = 128 if gpu else chunk  # a CUDA block holds at most 1024 threads

        @ti.func
        def cell(p):
            """Lower-left node of particle p's 3 x 3 stencil."""
            return ti.cast(x[p] * inv_dx + origin - 0.5, int)

        @ti.func
        def stencil(p):
            base = cell(p)
            fx = x[p] * inv_dx + origin - ti.cast(base, float)
            w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
            return base, fx, w

        @ti.func
        def grad(w, fx, i: ti.template(), j: ti.template()):
            """Gradient [1/m] of node (i, j)'s quadratic B-spline weight at the particle."""
            dw = [fx - 1.5, -2.0 * (fx - 1.0), fx - 0.5]
            return inv_dx * ti.Vector([dw[i][0] * w[j][1], w[i][0] * dw[j][1]])

        @ti.func
        def kirchhoff(p, moment):
            """Elastic (fixed-corotated) plus active Kirchhoff stress [Pa]."""
            Fp = F[p]
            r = ti.Vector([Fp[0, 0] + Fp[1, 1], Fp[1, 0] - Fp[0, 1]]).normalized()
            R = ti.Matrix([[r[0], -r[1]], [r[1], r[0]]])
            J = Fp.determinant()
            tau = 2 * mu * (Fp - R) @ Fp.transpose() + ti.Matrix.identity(float, 2) * lam * (J - 1) * J
            fibre = ti.Vector([Fp[0, 0], Fp[1, 0]])
            return tau + (p_act[p] * moment / fibre.norm()) * fibre.outer_product(fibre)

        @ti.func
        def added_mass(k):
            nk = bin_n[k]
            return p_ma * nk.outer_product(nk)

        @ti.func
        def touch(p):
            """The box nearest particle p within a gap of 2 r_c: the contact's outward normal [-] (zero:
            none), the box's friction coefficient and the gap [m] of the particle's centre (its surface
            touches at r_c). On a face the particle is a disc of radius r_c. A box corner (a sharp edge in 3-D) meets the finger's
            surface: a surface particle stands for a flat piece of it, r_c outside the particle and
            half_w to each side, and the contact pushes along the finger's inward normal there where that
            lies in the corner's quadrant (between discs a corner would slip r_c into the finger)."""
            xp = x[p]
            best, nrm, fr = 2 * r_c, ti.Vector([0.0, 0.0]), 0.0
            for q in range(n_boxes):
                bx = boxes[q]
                d = xp - ti.Vector([ti.min(ti.max(xp[0], bx[0]), bx[1]), ti.min(ti.max(xp[1], bx[2]), bx[3])])
                gap = d.norm()
                if gap < 2 * r_c + half_w:  # neither a face nor a corner is in reach beyond
                    n = ti.Vector([0.0, 0.0])
                    if gap > 0:
                        n = d / gap
                    else:  # the centre is inside: the nearest face, at a negative gap
                        depth, n = nearest_face(face_gaps(bx, xp))
                        gap = -depth
                    Np = p_nrm[p]
                    if Np.norm_sqr() > 0:
                        Fp = F[p]  # the finger's inward normal -F^-T N (up to det F > 0)
                        inward = -ti.Vector([Fp[1, 1] * Np[0] - Fp[1, 0] * Np[1],
                                             Fp[0, 0] * Np[1] - Fp[0, 1] * Np[0]]).normalized()
                        along = ti.Vector([-inward[1], inward[0]])
                        for k in range(4):  # corners: -x -z, -x +z, +x -z, +x +z (a runtime loop compiles small)
                            cx, cz = k // 2, k % 2
                            if inward[0] * (2 * cx - 1) >= 0 and inward[1] * (2 * cz - 1) >= 0:
                                rel = xp - ti.Vector([ti.select(cx == 0, bx[0], bx[1]), ti.select(cz == 0, bx[2], bx[3])])
                                height = rel.dot(inward)  # of the particle above the corner
                                if -r_c < height < 2 * r_c and ti.abs(rel.dot(along)) < half_w:
                                    gap, n = height, inward
                    if gap < best:
                        best, nrm, fr = gap, n, bx[4]
            return nrm, fr, best

        @ti.func
        def scatter(p, shared):
            """P2G of particle p; `shared`: another thread may write the same nodes (atomics)."""
            base, fx, w = stencil(p)
            k = p_bin[p]
            M = p_mass * ti.Matrix.identity(float, 2)
            if ti.static(fluid):
                M += p_load[p] * added_mass(k)
            tau = kirchhoff(p, bin_moment[k])
            affine = M @ C[p]
            if ti.static(mls):
                affine += stress_k * tau
            mom = M @ v[p] + dt * p_load[p] * bin_f[k]
            for i, j in ti.static(ti.ndrange(3, 3)):
                off = ti.Vector([i, j])
                wt = w[i][0] * w[j][1]
                val = wt * (mom + affine @ ((off - fx) * dx))
                gw = grad(w, fx, i, j)
                if ti.static(not mls):
                    val -= dt * p_vol * tau @ gw
                add(grid, base + off, ti.Vector([val[0], val[1], wt * p_mass]), shared)
                if ti.static(n_boxes > 0 and not by_particle):
                    add(grid_n, base + off, p_mass * gw, shared)
                if ti.static(fluid):
                    Ma = p_load[p] * added_mass(k)
                    add(grid_a, base + off, wt * ti.Vector([Ma[0, 0], Ma[0, 1], Ma[1, 1]]), shared)

        @ti.func
        def add(field: ti.template(), I, val, shared):
            if shared:
                field[I] += val
            else:
                field[I] = field[I] + val  # plain add: no other thread touches this node now

        @ti.func
        def p2g():
            """Two colours of particle chunks; chunks of one colour are >= 4 cells apart along the finger,
            so they share no node unless the finger folds onto itself (then `overlap` asks for atomics)."""
            if ti.static(gpu):  # thousands of GPU threads: one particle each, atomic adds
                for p in range(n_p):
                    scatter(p, True)
            elif ti.static(serial):  # one thread: nothing is shared
                for p in range(n_p):
                    scatter(p, False)
            else:
                shared = overlap[None]
                for colour in ti.static(range(2)):
                    ti.loop_config(block_dim=1)
                    for c in range((n_chunks - colour + 1) // 2):
                        first = (2 * c + colour) * chunk_p
                        last = ti.min(first + chunk_p, n_lat)
                        if last == n_lat:  # the last chunk also scatters the cap behind the block
                            last = n_p
                        for p in range(first, last):
                            scatter(p, shared)

        @ti.func
        def face_gaps(bx, pt):
            """Distances [m] of a point inside box bx to its faces x_lo, x_hi, z_lo, z_hi."""
            return ti.Vector([pt[0] - bx[0], bx[1] - pt[0], pt[1] - bx[2], bx[3] - pt[1]])

        @ti.func
        def nearest_face(gaps):
            """The smallest of the four face gaps and that face's outward normal (the first of equals)."""
            nearest = 0
            for f in ti.static(range(1, 4)):
                if gaps[f] < gaps[nearest]:
                    nearest = f
            nrm = ti.Vector([ti.select(nearest == 0, -1.0, ti.select(nearest == 1, 1.0, 0.0)),
                             ti.select(nearest == 2, -1.0, ti.select(nearest == 3, 1.0, 0.0))])
            return gaps[nearest], nrm

        @ti.func
        def contact_normal(bx, node, toward):
            """Outward normal [-] of box bx that the node's contact pushes along. Among the faces within
            the B-spline reach (1.5 dx) of the node, the one most aligned with `toward` (unit, from the
            node into the finger); at a corner of two such faces, `toward` itself where it lies in their
            normal quadrant (a convex edge pushes along the finger's normal). Without a direction or a
            face in reach: the nearest face."""
            gaps = face_gaps(bx, node)
            normals = ti.Matrix([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
            _gap, nrm = nearest_face(gaps)
            if toward.norm_sqr() > 0:
                best = -2.0
                for f in ti.static(range(4)):
                    nf = ti.Vector([normals[f, 0], normals[f, 1]])
                    if gaps[f] < reach and nf.dot(toward) > best:
                        best, nrm = nf.dot(toward), nf
                for fx_ in ti.static(range(2)):
                    for fz_ in ti.static(range(2, 4)):
                        if gaps[fx_] < reach and gaps[fz_] < reach:
                            if toward[0] * normals[fx_, 0] >= 0 and toward[1] * normals[fz_, 1] >= 0:
                                nrm = toward
            return nrm

        @ti.func
        def box_project(node, vel, Mg, toward):
            """Coulomb-friction boundary of the boxes on one node of mass tensor Mg [kg]: the impulse on
            the node lies in the friction cone about the contact normal (with added mass, Mg is
            anisotropic, so a purely normal velocity change would need a tangential push); returns the
            new velocity."""
            out = vel
            for q in range(n_boxes):
                bx = boxes[q]
                if bx[0] <= node[0] <= bx[1] and bx[2] <= node[1] <= bx[3]:
                    out = cone(out, Mg, contact_normal(bx, node, toward), bx[4])
            return out

        @ti.func
        def cone(vel, Mg, nrm, fr):
            """New velocity of a node of mass tensor Mg [kg] moving at vel into a boundary of outward normal
            nrm, friction fr: the impulse lies in the friction cone (with added mass, Mg is anisotropic,
            so a purely normal velocity change would need a tangential push)."""
            out = vel
            vn = vel.dot(nrm)
            if vn < 0:
                tng = ti.Vector([-nrm[1], nrm[0]])
                Minv = (Mg / Mg[0, 0]).inverse() / Mg[0, 0]  # det(Mg) = m^2 underflows f32 at small m
                J = -(Mg @ vel)  # the impulse that stops the node (sticking)
                jt = J.dot(tng)
                if ti.abs(jt) > fr * J.dot(nrm):  # outside the cone: slide, |J_t| = mu J_n
                    d = nrm + fr * ti.math.sign(jt) * tng
                    J = (-vn / nrm.dot(Minv @ d)) * d
                out = vel + Minv @ J
            return out

        @ti.func
        def grid_update():
            """Velocities of the nodes the particles touch (each column's band of rows), clamp, boxes."""
            for i in range(bbox[None][0], bbox[None][1] + 1):
                for j in range(col_lo[i], col_hi[i] + 1):
                    I = ti.Vector([i, j])
                    m = grid[I][2]
                    if m > 0:
                        mom = ti.Vector([grid[I][0], grid[I][1]])
                        vel = mom / m
                        Mg = m * ti.Matrix.identity(float, 2)
                        if ti.static(fluid):
                            a = grid_a[I]
                            Mg = ti.Matrix([[m + a[0], a[1]], [a[1], m + a[2]]])
                            vel = Mg.inverse() @ mom
                        node = (I - origin) * dx
                        held = I[0] <= clamp_i and ti.abs(node[1]) <= half_h + dx
                        if held:
                            vel = ti.Vector([0.0, 0.0])  # clamp
                        if ti.static(n_boxes > 0 and not by_particle):
                            g = grid_n[I]
                            toward = ti.Vector([0.0, 0.0])
                            if g.norm() > 1e-6 * m * inv_dx:
                                toward = -g.normalized()
                            new = box_project(node, vel, Mg, toward)
                            if (new - vel).norm_sqr() > 0:
                                box_impulse[None] += Mg @ (vel - new)
                            vel = new
                        if I[0] < 2 or I[0] > n_grid - 3 or I[1] < 2 or I[1] > n_grid - 3:
                            vel = ti.Vector([0.0, 0.0])  # domain wall, never reached by the finger
                            held = True
                        grid[I] = ti.Vector([vel[0], vel[1], m])
                        if ti.static(n_boxes > 0 and by_particle):  # for the particle contacts
                            inv = ti.Vector([1.0 / m, 0.0, 1.0 / m])
                            if ti.static(fluid):
                                Minv = (Mg / Mg[0, 0]).inverse() / Mg[0, 0]  # det = m^2 underflows f32 at small m
                                inv = ti.Vector([Minv[0, 0], Minv[0, 1], Minv[1, 1]])
                            if held:
                                inv = ti.Vector([0.0, 0.0, 0.0])
                            grid_inv[I] = inv

        @ti.func
        def node_minv(I):
            """Inverse mass tensor [1/kg] of node I (grid_update's); zero where it is empty or held."""
            a = grid_inv[I]
            return ti.Matrix([[a[0], a[1]], [a[1], a[2]]])

        @ti.func
        def spline(f, i):
            """Quadratic B-spline weight of stencil node i (0, 1, 2) at fractional coordinate f."""
            out = 0.5 * (f - 0.5) ** 2
            if i == 0:
                out = 0.5 * (1.5 - f) ** 2
            elif i == 1:
                out = 0.75 - (f - 1.0) ** 2
            return out

        @ti.func
        def probe(p, n, t):
            """Velocity [m/s] G2P would give particle p, and its mobility [1/kg] along n and t: the
            velocity change per unit impulse applied at p through its weights; the weight on its free
            nodes (an impulse's share on held nodes moves nothing). Runtime loops: a small kernel to compile."""
            base, fx, _w = stencil(p)
            vp = ti.Vector([0.0, 0.0])
            kn, kt, wf = 0.0, 0.0, 0.0
            for i in range(3):
                for j in range(3):
                    I = base + ti.Vector([i, j])
                    wt = spline(fx[0], i) * spline(fx[1], j)
                    g = grid[I]
                    vp += wt * ti.Vector([g[0], g[1]])
                    Minv = node_minv(I)
                    kn += wt * wt * n.dot(Minv @ n)
                    kt += wt * wt * t.dot(Minv @ t)
                    if Minv[0, 0] > 0:
                        wf += wt
            return vp, kn, kt, wf

        @ti.func
        def push(p, imp):
            """Impulse imp [N*s] at particle p onto its nodes' velocities, spread by its weights."""
            base, fx, _w = stencil(p)
            for i in range(3):
                for j in range(3):
                    I = base + ti.Vector([i, j])
                    dv = spline(fx[0], i) * spline(fx[1], j) * (node_minv(I) @ imp)
                    g = grid[I]
                    grid[I] = ti.Vector([g[0] + dv[0], g[1] + dv[1], g[2]])

        @ti.func
        def particle_contacts():
            """Coulomb contact of the particles touching a box, each a point constraint on the velocity
            G2P gives it (v.n >= 0, |J_t| <= mu J_n), solved by projected Gauss-Seidel on the grid, warm
            started from each particle's impulse of the step before. Acting through its own weights, a
            particle's impulse is a point force: the neighbours it shares nodes with stay free to approach
            the box until they touch it (a wall on all its nodes would hold a rolling tip)."""
            n_c[None] = 0
            if ti.static(not serial and not gpu):
                ti.loop_config(serialize=True)
            for p in range(n_p):
                nrm, fr, gap = touch(p)
                p_gap[p] = BIG
                if nrm.norm_sqr() > 0:
                    base = cell(p)
                    p_gap[p], c_n[p], c_mu[p] = gap, nrm, fr
                    ti.atomic_min(cell_gap[base], gap)
            # one contact per grid cell, its particle nearest the box: a row of particles on a face (three
            # to a cell) would over-determine the nodes, and the split of their impulses would drift
            if ti.static(not serial and not gpu):
                ti.loop_config(serialize=True)
            for p in range(n_p):
                base = cell(p)
                if p_gap[p] < BIG and p_gap[p] <= cell_gap[base] + 0.1 * r_c:
                    ti.atomic_min(cell_p[base], p)  # the first in lattice order: a regular row on a face
            if ti.static(not serial and not gpu):
                ti.loop_config(serialize=True)  # the list in particle order: results do not depend on threads
            for p in range(n_p):
                base = cell(p)
                if p_gap[p] < BIG and cell_p[base] == p:
                    k = ti.atomic_add(n_c[None], 1)
                    c_p[k] = p
                    gap = p_gap[p]
                    # the least normal velocity: closing at most the gap to its surface in one step (a
                    # speculative contact: no flicker at the threshold), none into an overlap
                    c_vmin[k] = ti.min(0.0, (r_c - gap) / dt)
                else:
                    p_lam[p] = ti.Vector([0.0, 0.0])
            for _ in range(1):  # one thread: Gauss-Seidel sweeps, the first re-applying last step's impulses
                for sweep in range(SWEEPS + 1):
                    for c in range(n_c[None]):
                        p = c_p[c]
                        n, mu_c = c_n[p], c_mu[p]
                        t = ti.Vector([-n[1], n[0]])
                        lam = p_lam[p]
                        new = ti.Vector([lam[0], ti.min(ti.max(lam[1], -mu_c * lam[0]), mu_c * lam[0])])
                        imp = new
                        if sweep > 0:
                            vp, kn, kt, _wf = probe(p, n, t)
                            if kn > 0:  # (zero: every node of p held by the clamp)
                                new[0] = ti.max(0.0, lam[0] + (c_vmin[c] - vp.dot(n)) / kn)
                                new[1] = ti.min(ti.max(lam[1] - vp.dot(t) / kt, -mu_c * new[0]), mu_c * new[0])
                            imp = new - lam
                        push(p, imp[0] * n + imp[1] * t)
                        p_lam[p] = new
                for c in range(n_c[None]):  # the momentum the impulses gave the free nodes
                    p = c_p[c]
                    n = c_n[p]
                    t = ti.Vector([-n[1], n[0]])
                    _vp, _kn, _kt, wf = probe(p, n, t)
                    box_impulse[None] -= wf * (p_lam[p][0] * n + p_lam[p][1] * t)

        @ti.func
        def clear_grid():
            """Zero the nodes this step's P2G writes: exactly the band that grid_update and G2P read."""
            for i in range(bbox[None][0], bbox[None][1] + 1):
                for j in range(col_lo[i], col_hi[i] + 1):
                    I = ti.Vector([i, j])
                    grid[I] = ti.Vector([0.0, 0.0, 0.0])
                    if ti.static(n_boxes > 0):
                        grid_n[I] = ti.Vector([0.0, 0.0])
                        cell_gap[I], cell_p[I] = BIG, n_p
                    if ti.static(fluid):
                        grid_a[I] = ti.Vector([0.0, 0.0, 0.0])

        @ti.func
        def g2p():
            if ti.static(not serial):
                ti.loop_config(block_dim=chunk)
            for p in range(n_p):
                base, fx, w = stencil(p)
                new_v = ti.Vector.zero(float, 2)
                new_C = ti.Matrix.zero(float, 2, 2)
                grad_v = ti.Matrix.zero(float, 2, 2)
                for i, j in ti.static(ti.ndrange(3, 3)):
                    off = ti.Vector([i, j])
                    wt = w[i][0] * w[j][1]
                    g = grid[base + off]
                    g_v = ti.Vector([g[0], g[1]])
                    new_v += wt * g_v
                    new_C += 4 * inv_dx * wt * g_v.outer_product(off - fx)
                    if ti.static(not mls and not lattice):
                        grad_v += g_v.outer_product(grad(w, fx, i, j))
                if ti.static(mls):
                    grad_v = new_C
                v[p], C[p] = new_v, new_C
                if ti.static(not lattice):
                    F[p] = (ti.Matrix.identity(float, 2) + dt * grad_v) @ F[p]
                x[p] += dt * new_v
                xp = x[p]
                if not (inside < xp[0] < -inside and inside < xp[1] < -inside):  # also catches NaN
                    x[p] = ti.Vector([0.0, 0.0])  # keeps grid indices valid; advance() raises
                    escaped[None] = 1

        @ti.func
        def diff(p, a: ti.template(), h):
            """d x / d X [-] at particle p along lattice axis a (0: x, 1: z; spacing h [m]): central, else
            second-order one-sided, else first-order; the rest direction where p has no neighbour on it."""
            m1, p1, m2, p2 = p_nbr[p][4 * a], p_nbr[p][4 * a + 1], p_nbr[p][4 * a + 2], p_nbr[p][4 * a + 3]
            out = ti.Vector([1.0 - a, ti.cast(a, float)])
            if m1 >= 0 and p1 >= 0:
                out = (x[p1] - x[m1]) / (2 * h)
            elif p1 >= 0 and p2 >= 0:
                out = (-3.0 * x[p] + 4.0 * x[p1] - x[p2]) / (2 * h)
            elif m1 >= 0 and m2 >= 0:
                out = (3.0 * x[p] - 4.0 * x[m1] + x[m2]) / (2 * h)
            elif p1 >= 0:
                out = (x[p1] - x[p]) / h
            elif m1 >= 0:
                out = (x[p] - x[m1]) / h
            return out

        @ti.func
        def lattice_F():
            for p in range(n_p):
                F[p] = ti.Matrix.cols([diff(p, 0, dX), diff(p, 1, dZ)])

        @ti.func
        def gather():
            """Bin sums and node range of each bin (its particles are contiguous: no atomics)."""
            for k in range(n_b):
                acc = ti.Vector([0.0, 0.0, 0.0, 0.0])
                lo = ti.Vector([n_grid, n_grid])
                hi = ti.Vector([-1, -1])
                for q in range(per_bin_i):
                    p = k * per_bin_i + q
                    acc += ti.Vector([x[p][0], x[p][1], v[p][0], v[p][1]])
                    base = cell(p)
                    lo = ti.min(lo, base)
                    hi = ti.max(hi, base + 2)
                if k == n_b - 1:  # the cap's nodes belong to the last bin's band
                    for p in range(n_lat, n_p):
                        base = cell(p)
                        lo = ti.min(lo, base)
                        hi = ti.max(hi, base + 2)
                bin_sum[k] = acc
                bin_box[k] = ti.Vector([lo[0], hi[0], lo[1], hi[1]])

        @ti.func
        def meets(a, b):
            """Node ranges (i_lo, i_hi, j_lo, j_hi) intersect."""
            return (a[0] <= b[1]) & (b[0] <= a[1]) & (a[2] <= b[3]) & (b[2] <= a[3])

        @ti.func
        def bins(moment):
            """Centreline from the bin sums: tip angle, normals, loads and the active couple per bin."""
            gather()
            for _ in range(1):  # serial: a scan along the centreline
                box = ti.Vector([n_grid, -1, n_grid, -1])
                for k in range(n_b):
                    bin_c[k] = ti.Vector([bin_sum[k][0], bin_sum[k][1]]) / per_bin
                    bin_u[k] = ti.Vector([bin_sum[k][2], bin_sum[k][3]]) / per_bin
                    bk = bin_box[k]
                    box = ti.Vector([ti.min(box[0], bk[0]), ti.max(box[1], bk[1]),
                                     ti.min(box[2], bk[2]), ti.max(box[3], bk[3])])
                bbox[None] = box
                # per column the rows the bins' stencils reach: the finger's band, not its bounding box
                for i in range(box[0], box[1] + 1):
                    col_lo[i], col_hi[i] = n_grid, -1
                for k in range(n_b):
                    bk = bin_box[k]
                    for i in range(bk[0], bk[1] + 1):
                        col_lo[i] = ti.min(col_lo[i], bk[2])
                        col_hi[i] = ti.max(col_hi[i], bk[3])
                if ti.static(not serial and not gpu):  # only the two-colour P2G reads `overlap`
                    overlap[None] = 0
                    for c in range(n_chunks):
                        cb = ti.Vector([n_grid, -1, n_grid, -1])
                        for k in range(c * chunk_bins, ti.min((c + 1) * chunk_bins, n_b)):
                            cb = ti.Vector([ti.min(cb[0], bin_box[k][0]), ti.max(cb[1], bin_box[k][1]),
                                            ti.min(cb[2], bin_box[k][2]), ti.max(cb[3], bin_box[k][3])])
                        chunk_box[c] = cb
                    for k1 in range(n_b):  # same-colour chunks sharing nodes: bins against chunk boxes first
                        c1 = k1 // chunk_bins
                        c2 = c1 + 2
                        while c2 < n_chunks:
                            if meets(bin_box[k1], chunk_box[c2]):
                                for k2 in range(c2 * chunk_bins, ti.min((c2 + 1) * chunk_bins, n_b)):
                                    if meets(bin_box[k1], bin_box[k2]):
                                        overlap[None] = 1
                            c2 += 2
                d0 = bin_c[1] - bin_c[0]
                phi = ti.atan2(-d0[1], d0[0])
                phi_prev = phi
                for k in range(n_b - 1):
                    d = bin_c[k + 1] - bin_c[k]
                    dv = bin_u[k + 1] - bin_u[k]
                    if k > 0:
                        e = bin_c[k] - bin_c[k - 1]
                        phi_prev = phi
                        phi += ti.atan2(e[0] * (-d[1]) - (-e[1]) * d[0], e.dot(d))
                    seg_g[k] = ti.Vector([d[1], -d[0]]) / d.norm_sqr()
                    seg_rate[k] = seg_g[k].dot(dv)
                    mid = 0.5 * (phi + phi_prev)  # bin k's tangent: mean of its two segments
                    bin_n[k] = ti.Vector([ti.sin(mid), ti.cos(mid)])
                bin_n[n_b - 1] = ti.Vector([ti.sin(phi), ti.cos(phi)])
                theta[None] = 2 * phi - phi_prev  # tangent at s = L, extrapolated linearly
            for k in range(n_b - 1):
                torque = 0.0
                for j in range(n_b - 1):
                    torque += damp_op[k, j] * seg_rate[j]
                if ti.static(fluid):
                    # added mass as the fluid's kinetic energy 1/2 m_a v_n^2 per length (docs/physics.md):
                    # its Munk couple -m_a v_n v_t on the segment, as a resisting generalised force here
                    mid = 0.5 * (bin_u[k] + bin_u[k + 1])
                    d = bin_c[k + 1] - bin_c[k]
                    torque += p_ma * per_bin / ds * d.norm() * mid.dot(seg_g[k]) * mid.dot(d)
                seg_torque[k] = torque
            for k in range(n_b):
                bin_moment[k] = moment
                force = weight  # per particle, plus the viscous couples of the two adjacent segments:
                if k > 0:
                    force -= seg_torque[k - 1] * seg_g[k - 1] / per_bin
                if k < n_b - 1:
                    force += seg_torque[k] * seg_g[k] / per_bin
                if ti.static(fluid):
                    vn = bin_u[k].dot(bin_n[k])
                    force += -drag_k * ti.abs(vn) * vn * bin_n[k]
                    # the rest of -d/dt(m_a v_n n) beyond the grid's -m_a (a.n) n: with n' = dt/dphi =
                    # -bin_n and dn'/dt = -phi_dot t, m_a phi_dot (v_t n' + v_n' t) per particle
                    rate = seg_rate[ti.max(k - 1, 0)]
                    if 0 < k < n_b - 1:
                        rate = 0.5 * (seg_rate[k - 1] + seg_rate[k])
                    tk = ti.Vector([bin_n[k][1], -bin_n[k][0]])
                    force += p_ma * rate * (-bin_u[k].dot(tk) * bin_n[k] - vn * tk)
                bin_f[k] = force

        @ti.func
        def step(moment):
            clear_grid()
            p2g()
            grid_update()
            if ti.static(n_boxes > 0 and by_particle):
                particle_contacts()
            g2p()
            if ti.static(lattice):
                lattice_F()
            bins(moment)

        @ti.kernel
        def k_step(moment: float):
            step(moment)

        @ti.kernel
        def k_block(moments: ti.types.ndarray(), n: int, theta0: float, slope: float) -> float:
            """n steps in one launch, on one thread; step s's actuator moment is moments[s] (exact in t at
            the block's start angle theta0) plus slope [N*m/rad] times the tip angle's change since."""
            ti.loop_config(serialize=True)
            for s in range(n):
                step(moments[s] + slope * (theta[None] - theta0))
            return theta[None]

        @ti.kernel
        def k_reset():
            for p in x:
                v[p] = ti.Vector([0.0, 0.0])
                C[p] = ti.Matrix.zero(float, 2, 2)
                F[p] = ti.Matrix.identity(float, 2)
            for _ in range(1):
                box_impulse[None] = ti.Vector([0.0, 0.0])
            bins(0.0)

        self._k_step, self._k_block, self._k_reset = k_step, k_block, k_reset

    # ------------------------------------------------------------------ protocol
    def _check_alive(self) -> None:
        """Raise if a later build re-initialised Taichi (other arch or precision): our fields are gone."""
        if self.generation != _TAICHI["generation"]:
            raise RuntimeError("this taichi_mpm instance's fields were released when a later build in the same "
                               "process re-initialised Taichi for another arch or precision; run one "
                               "configuration per process or rebuild")

    def advance(self, t_s: float) -> None:
        self._check_alive()
        target = int(round(t_s / self.dt))
        if target <= self.t_step:
            return
        moment, theta, dt = self.act.moment, self.theta_now, self.dt
        if self.n_boxes:
            self.box_impulse.from_numpy(self._real(np.zeros(2)))
        t0, clock, spent = time.perf_counter(), time.perf_counter, 0.0
        if self.serial:
            moments = np.zeros(BLOCK, dtype=np.float64 if self.precision == "f64" else np.float32)
            for first in range(self.t_step, target, BLOCK):
                n = min(BLOCK, target - first)
                for k in range(n):  # the actuator model is adapter time
                    moments[k] = moment((first + k) * dt, theta)
                slope = (moment(first * dt, theta + 1e-6) - moments[0]) / 1e-6
                t1 = clock()
                theta = self._k_block(moments, n, theta, slope)
                spent += clock() - t1
        else:
            step, tip = self._k_step, self.theta
            for n in range(self.t_step, target):
                couple = moment(n * dt, theta)
                t1 = clock()
                step(couple)
                theta = tip[None]  # the actuator sees this step's own tip angle (reading it syncs the kernels)
                spent += clock() - t1
        self.step_wall_s += time.perf_counter() - t0
        self.engine.s += spent
        if self.n_boxes:  # mean force of the finger on the boxes over this call's interval
            imp = self.box_impulse.to_numpy()
            self.force = np.array([imp[0], 0.0, imp[1]]) / ((target - self.t_step) * dt)
        self.steps += target - self.t_step
        self.t_step, self.theta_now = target, theta
        if self.escaped[None] or not math.isfinite(theta):
            raise FloatingPointError(f"MPM blew up before t = {t_s:g} s: particles left the grid or became NaN")
        m = self.extra_metrics()
        self.notes[self.rate_note] = (f"{m['particles']} particles, {m['particle_steps_per_s']:.3g} "
                                      "particle-steps/s (stepping only)")

    def observe(self) -> Observation:
        self._check_alive()
        c = self.bin_c.to_numpy()
        s = np.concatenate([[0.0], (np.arange(self.n_bins) + 0.5) * self.ds, [self.L]])
        tip = c[-1] + 0.5 * self.ds * np.array([math.cos(self.theta_now), -math.sin(self.theta_now)])
        pts = np.vstack([[0.0, 0.0], c, tip])
        force = self.force.copy() if self.scenario.obstacles else None
        return Observation(s, pts[:, 0], pts[:, 1], float(self.theta_now), force)

    def extra_metrics(self) -> dict:
        """Particle count and stepping throughput [particle-steps/s] (JIT excluded)."""
        rate = self.steps * self.n_particles / self.step_wall_s if self.step_wall_s > 0 else 0.0
        return {"particles": int(self.n_particles), "particle_steps_per_s": float(rate)}

    def close(self) -> None:
        """Fields stay with the process's Taichi runtime (one init per process); nothing to release."""
