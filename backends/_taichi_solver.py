"""The taichi_mpm backend's solver: its Taichi fields and kernels (imported by TaichiMpm.build only,
so that importing the backend module never needs taichi).

One step (`step`): clear the finger's band of grid nodes, P2G (particles to grid, APIC), the grid
update (velocities, clamp, grid contact with the boxes), the particle contacts (projected
Gauss-Seidel), G2P (grid to particles), the lattice deformation gradient and the centreline bins
that carry the actuator couple, the viscous couples and the fluid loads to the next step.
"""
# no `from __future__ import annotations`: Taichi evaluates the kernels' ti.template() annotations
import dataclasses
import math
import os

import taichi as ti

BIG = 1e30  # [m] the gap of a particle touching nothing


@ti.data_oriented
@dataclasses.dataclass(eq=False)  # eq=False keeps instances hashable: Taichi keys compiled kernels by them
class MpmSolver:
    """MLS-MPM of the finger's side section in the x–z plane: sizes, constants and options (compile-time
    constants of the kernels), the fields (allocated at construction) and the kernels."""

    n_particles: int  # the block's n_lattice particles, then a rounded tip's cap
    n_lattice: int  # the block's particles, n_bins * per_bin_i, ix-major
    n_bins: int  # centreline bins along the rest x
    n_grid: int  # grid nodes along each axis
    n0: int  # node index of the origin along each axis
    chunk_bins: int  # bins per P2G chunk
    n_chunks: int  # P2G chunks
    n_boxes: int  # boxes in the finger's plane
    box_slots: int  # rows of the boxes field (>= n_boxes)
    origin: tuple[float, float]  # grid coordinates (x, z) of the world origin [cells]
    dx: float  # [m] grid spacing
    dt: float  # [s] time step
    length: float  # [m] rest length L of the block
    thickness: float  # [m] thickness h
    n_px: int  # particles along x in the block
    n_pz: int  # particles across the thickness
    mu: float  # [Pa] shear modulus
    lam: float  # [Pa] plane-stress Lamé parameter
    p_mass: float  # [kg] particle mass (mass scaling included)
    p_vol: float  # [m^3] particle volume
    p_weight: tuple[float, float]  # [N] net weight (x, z) per block particle
    fluid: bool  # drag and added mass act
    p_added_mass: float  # [kg] added mass per block particle (normal direction)
    drag_k: float  # [kg/m] drag factor per block particle: F = -drag_k |v_n| v_n n
    ds: float  # [m] bin length
    sweeps: int  # Gauss-Seidel sweeps of the particle contacts per step
    serial: bool  # one thread: step blocks in one launch, no atomics in P2G
    gpu: bool  # CUDA: one particle per thread, atomic P2G
    mls: bool  # MLS weight gradient (mpm99) instead of the B-spline's
    lattice: bool  # deformation gradient from the particle lattice instead of integrated
    by_particle: bool  # box contact at the surface particles instead of the grid boundary
    n_loads: int  # point loads ([[loads]]); none compiles the kernels without them

    def __post_init__(self):
        self._constants()
        self._fields()

    def _constants(self) -> None:
        """Derived compile-time constants of the kernels."""
        dx = self.dx
        self.inv_dx = 1.0 / dx  # [1/m]
        self.grid_origin = ti.Vector(list(self.origin))
        self.weight = ti.Vector(list(self.p_weight))
        self.clamp_i = self.n0  # the last held node column: x = dx / 2 (face) or x = 0 (nodes)
        self.inside = -(self.n0 - 3) * dx  # [m] lowest coordinate kept
        self.half_h = self.thickness / 2  # [m]
        self.per_bin = self.n_lattice / self.n_bins  # block particles per bin
        self.per_bin_i = self.n_lattice // self.n_bins
        self.chunk_p = self.chunk_bins * self.n_lattice // self.n_bins  # particles per P2G chunk
        self.stress_k = -self.dt * self.p_vol * 4 * self.inv_dx * self.inv_dx
        self.reach = 1.5 * dx  # [m] how far into a box the particles outside it touch nodes
        self.dX, self.dZ = self.length / self.n_px, self.thickness / self.n_pz  # [m] lattice spacings
        self.r_c = 0.5 * min(self.dX, self.dZ)  # [m] a particle's reach to its surface: the outer ones sit this far inside it
        self.half_w = 0.6 * max(self.dX, self.dZ)  # [m] half the surface a particle stands for (neighbours overlap a little)
        self.chunk = 128 if self.gpu else _cpu_block(self.n_particles)  # a CUDA block holds at most 1024 threads

    def _fields(self) -> None:
        """The particle, grid, bin and scalar fields."""
        n, g, nb = self.n_particles, self.n_grid, self.n_bins
        vec, mat = ti.Vector.field, ti.Matrix.field
        self.x, self.v = vec(2, float, n), vec(2, float, n)
        self.C, self.F = mat(2, 2, float, n), mat(2, 2, float, n)
        self.p_bin, self.p_act = ti.field(int, n), ti.field(float, n)
        self.p_load = ti.field(float, n)  # 1 for the block's particles, 0 for a rounded tip's cap
        self.p_nbr = ti.Vector.field(8, int, n)  # lattice neighbours (see TaichiMpm._lattice)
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
        self.boxes = vec(5, float, self.box_slots)  # x_lo, x_hi, z_lo, z_hi, friction [m, m, m, m, -]
        self.box_impulse = vec(2, float, ())  # momentum removed by the boxes since the last observe [N*s]
        self.bbox = ti.Vector.field(4, int, ())  # node index range touched: i_lo, i_hi, j_lo, j_hi
        self.bin_box = ti.Vector.field(4, int, nb)  # node range touched by each bin's particles
        self.col_lo, self.col_hi = ti.field(int, g), ti.field(int, g)  # node rows j touched in each column i
        self.theta = ti.field(float, ())
        slots = max(self.n_loads, 1)  # point loads: the pair of bins each is shared by (-1: the clamp),
        self.load_bins, self.load_w = ti.Vector.field(2, int, slots), vec(2, float, slots)  # their shares [-],
        self.load_dir, self.load_follow = vec(2, float, slots), ti.field(int, slots)  # rest direction, 1: follower
        self.load_mag = ti.field(float, slots)  # and the magnitude [N] of the next step
        self.escaped = ti.field(int, ())  # 1 once a particle left the grid (or became NaN)

    @ti.func
    def cell(self, p):
        """Lower-left node of particle p's 3 x 3 stencil."""
        return ti.cast(self.x[p] * self.inv_dx + self.grid_origin - 0.5, int)

    @ti.func
    def stencil(self, p):
        """Particle p's stencil: its lower-left node, fractional position [cells] and B-spline weights."""
        base = self.cell(p)
        fx = self.x[p] * self.inv_dx + self.grid_origin - ti.cast(base, float)
        w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
        return base, fx, w

    @ti.func
    def grad(self, w, fx, i: ti.template(), j: ti.template()):
        """Gradient [1/m] of node (i, j)'s quadratic B-spline weight at the particle."""
        dw = [fx - 1.5, -2.0 * (fx - 1.0), fx - 0.5]
        return self.inv_dx * ti.Vector([dw[i][0] * w[j][1], w[i][0] * dw[j][1]])

    @ti.func
    def kirchhoff(self, p, moment):
        """Elastic (fixed-corotated) plus active Kirchhoff stress [Pa]."""
        Fp = self.F[p]
        r = ti.Vector([Fp[0, 0] + Fp[1, 1], Fp[1, 0] - Fp[0, 1]]).normalized()
        R = ti.Matrix([[r[0], -r[1]], [r[1], r[0]]])
        J = Fp.determinant()
        tau = 2 * self.mu * (Fp - R) @ Fp.transpose() + ti.Matrix.identity(float, 2) * self.lam * (J - 1) * J
        fibre = ti.Vector([Fp[0, 0], Fp[1, 0]])
        return tau + (self.p_act[p] * moment / fibre.norm()) * fibre.outer_product(fibre)

    @ti.func
    def added_mass(self, k):
        """Added-mass tensor [kg] of a block particle of bin k: m_a n n^T."""
        nk = self.bin_n[k]
        return self.p_added_mass * nk.outer_product(nk)

    @ti.func
    def touch(self, p):
        """The box nearest particle p within a gap of 2 r_c: the contact's outward normal [-] (zero:
        none), the box's friction coefficient and the gap [m] of the particle's centre (its surface
        touches at r_c). On a face the particle is a disc of radius r_c. A box corner (a sharp edge in 3-D) meets the finger's
        surface: a surface particle stands for a flat piece of it, r_c outside the particle and
        half_w to each side, and the contact pushes along the finger's inward normal there where that
        lies in the corner's quadrant (between discs a corner would slip r_c into the finger)."""
        xp = self.x[p]
        best, nrm, fr = 2 * self.r_c, ti.Vector([0.0, 0.0]), 0.0
        for q in range(self.n_boxes):
            bx = self.boxes[q]
            d = xp - ti.Vector([ti.min(ti.max(xp[0], bx[0]), bx[1]), ti.min(ti.max(xp[1], bx[2]), bx[3])])
            gap = d.norm()
            if gap < 2 * self.r_c + self.half_w:  # neither a face nor a corner is in reach beyond
                n = ti.Vector([0.0, 0.0])
                if gap > 0:
                    n = d / gap
                else:  # the centre is inside: the nearest face, at a negative gap
                    depth, n = self.nearest_face(self.face_gaps(bx, xp))
                    gap = -depth
                Np = self.p_nrm[p]
                if Np.norm_sqr() > 0:
                    Fp = self.F[p]  # the finger's inward normal -F^-T N (up to det F > 0)
                    inward = -ti.Vector([Fp[1, 1] * Np[0] - Fp[1, 0] * Np[1],
                                         Fp[0, 0] * Np[1] - Fp[0, 1] * Np[0]]).normalized()
                    along = ti.Vector([-inward[1], inward[0]])
                    for k in range(4):  # corners: -x -z, -x +z, +x -z, +x +z (a runtime loop compiles small)
                        cx, cz = k // 2, k % 2
                        if inward[0] * (2 * cx - 1) >= 0 and inward[1] * (2 * cz - 1) >= 0:
                            rel = xp - ti.Vector([ti.select(cx == 0, bx[0], bx[1]), ti.select(cz == 0, bx[2], bx[3])])
                            height = rel.dot(inward)  # of the particle above the corner
                            if -self.r_c < height < 2 * self.r_c and ti.abs(rel.dot(along)) < self.half_w:
                                gap, n = height, inward
                if gap < best:
                    best, nrm, fr = gap, n, bx[4]
        return nrm, fr, best

    @ti.func
    def scatter(self, p, shared):
        """P2G of particle p; `shared`: another thread may write the same nodes (atomics)."""
        base, fx, w = self.stencil(p)
        k = self.p_bin[p]
        M = self.p_mass * ti.Matrix.identity(float, 2)
        if ti.static(self.fluid):
            M += self.p_load[p] * self.added_mass(k)
        tau = self.kirchhoff(p, self.bin_moment[k])
        affine = M @ self.C[p]
        if ti.static(self.mls):
            affine += self.stress_k * tau
        mom = M @ self.v[p] + self.dt * self.p_load[p] * self.bin_f[k]
        for i, j in ti.static(ti.ndrange(3, 3)):
            off = ti.Vector([i, j])
            wt = w[i][0] * w[j][1]
            val = wt * (mom + affine @ ((off - fx) * self.dx))
            gw = self.grad(w, fx, i, j)
            if ti.static(not self.mls):
                val -= self.dt * self.p_vol * tau @ gw
            self.add(self.grid, base + off, ti.Vector([val[0], val[1], wt * self.p_mass]), shared)
            if ti.static(self.n_boxes > 0 and not self.by_particle):
                self.add(self.grid_n, base + off, self.p_mass * gw, shared)
            if ti.static(self.fluid):
                Ma = self.p_load[p] * self.added_mass(k)
                self.add(self.grid_a, base + off, wt * ti.Vector([Ma[0, 0], Ma[0, 1], Ma[1, 1]]), shared)

    @ti.func
    def add(self, field: ti.template(), I, val, shared):
        """field[I] += val, atomic where `shared`."""
        if shared:
            field[I] += val
        else:
            field[I] = field[I] + val  # plain add: no other thread touches this node now

    @ti.func
    def p2g(self):
        """Two colours of particle chunks; chunks of one colour are >= 4 cells apart along the finger,
        so they share no node unless the finger folds onto itself (then `overlap` asks for atomics)."""
        if ti.static(self.gpu):  # thousands of GPU threads: one particle each, atomic adds
            for p in range(self.n_particles):
                self.scatter(p, True)
        elif ti.static(self.serial):  # one thread: nothing is shared
            for p in range(self.n_particles):
                self.scatter(p, False)
        else:
            shared = self.overlap[None]
            for colour in ti.static(range(2)):
                ti.loop_config(block_dim=1)
                for c in range((self.n_chunks - colour + 1) // 2):
                    first = (2 * c + colour) * self.chunk_p
                    last = ti.min(first + self.chunk_p, self.n_lattice)
                    if last == self.n_lattice:  # the last chunk also scatters the cap behind the block
                        last = self.n_particles
                    for p in range(first, last):
                        self.scatter(p, shared)

    @ti.func
    def face_gaps(self, bx, pt):
        """Distances [m] of a point inside box bx to its faces x_lo, x_hi, z_lo, z_hi."""
        return ti.Vector([pt[0] - bx[0], bx[1] - pt[0], pt[1] - bx[2], bx[3] - pt[1]])

    @ti.func
    def nearest_face(self, gaps):
        """The smallest of the four face gaps and that face's outward normal (the first of equals)."""
        nearest = 0
        for f in ti.static(range(1, 4)):
            if gaps[f] < gaps[nearest]:
                nearest = f
        nrm = ti.Vector([ti.select(nearest == 0, -1.0, ti.select(nearest == 1, 1.0, 0.0)),
                         ti.select(nearest == 2, -1.0, ti.select(nearest == 3, 1.0, 0.0))])
        return gaps[nearest], nrm

    @ti.func
    def contact_normal(self, bx, node, toward):
        """Outward normal [-] of box bx that the node's contact pushes along. Among the faces within
        the B-spline reach (1.5 dx) of the node, the one most aligned with `toward` (unit, from the
        node into the finger); at a corner of two such faces, `toward` itself where it lies in their
        normal quadrant (a convex edge pushes along the finger's normal). Without a direction or a
        face in reach: the nearest face."""
        gaps = self.face_gaps(bx, node)
        normals = ti.Matrix([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
        _gap, nrm = self.nearest_face(gaps)
        if toward.norm_sqr() > 0:
            best = -2.0
            for f in ti.static(range(4)):
                nf = ti.Vector([normals[f, 0], normals[f, 1]])
                if gaps[f] < self.reach and nf.dot(toward) > best:
                    best, nrm = nf.dot(toward), nf
            for fx_ in ti.static(range(2)):
                for fz_ in ti.static(range(2, 4)):
                    if gaps[fx_] < self.reach and gaps[fz_] < self.reach:
                        if toward[0] * normals[fx_, 0] >= 0 and toward[1] * normals[fz_, 1] >= 0:
                            nrm = toward
        return nrm

    @ti.func
    def box_project(self, node, vel, Mg, toward):
        """Coulomb-friction boundary of the boxes on one node of mass tensor Mg [kg]: the impulse on
        the node lies in the friction cone about the contact normal (with added mass, Mg is
        anisotropic, so a purely normal velocity change would need a tangential push); returns the
        new velocity."""
        out = vel
        for q in range(self.n_boxes):
            bx = self.boxes[q]
            if bx[0] <= node[0] <= bx[1] and bx[2] <= node[1] <= bx[3]:
                out = self.cone(out, Mg, self.contact_normal(bx, node, toward), bx[4])
        return out

    @ti.func
    def cone(self, vel, Mg, nrm, fr):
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
    def grid_update(self):
        """Velocities of the nodes the particles touch (each column's band of rows), clamp, boxes."""
        for i in range(self.bbox[None][0], self.bbox[None][1] + 1):
            for j in range(self.col_lo[i], self.col_hi[i] + 1):
                I = ti.Vector([i, j])
                m = self.grid[I][2]
                if m > 0:
                    mom = ti.Vector([self.grid[I][0], self.grid[I][1]])
                    vel = mom / m
                    Mg = m * ti.Matrix.identity(float, 2)
                    if ti.static(self.fluid):
                        a = self.grid_a[I]
                        Mg = ti.Matrix([[m + a[0], a[1]], [a[1], m + a[2]]])
                        vel = Mg.inverse() @ mom
                    node = (I - self.grid_origin) * self.dx
                    held = I[0] <= self.clamp_i and ti.abs(node[1]) <= self.half_h + self.dx
                    if held:
                        vel = ti.Vector([0.0, 0.0])  # clamp
                    if ti.static(self.n_boxes > 0 and not self.by_particle):
                        g = self.grid_n[I]
                        toward = ti.Vector([0.0, 0.0])
                        if g.norm() > 1e-6 * m * self.inv_dx:
                            toward = -g.normalized()
                        new = self.box_project(node, vel, Mg, toward)
                        if (new - vel).norm_sqr() > 0:
                            self.box_impulse[None] += Mg @ (vel - new)
                        vel = new
                    if I[0] < 2 or I[0] > self.n_grid - 3 or I[1] < 2 or I[1] > self.n_grid - 3:
                        vel = ti.Vector([0.0, 0.0])  # domain wall, never reached by the finger
                        held = True
                    self.grid[I] = ti.Vector([vel[0], vel[1], m])
                    if ti.static(self.n_boxes > 0 and self.by_particle):  # for the particle contacts
                        inv = ti.Vector([1.0 / m, 0.0, 1.0 / m])
                        if ti.static(self.fluid):
                            Minv = (Mg / Mg[0, 0]).inverse() / Mg[0, 0]  # det = m^2 underflows f32 at small m
                            inv = ti.Vector([Minv[0, 0], Minv[0, 1], Minv[1, 1]])
                        if held:
                            inv = ti.Vector([0.0, 0.0, 0.0])
                        self.grid_inv[I] = inv

    @ti.func
    def node_minv(self, I):
        """Inverse mass tensor [1/kg] of node I (grid_update's); zero where it is empty or held."""
        a = self.grid_inv[I]
        return ti.Matrix([[a[0], a[1]], [a[1], a[2]]])

    @ti.func
    def spline(self, f, i):
        """Quadratic B-spline weight of stencil node i (0, 1, 2) at fractional coordinate f."""
        out = 0.5 * (f - 0.5) ** 2
        if i == 0:
            out = 0.5 * (1.5 - f) ** 2
        elif i == 1:
            out = 0.75 - (f - 1.0) ** 2
        return out

    @ti.func
    def probe(self, p, n, t):
        """Velocity [m/s] G2P would give particle p, and its mobility [1/kg] along n and t: the
        velocity change per unit impulse applied at p through its weights; the weight on its free
        nodes (an impulse's share on held nodes moves nothing). Runtime loops: a small kernel to compile."""
        base, fx, _w = self.stencil(p)
        vp = ti.Vector([0.0, 0.0])
        kn, kt, wf = 0.0, 0.0, 0.0
        for i in range(3):
            for j in range(3):
                I = base + ti.Vector([i, j])
                wt = self.spline(fx[0], i) * self.spline(fx[1], j)
                g = self.grid[I]
                vp += wt * ti.Vector([g[0], g[1]])
                Minv = self.node_minv(I)
                kn += wt * wt * n.dot(Minv @ n)
                kt += wt * wt * t.dot(Minv @ t)
                if Minv[0, 0] > 0:
                    wf += wt
        return vp, kn, kt, wf

    @ti.func
    def push(self, p, imp):
        """Impulse imp [N*s] at particle p onto its nodes' velocities, spread by its weights."""
        base, fx, _w = self.stencil(p)
        for i in range(3):
            for j in range(3):
                I = base + ti.Vector([i, j])
                dv = self.spline(fx[0], i) * self.spline(fx[1], j) * (self.node_minv(I) @ imp)
                g = self.grid[I]
                self.grid[I] = ti.Vector([g[0] + dv[0], g[1] + dv[1], g[2]])

    @ti.func
    def particle_contacts(self):
        """Coulomb contact of the particles touching a box, each a point constraint on the velocity
        G2P gives it (v.n >= 0, |J_t| <= mu J_n), solved by projected Gauss-Seidel on the grid, warm
        started from each particle's impulse of the step before. Acting through its own weights, a
        particle's impulse is a point force: the neighbours it shares nodes with stay free to approach
        the box until they touch it (a wall on all its nodes would hold a rolling tip)."""
        self.find_contacts()
        self.gauss_seidel()

    @ti.func
    def find_contacts(self):
        """The contact list: per grid cell the particle nearest a box, with its normal, friction and
        least normal velocity [m/s]; the other particles' impulses reset."""
        self.n_c[None] = 0
        if ti.static(not self.serial and not self.gpu):
            ti.loop_config(serialize=True)
        for p in range(self.n_particles):
            nrm, fr, gap = self.touch(p)
            self.p_gap[p] = BIG
            if nrm.norm_sqr() > 0:
                base = self.cell(p)
                self.p_gap[p], self.c_n[p], self.c_mu[p] = gap, nrm, fr
                ti.atomic_min(self.cell_gap[base], gap)
        # one contact per grid cell, its particle nearest the box: a row of particles on a face (three
        # to a cell) would over-determine the nodes, and the split of their impulses would drift
        if ti.static(not self.serial and not self.gpu):
            ti.loop_config(serialize=True)
        for p in range(self.n_particles):
            base = self.cell(p)
            if self.p_gap[p] < BIG and self.p_gap[p] <= self.cell_gap[base] + 0.1 * self.r_c:
                ti.atomic_min(self.cell_p[base], p)  # the first in lattice order: a regular row on a face
        if ti.static(not self.serial and not self.gpu):
            ti.loop_config(serialize=True)  # the list in particle order: results do not depend on threads
        for p in range(self.n_particles):
            base = self.cell(p)
            if self.p_gap[p] < BIG and self.cell_p[base] == p:
                k = ti.atomic_add(self.n_c[None], 1)
                self.c_p[k] = p
                gap = self.p_gap[p]
                # the least normal velocity: closing at most the gap to its surface in one step (a
                # speculative contact: no flicker at the threshold), none into an overlap
                self.c_vmin[k] = ti.min(0.0, (self.r_c - gap) / self.dt)
            else:
                self.p_lam[p] = ti.Vector([0.0, 0.0])

    @ti.func
    def gauss_seidel(self):
        """Projected Gauss-Seidel sweeps over the contact list; the momentum [N*s] the impulses took
        from the free nodes goes into box_impulse."""
        for _ in range(1):  # one thread: Gauss-Seidel sweeps, the first re-applying last step's impulses
            for sweep in range(self.sweeps + 1):
                for c in range(self.n_c[None]):
                    p = self.c_p[c]
                    n, mu_c = self.c_n[p], self.c_mu[p]
                    t = ti.Vector([-n[1], n[0]])
                    lam = self.p_lam[p]
                    new = ti.Vector([lam[0], ti.min(ti.max(lam[1], -mu_c * lam[0]), mu_c * lam[0])])
                    imp = new
                    if sweep > 0:
                        vp, kn, kt, _wf = self.probe(p, n, t)
                        if kn > 0:  # (zero: every node of p held by the clamp)
                            new[0] = ti.max(0.0, lam[0] + (self.c_vmin[c] - vp.dot(n)) / kn)
                            new[1] = ti.min(ti.max(lam[1] - vp.dot(t) / kt, -mu_c * new[0]), mu_c * new[0])
                        imp = new - lam
                    self.push(p, imp[0] * n + imp[1] * t)
                    self.p_lam[p] = new
            for c in range(self.n_c[None]):  # the momentum the impulses gave the free nodes
                p = self.c_p[c]
                n = self.c_n[p]
                t = ti.Vector([-n[1], n[0]])
                _vp, _kn, _kt, wf = self.probe(p, n, t)
                self.box_impulse[None] -= wf * (self.p_lam[p][0] * n + self.p_lam[p][1] * t)

    @ti.func
    def clear_grid(self):
        """Zero the nodes this step's P2G writes: exactly the band that grid_update and G2P read."""
        for i in range(self.bbox[None][0], self.bbox[None][1] + 1):
            for j in range(self.col_lo[i], self.col_hi[i] + 1):
                I = ti.Vector([i, j])
                self.grid[I] = ti.Vector([0.0, 0.0, 0.0])
                if ti.static(self.n_boxes > 0):
                    self.grid_n[I] = ti.Vector([0.0, 0.0])
                    self.cell_gap[I], self.cell_p[I] = BIG, self.n_particles
                if ti.static(self.fluid):
                    self.grid_a[I] = ti.Vector([0.0, 0.0, 0.0])

    @ti.func
    def g2p(self):
        """Particle velocities, APIC affine matrices and positions from the grid (and F where
        integrated); a particle leaving the grid or turning NaN sets `escaped`."""
        if ti.static(not self.serial):
            ti.loop_config(block_dim=self.chunk)
        for p in range(self.n_particles):
            base, fx, w = self.stencil(p)
            new_v = ti.Vector.zero(float, 2)
            new_C = ti.Matrix.zero(float, 2, 2)
            grad_v = ti.Matrix.zero(float, 2, 2)
            for i, j in ti.static(ti.ndrange(3, 3)):
                off = ti.Vector([i, j])
                wt = w[i][0] * w[j][1]
                g = self.grid[base + off]
                g_v = ti.Vector([g[0], g[1]])
                new_v += wt * g_v
                new_C += 4 * self.inv_dx * wt * g_v.outer_product(off - fx)
                if ti.static(not self.mls and not self.lattice):
                    grad_v += g_v.outer_product(self.grad(w, fx, i, j))
            if ti.static(self.mls):
                grad_v = new_C
            self.v[p], self.C[p] = new_v, new_C
            if ti.static(not self.lattice):
                self.F[p] = (ti.Matrix.identity(float, 2) + self.dt * grad_v) @ self.F[p]
            self.x[p] += self.dt * new_v
            xp = self.x[p]
            if not (self.inside < xp[0] < -self.inside and self.inside < xp[1] < -self.inside):  # also catches NaN
                self.x[p] = ti.Vector([0.0, 0.0])  # keeps grid indices valid; advance() raises
                self.escaped[None] = 1

    @ti.func
    def diff(self, p, a: ti.template(), h):
        """d x / d X [-] at particle p along lattice axis a (0: x, 1: z; spacing h [m]): central, else
        second-order one-sided, else first-order; the rest direction where p has no neighbour on it."""
        m1, p1, m2, p2 = self.p_nbr[p][4 * a], self.p_nbr[p][4 * a + 1], self.p_nbr[p][4 * a + 2], self.p_nbr[p][4 * a + 3]
        out = ti.Vector([1.0 - a, ti.cast(a, float)])
        if m1 >= 0 and p1 >= 0:
            out = (self.x[p1] - self.x[m1]) / (2 * h)
        elif p1 >= 0 and p2 >= 0:
            out = (-3.0 * self.x[p] + 4.0 * self.x[p1] - self.x[p2]) / (2 * h)
        elif m1 >= 0 and m2 >= 0:
            out = (3.0 * self.x[p] - 4.0 * self.x[m1] + self.x[m2]) / (2 * h)
        elif p1 >= 0:
            out = (self.x[p1] - self.x[p]) / h
        elif m1 >= 0:
            out = (self.x[p] - self.x[m1]) / h
        return out

    @ti.func
    def lattice_F(self):
        """Each particle's deformation gradient from its lattice neighbours' positions."""
        for p in range(self.n_particles):
            self.F[p] = ti.Matrix.cols([self.diff(p, 0, self.dX), self.diff(p, 1, self.dZ)])

    @ti.func
    def gather(self):
        """Bin sums and node range of each bin (its particles are contiguous: no atomics)."""
        for k in range(self.n_bins):
            acc = ti.Vector([0.0, 0.0, 0.0, 0.0])
            lo = ti.Vector([self.n_grid, self.n_grid])
            hi = ti.Vector([-1, -1])
            for q in range(self.per_bin_i):
                p = k * self.per_bin_i + q
                acc += ti.Vector([self.x[p][0], self.x[p][1], self.v[p][0], self.v[p][1]])
                base = self.cell(p)
                lo = ti.min(lo, base)
                hi = ti.max(hi, base + 2)
            if k == self.n_bins - 1:  # the cap's nodes belong to the last bin's band
                for p in range(self.n_lattice, self.n_particles):
                    base = self.cell(p)
                    lo = ti.min(lo, base)
                    hi = ti.max(hi, base + 2)
            self.bin_sum[k] = acc
            self.bin_box[k] = ti.Vector([lo[0], hi[0], lo[1], hi[1]])

    @ti.func
    def meets(self, a, b):
        """Node ranges (i_lo, i_hi, j_lo, j_hi) intersect."""
        return (a[0] <= b[1]) & (b[0] <= a[1]) & (a[2] <= b[3]) & (b[2] <= a[3])

    @ti.func
    def bins(self, moment):
        """Centreline from the bin sums: tip angle, normals, loads and the active couple per bin."""
        self.gather()
        for _ in range(1):  # serial: a scan along the centreline
            self.band()
            if ti.static(not self.serial and not self.gpu):  # only the two-colour P2G reads `overlap`
                self.chunk_overlap()
            self.tangents()
        self.segment_torques()
        self.bin_loads(moment)

    @ti.func
    def band(self):
        """Bin centres [m] and velocities [m/s], the node box the bins touch and, per column, the rows
        their stencils reach: the finger's band, not its bounding box (inside the serial scan)."""
        box = ti.Vector([self.n_grid, -1, self.n_grid, -1])
        for k in range(self.n_bins):
            self.bin_c[k] = ti.Vector([self.bin_sum[k][0], self.bin_sum[k][1]]) / self.per_bin
            self.bin_u[k] = ti.Vector([self.bin_sum[k][2], self.bin_sum[k][3]]) / self.per_bin
            bk = self.bin_box[k]
            box = ti.Vector([ti.min(box[0], bk[0]), ti.max(box[1], bk[1]),
                             ti.min(box[2], bk[2]), ti.max(box[3], bk[3])])
        self.bbox[None] = box
        for i in range(box[0], box[1] + 1):
            self.col_lo[i], self.col_hi[i] = self.n_grid, -1
        for k in range(self.n_bins):
            bk = self.bin_box[k]
            for i in range(bk[0], bk[1] + 1):
                self.col_lo[i] = ti.min(self.col_lo[i], bk[2])
                self.col_hi[i] = ti.max(self.col_hi[i], bk[3])

    @ti.func
    def chunk_overlap(self):
        """Node box of each P2G chunk, and `overlap` = 1 where chunks of one colour share nodes (inside
        the serial scan)."""
        self.overlap[None] = 0
        for c in range(self.n_chunks):
            cb = ti.Vector([self.n_grid, -1, self.n_grid, -1])
            for k in range(c * self.chunk_bins, ti.min((c + 1) * self.chunk_bins, self.n_bins)):
                cb = ti.Vector([ti.min(cb[0], self.bin_box[k][0]), ti.max(cb[1], self.bin_box[k][1]),
                                ti.min(cb[2], self.bin_box[k][2]), ti.max(cb[3], self.bin_box[k][3])])
            self.chunk_box[c] = cb
        for k1 in range(self.n_bins):  # same-colour chunks sharing nodes: bins against chunk boxes first
            c1 = k1 // self.chunk_bins
            c2 = c1 + 2
            while c2 < self.n_chunks:
                if self.meets(self.bin_box[k1], self.chunk_box[c2]):
                    for k2 in range(c2 * self.chunk_bins, ti.min((c2 + 1) * self.chunk_bins, self.n_bins)):
                        if self.meets(self.bin_box[k1], self.bin_box[k2]):
                            self.overlap[None] = 1
                c2 += 2

    @ti.func
    def tangents(self):
        """Segment angle rates [rad/s], their velocity gradients [1/m], the bin normals and the tip
        angle [rad], scanning the bin centres from the clamp (inside the serial scan)."""
        d0 = self.bin_c[1] - self.bin_c[0]
        phi = ti.atan2(-d0[1], d0[0])
        phi_prev = phi
        for k in range(self.n_bins - 1):
            d = self.bin_c[k + 1] - self.bin_c[k]
            dv = self.bin_u[k + 1] - self.bin_u[k]
            if k > 0:
                e = self.bin_c[k] - self.bin_c[k - 1]
                phi_prev = phi
                phi += ti.atan2(e[0] * (-d[1]) - (-e[1]) * d[0], e.dot(d))
            self.seg_g[k] = ti.Vector([d[1], -d[0]]) / d.norm_sqr()
            self.seg_rate[k] = self.seg_g[k].dot(dv)
            mid = 0.5 * (phi + phi_prev)  # bin k's tangent: mean of its two segments
            self.bin_n[k] = ti.Vector([ti.sin(mid), ti.cos(mid)])
        self.bin_n[self.n_bins - 1] = ti.Vector([ti.sin(phi), ti.cos(phi)])
        self.theta[None] = 2 * phi - phi_prev  # tangent at s = L, extrapolated linearly

    @ti.func
    def segment_torques(self):
        """Viscous (and Munk) generalised force of each segment [N*m]."""
        for k in range(self.n_bins - 1):
            torque = 0.0
            for j in range(self.n_bins - 1):
                torque += self.damp_op[k, j] * self.seg_rate[j]
            if ti.static(self.fluid):
                # added mass as the fluid's kinetic energy 1/2 m_a v_n^2 per length (docs/physics.md):
                # its Munk couple -m_a v_n v_t on the segment, as a resisting generalised force here
                mid = 0.5 * (self.bin_u[k] + self.bin_u[k + 1])
                d = self.bin_c[k + 1] - self.bin_c[k]
                torque += self.p_added_mass * self.per_bin / self.ds * d.norm() * mid.dot(self.seg_g[k]) * mid.dot(d)
            self.seg_torque[k] = torque

    @ti.func
    def bin_loads(self, moment):
        """Actuator couple [N*m] and load per particle [N] of each bin: net weight, the viscous couples
        of its two segments, its shares of the point loads and, in a fluid, drag and the rest of the
        added-mass force."""
        for k in range(self.n_bins):
            self.bin_moment[k] = moment
            force = self.weight  # per particle, plus the viscous couples of the two adjacent segments:
            if k > 0:
                force -= self.seg_torque[k - 1] * self.seg_g[k - 1] / self.per_bin
            if k < self.n_bins - 1:
                force += self.seg_torque[k] * self.seg_g[k] / self.per_bin
            if ti.static(self.fluid):
                vn = self.bin_u[k].dot(self.bin_n[k])
                force += -self.drag_k * ti.abs(vn) * vn * self.bin_n[k]
                # the rest of -d/dt(m_a v_n n) beyond the grid's -m_a (a.n) n: with n' = dt/dphi =
                # -bin_n and dn'/dt = -phi_dot t, m_a phi_dot (v_t n' + v_n' t) per particle
                rate = self.seg_rate[ti.max(k - 1, 0)]
                if 0 < k < self.n_bins - 1:
                    rate = 0.5 * (self.seg_rate[k - 1] + self.seg_rate[k])
                tk = ti.Vector([self.bin_n[k][1], -self.bin_n[k][0]])
                force += self.p_added_mass * rate * (-self.bin_u[k].dot(tk) * self.bin_n[k] - vn * tk)
            if ti.static(self.n_loads > 0):
                force += self.point_loads(k) / self.per_bin
            self.bin_f[k] = force

    @ti.func
    def point_loads(self, k):
        """Bin k's shares [N] of the point loads: each acts at the point between the centres of its two
        bins (the clamp for -1) and is shared linearly by them; a follower's rest direction turns with
        the chord between them."""
        total = ti.Vector([0.0, 0.0])
        for j in range(self.n_loads):
            ab = self.load_bins[j]
            if k == ab[0] or k == ab[1]:
                d = self.load_dir[j]
                if self.load_follow[j] != 0:
                    lo = ti.Vector([0.0, 0.0])
                    if ab[0] >= 0:
                        lo = self.bin_c[ab[0]]
                    t = (self.bin_c[ab[1]] - lo).normalized()
                    d = ti.Vector([t[0] * d[0] - t[1] * d[1], t[1] * d[0] + t[0] * d[1]])
                share = ti.select(k == ab[0], self.load_w[j][0], self.load_w[j][1])
                total += share * self.load_mag[j] * d
        return total

    @ti.func
    def set_loads(self, loads: ti.template(), s):
        """The point loads' magnitudes [N] of the next step: row s of `loads`."""
        if ti.static(self.n_loads > 0):
            for j in range(self.n_loads):
                self.load_mag[j] = loads[s, j]

    @ti.func
    def step(self, moment):
        """One explicit step at actuator couple `moment` [N*m]."""
        self.clear_grid()
        self.p2g()
        self.grid_update()
        if ti.static(self.n_boxes > 0 and self.by_particle):
            self.particle_contacts()
        self.g2p()
        if ti.static(self.lattice):
            self.lattice_F()
        self.bins(moment)

    @ti.kernel
    def step_once(self, moment: float, loads: ti.types.ndarray()):
        """One step at actuator couple `moment` [N*m] (one parallel launch); loads[0, j]: point load j's
        magnitude [N] for the next step."""
        self.set_loads(loads, 0)
        self.step(moment)

    @ti.kernel
    def step_block(self, moments: ti.types.ndarray(), loads: ti.types.ndarray(), n: int, theta0: float,
                   slope: float) -> float:
        """n steps in one launch, on one thread; step s's actuator moment is moments[s] (exact in t at
        the block's start angle theta0) plus slope [N*m/rad] times the tip angle's change since, and
        loads[s, j] point load j's magnitude [N] for the step after it."""
        ti.loop_config(serialize=True)
        for s in range(n):
            self.set_loads(loads, s)
            self.step(moments[s] + slope * (self.theta[None] - theta0))
        return self.theta[None]

    @ti.kernel
    def reset(self):
        """Particles at rest and undeformed at their positions x, no box impulse; bins and band computed."""
        for p in self.x:
            self.v[p] = ti.Vector([0.0, 0.0])
            self.C[p] = ti.Matrix.zero(float, 2, 2)
            self.F[p] = ti.Matrix.identity(float, 2)
        for _ in range(1):
            self.box_impulse[None] = ti.Vector([0.0, 0.0])
        self.bins(0.0)


def _cpu_block(n_particles: int) -> int:
    """Particles per CPU thread block in G2P, a power of two: contiguous ranges, since lattice
    neighbours share grid nodes and interleaved chunks contend."""
    share = n_particles / (2 * (os.cpu_count() or 1))
    return 2 ** max(6, int(math.floor(math.log2(share)))) if share >= 64 else 64
