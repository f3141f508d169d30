"""PyBullet backends: a rigid-link chain with spring joints (the SoMo approach, reimplemented) and a
tetrahedral Neo-Hookean soft body in the deformable world.

Chain (`PybulletChain`): n links in the x–z plane joined by revolute joints about +y (a positive
joint angle turns the finger toward -z). The joints sit at the link midpoints of a uniform
discretisation, s_k = (k - 1/2) l, so the first half link is part of the clamp and the last link is
a half link; each joint carries the bending of one length l (stiffness EI / l, damping c / l),
which makes the curvature second-order accurate. Everything the chain feels besides contact is a
joint torque computed here each step (TORQUE_CONTROL, the default velocity motors disabled):

- actuation: the uniform internal moment M on every joint (equivalent to a rest curvature M / EI);
- spring and Kelvin–Voigt damper, evaluated *linearly implicitly* at the end-of-step velocity
  predicted with the chain's joint-space mass matrix, because explicit damping c / l on links of
  mass mu l needs dt < ~mu l^4 / c (2e-5 s for 10 links);
- per-link loads, exactly as the generalised forces J^T F of forces at the link centres: net
  weight (gravity minus buoyancy), quadratic normal drag from the link centre's normal velocity
  (explicit), and the added mass of normal motion as the force -m_a a_n with a_n the predicted
  normal acceleration (the previous step's would be unstable: m_a is 2.1 mu in water).

Contact: capsules of radius thickness / 2 against fixed boxes, detected by Bullet. The implicit step
holds the previous step's contact points (`_held_contacts`). Frictionless, Bullet's contact solve
finds the impulses and the force of the finger on the boxes is the sum of getContactPoints' normal
forces. With friction the implicit step solves Signorini–Coulomb itself (`_coulomb`, |T| <= mu N per
contact) and the torques carry those impulses, Bullet's solve adding only its position correction;
the reported force is the sum of both shares (docs/backends/pybullet.md, issue 29).

Several fingers and free bodies (`Grasp`, issue 30): each finger is this chain built at its placement in
one world, each body a Bullet body, and one Signorini–Coulomb solve per step couples them all.
"""
from __future__ import annotations

import math
import os
import tempfile
import time

import numpy as np

from trhbench import physics
from trhbench.backends.base import Backend, BodyState, FingerState, Observation, RodEngine, Unsupported, claims
from trhbench.backends.contract_cases import knife
from trhbench.backends.fem import grasp_locked, locked_in_bending, mesh_settings, mesh_shape
from trhbench.backends.kernels import compiled
from trhbench.physics import actuation
from trhbench.physics import bodies as solids
from trhbench.physics.mesh import stations, strip_tet_mesh, write_vtk  # the one mesh every FEM engine loads
from trhbench.spec import units
from trhbench.spec.fields import Integer, Quantity

MAX_JOINT_VELOCITY = 1e4  # (rad/s) Bullet clamps joint rates at 100 rad/s by default
FINGER_GROUP, BOX_GROUP, BODY_GROUP = 1, 2, 4  # collision filter bits
REGULARISE = 1e-6  # relative compliance of the held contacts: nearly parallel rows from overlapping capsules


def _connect():
    """A new PyBullet client in DIRECT mode (no GUI); returns (module, client id)."""
    import pybullet

    cid = pybullet.connect(pybullet.DIRECT)
    if cid < 0:
        raise RuntimeError("pybullet.connect(DIRECT) failed")
    return pybullet, cid


def _pybullet_version() -> str:
    from importlib.metadata import version

    return f"pybullet {version('pybullet')}"


def _add_boxes(p, cid, scenario, mass: float = 0.0) -> list[int]:
    """Box obstacles, fixed (mass 0) or of `mass` [kg] each; friction set so that Bullet's product with
    the finger's 1 is mu."""
    ids = []
    for ob in scenario.obstacles:
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[s / 2 for s in ob.size], physicsClientId=cid)
        body = p.createMultiBody(mass, shape, -1, list(ob.position), [0, 0, 0, 1], physicsClientId=cid)
        p.changeDynamics(body, -1, lateralFriction=ob.friction,
                         restitution=0.0, rollingFriction=0.0, spinningFriction=0.0, physicsClientId=cid)
        p.setCollisionFilterGroupMask(body, -1, BOX_GROUP, FINGER_GROUP, physicsClientId=cid)
        ids.append(body)
    return ids


def _coulomb(free, rows, response, mu, slack, fallbacks):
    """Signorini–Coulomb impulses of the held contacts in the implicit step, exact by an active set.

    free (n,): end-of-step rates without contact; rows (2m, n): each contact's normal velocity (toward
    the finger) then its tangential velocity per joint rate; response = lhs^-1 rows^T (n, 2m); mu (m,);
    slack (m,): the normal velocity toward the box each contact may keep without closing [m/s] (its gap / dt).
    Each contact is off, stuck (normal and tangential velocity 0, |lambda_t| <= mu lambda_n) or sliding
    (normal velocity 0, lambda_t = -mu lambda_n along its slip), all stuck at first; one state changes
    per pass, the worst violation first: stuck outside the cone -> sliding against lambda_t, sliding
    and pulling -> off, sliding the wrong way -> stuck, off and closing -> stuck. Returns the impulses
    lambda (2m,) [N*s], normals then tangents (along t = -i n); where 4m + 8 passes do not settle,
    projected Gauss–Seidel (400 sweeps) gives them and fallbacks[0] counts it.
    """
    m = mu.size
    w = rows @ response
    b = rows @ free
    for a in range(m):  # held: normal velocity >= -slack
        b[a] += slack[a]
    state = np.ones(m, np.int64)  # 0 off, 1 stuck, 2 sliding
    slip = np.zeros(m)  # a sliding contact's slip direction along its tangent (+1 / -1)
    for a in range(m):
        if mu[a] == 0.0:
            state[a] = 2
    scale = 0.0
    for i in range(2 * m):
        scale = max(scale, abs(w[i, i]))
    lam = np.zeros(2 * m)
    for _ in range(4 * m + 8):
        eq = np.zeros(2 * m, np.int64)  # the rows held at zero velocity, then the unknowns' columns
        k = 0
        for a in range(m):
            if state[a] != 0:
                eq[k] = a
                k += 1
        for a in range(m):
            if state[a] == 1:
                eq[k] = m + a
                k += 1
        lam[:] = 0.0
        if k > 0:
            basis = np.zeros((2 * m, k))  # lambda = basis @ x
            for c in range(k):
                r = eq[c]
                basis[r, c] = 1.0
                if r < m and state[r] == 2:
                    basis[m + r, c] = -slip[r] * mu[r]
            sub = np.empty((k, 2 * m))
            rhs = np.empty(k)
            for c in range(k):
                sub[c] = w[eq[c]]
                rhs[c] = -b[eq[c]]
            system = sub @ basis
            if m > 1:
                for c in range(k):
                    system[c, c] += REGULARISE * scale
            lam = basis @ np.linalg.solve(system, rhs)
        u = b + w @ lam
        worst, change, tol_f, tol_u = 0.0, -1, 1e-12 * np.abs(lam).max(), 1e-12 * (np.abs(b).max() + 1e-300)
        for a in range(m):  # a stuck contact outside its cone (a pulling normal included): sliding, against lambda_t
            excess = abs(lam[m + a]) - mu[a] * lam[a]
            if state[a] == 1 and excess > max(worst, tol_f):
                worst, change = excess, a
        if change >= 0:
            state[change], slip[change] = 2, -1.0 if lam[m + change] > 0 else 1.0
            continue
        for a in range(m):  # a sliding normal that would pull: off
            if state[a] == 2 and -lam[a] > max(worst, tol_f):
                worst, change = -lam[a], a
        if change >= 0:
            state[change] = 0
            continue
        for a in range(m):  # a sliding contact that would slip the other way: stuck
            if state[a] == 2 and mu[a] > 0.0 and -slip[a] * u[m + a] > max(worst, tol_u):
                worst, change = -slip[a] * u[m + a], a
        if change >= 0:
            state[change] = 1
            continue
        for a in range(m):  # an off contact that would close: held again
            if state[a] == 0 and -u[a] > max(worst, tol_u):
                worst, change = -u[a], a
        if change >= 0:
            state[change] = 1 if mu[change] > 0.0 else 2
            continue
        return lam
    fallbacks[0] += 1
    lam[:] = 0.0
    for _ in range(400):
        for i in range(2 * m):
            new = lam[i] - (b[i] + w[i] @ lam) / w[i, i]
            if i < m:
                lam[i] = max(0.0, new)
            else:
                bound = mu[i - m] * lam[i - m]
                lam[i] = min(max(new, -bound), bound)
    return lam


_coulomb_kernel = None  # `_coulomb` compiled (numba binds it into `_air_torques` when that compiles)


def _compiled_coulomb():
    """`_coulomb` compiled (once per process), or None without numba."""
    global _coulomb_kernel
    if _coulomb_kernel is None:
        _coulomb_kernel = compiled(_coulomb)
    return _coulomb_kernel


def _compiled_air_torques():
    """`_air_torques` compiled with the `_coulomb` it calls, or None without numba."""
    return None if _compiled_coulomb() is None else compiled(_air_torques)


def _air_torques(q, v, moment, weight_lever, joint_mass, lhs_inv, k, c, dt, tau, lengths, x0, contacts, mu, links,
                 fallbacks, applied):
    """`PybulletChain._torques` without fluid loads, in loop form for numba: the joint torques tau (n,)
    [N*m] written in place, from angles q, rates v, the actuator moment [N*m], the weight's lever forces
    (complex, n), the joint-space mass matrix and the implicit step's inverse. contacts (m, 3) complex:
    the last step's held contact points, normals and distances on links `links` (m,), friction coefficients mu (m,),
    as `_held_contacts` takes them (m may be 0); lengths and x0 place the joints; fallbacks as `_coulomb`'s;
    applied (2,) gets the force (x, z) [N] of the finger on the boxes that the torques carry (frictional contact)."""
    n = q.size
    phi = np.cumsum(q)
    load = np.empty(n)
    acc = 0.0
    for i in range(n - 1, -1, -1):  # tau_i = sum_{j >= i} -Im(conj(e_j) F_j), conj(e_j) = exp(i phi_j)
        f = weight_lever[i]
        acc += -(np.sin(phi[i]) * f.real + np.cos(phi[i]) * f.imag)
        load[i] = moment + acc
    rhs = joint_mass @ v + dt * (load - k * q)
    m = contacts.shape[0]
    if m == 0:
        v_end = lhs_inv @ rhs
    else:  # as _held_contacts: normals held by an active set, with friction Signorini–Coulomb (_coulomb)
        step = lengths * np.exp(-1j * phi)
        o = np.cumsum(step) - step + x0
        d = np.zeros((m, n), dtype=np.complex128)
        for a in range(m):
            for i in range(links[a] + 1):
                d[a, i] = contacts[a, 0] - o[i]
        velocity = -1j * d  # the contact point's velocity per joint rate
        free = lhs_inv @ rhs
        if mu.max() > 0.0:
            rows = np.empty((2 * m, n))
            for a in range(m):
                for i in range(n):
                    rows[a, i] = (np.conj(contacts[a, 1]) * velocity[a, i]).real
                    rows[m + a, i] = (np.conj(-1j * contacts[a, 1]) * velocity[a, i]).real
            response = lhs_inv @ np.ascontiguousarray(rows.T)
            slack = np.empty(m)  # a contact's gap now (Bullet's is from before the last step) over dt
            for a in range(m):
                slack[a] = max(contacts[a, 2].real + dt * (rows[a] @ v), 0.0) / dt
            lam = _coulomb_kernel(free, rows, response, mu, slack, fallbacks)
            v_end = free + response @ lam
            contact = rows.T @ lam / dt  # the contact forces' joint torques, applied by the adapter
            force = 0j  # of the finger on the boxes: minus (lambda_n n + lambda_t t) / dt
            for a in range(m):
                force -= (lam[a] - 1j * lam[m + a]) * contacts[a, 1] / dt  # t = -i n
            applied[0], applied[1] = force.real, force.imag
            for i in range(n):
                tau[i] = load[i] - k * (q[i] + dt * v_end[i]) - c * v_end[i] + contact[i]
            return
        rows = np.empty((m, n))
        for a in range(m):
            for i in range(n):
                rows[a, i] = (np.conj(contacts[a, 1]) * velocity[a, i]).real
        response = lhs_inv @ np.ascontiguousarray(rows.T)
        v_end = free.copy()
        if m == 1:
            column = np.ascontiguousarray(response[:, 0])
            impulse = -(rows[0] @ free) / (rows[0] @ column)
            v_end += column * max(impulse, 0.0)
        else:
            active = np.ones(m, dtype=np.bool_)
            while active.any():
                idx = np.flatnonzero(active)
                sub_rows, sub_resp = rows[idx], np.ascontiguousarray(response[:, idx])
                schur = sub_rows @ sub_resp
                reg = REGULARISE * np.trace(schur) / idx.size
                for a in range(idx.size):
                    schur[a, a] += reg
                impulse = np.linalg.solve(schur, -(sub_rows @ free))
                if impulse.min() >= 0:
                    v_end = free + sub_resp @ impulse
                    break
                active[idx[impulse.argmin()]] = False
    for i in range(n):
        tau[i] = load[i] - k * (q[i] + dt * v_end[i]) - c * v_end[i]


def _fluid_torques(q, v, moment, lengths, weight_lever, drag_factor, added_mass, mass, joint_mass, lhs_inv, added,
                   k, c, dt, tau):
    """`PybulletChain._torques` in a dense fluid without held contacts, in array form for numba: the
    same drag, added-mass rates, Munk couple and centrifugal correction (complex x + i z, SI); the
    joint torques tau (n,) [N*m] written in place."""
    phi, w = np.cumsum(q), np.cumsum(v)
    e = np.exp(-1j * phi)
    normal = 1j * e
    end = -1j * lengths * e * w  # velocity gained along each link
    centre = np.cumsum(end) - 0.5 * end
    v_normal = (np.conj(normal) * centre).real
    drag = -drag_factor * np.abs(v_normal) * v_normal * normal
    couple = np.zeros(q.size)
    with_added = np.any(added_mass != 0.0)
    if with_added:
        n_hat = -1j * e
        vt, vn = (np.conj(e) * centre).real, (np.conj(n_hat) * centre).real
        convective = np.zeros(q.size)
        for i in range(q.size):
            for j in range(i):
                convective[i] -= np.sin(phi[j] - phi[i]) * (w[j] ** 2 * lengths[j])
        drag = drag + added_mass * ((w * vt - convective) * n_hat + w * vn * e)
        couple = np.cumsum((-added_mass * vt * vn)[::-1])[::-1]
    lever_force = weight_lever + lengths * (np.cumsum(drag[::-1])[::-1] - 0.5 * drag)
    load = moment + np.cumsum((-(np.conj(e) * lever_force).imag)[::-1])[::-1] + couple
    rhs = joint_mass @ v + dt * (load - k * q)
    if with_added:
        spin = lengths * w**2 * e
        centrifugal = -mass * -(np.cumsum(spin) - 0.5 * spin)
        rhs += dt * np.cumsum((-(np.conj(e) * (lengths * (np.cumsum(centrifugal[::-1])[::-1] - 0.5 * centrifugal))).imag)[::-1])[::-1]
    v_end = lhs_inv @ rhs
    tau[:] = load - k * (q + dt * v_end) - c * v_end - added @ (v_end - v) / dt


class ChainKinematics:
    """Planar kinematics of the midpoint-jointed chain; points of the x–z plane as complex x + i z.

    lengths : ndarray, shape (n,) — link lengths [m] (n - 1 of l, a last half link l / 2)
    first_joint_x : float — x of the first joint on the clamped half link [m]
    """

    def __init__(self, lengths: np.ndarray, first_joint_x: float):
        self.lengths = lengths
        self.x0 = first_joint_x
        self.lower = np.tril(np.ones((lengths.size, lengths.size)))  # link j moves with joints i <= j

    def frames(self, q: np.ndarray):
        """Joint positions o (n,), link centres c (n,), link tangents e (n,), complex, for angles q [rad]."""
        e = np.exp(-1j * np.cumsum(q))  # positive angles turn toward -z
        step = self.lengths * e
        o = np.cumsum(step) - step + self.x0
        return o, o + 0.5 * step, e

    def lever(self, points: np.ndarray, o: np.ndarray, links: np.ndarray | None = None) -> np.ndarray:
        """d (m, n): lever arm points - o_i from joint i to `points` (m,) on `links` (default: link j), 0 where
        joint i does not move the point; the point's velocity per joint rate is -i d (omega y-hat x d)."""
        mask = self.lower if links is None else (np.arange(o.size)[None, :] <= links[:, None])
        return (points[:, None] - o[None, :]) * mask

    @staticmethod
    def generalised(d: np.ndarray, force: np.ndarray) -> np.ndarray:
        """Joint torques J^T F [N*m] of complex point forces `force` (m,) [N] with lever arms d (m, n)."""
        return (np.conj(-1j * d).T @ force).real

    def beyond(self, force: np.ndarray) -> np.ndarray:
        """S_k = F_k / 2 + sum_{j > k} F_j (n,): the centre forces carried across the middle of link k."""
        total = force[::-1].cumsum()[::-1]
        return total - 0.5 * force

    def link_torques(self, e: np.ndarray, lever_force: np.ndarray) -> np.ndarray:
        """Joint torques [N*m] of forces at the link centres, in O(n), from the link tangents e and
        lever_force = l * beyond(F): tau_i = sum_{k >= i} (l_k e_k x S_k)_y, with (r x F)_y = -Im(conj(r) F)."""
        return -(np.conj(e) * lever_force).imag[::-1].cumsum()[::-1]

    def centre_velocities(self, e: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Velocities (n,) [m/s] of the link centres for joint rates v [rad/s] (complex x + i z)."""
        end = -1j * self.lengths * e * v.cumsum()  # velocity gained along each link
        return end.cumsum() - 0.5 * end


class PybulletChain(RodEngine):
    """Rigid capsule links with revolute spring joints under torque control (SoMo-style)."""

    requires = ("pybullet",)
    # each finger the same chain at its placement, free bodies as Bullet bodies, one coupled contact solve
    # (Grasp); a finger whose bending plane gravity crosses is refused in build() with the reason
    models_several_fingers = models_free_bodies = True
    placement = None  # a Grasp's finger: its PlacedFinger (the chain's base at its clamp, turned to its frame)
    shared = None  # a Grasp's finger: the (pybullet module, client id) of the Grasp's world
    grasp = None
    # the link capsules take finger.collision_radius; a point load is J^T F in the implicit step's joint load
    why_not = {"models_out_of_plane_gravity": "the chain is planar (x–z): it would need out-of-plane joints"}
    # bench validate claims on the 90th percentile, measured on seed 1 (n = 20) at the defaults, with 25 % margin;
    # free_bending on n = 100 (p90 0.041 %: 20 cases had put it at 0.016 %, and seed 2 read 0.023 %)
    # frictional_tip p90 0.45 % tip, 2.94 % force; frictional_support 1.75 % tip, 2.54 % force (issue 29)
    validation_claims = claims(
        tip=dict(free_bending=0.05, hydrostatics=0.1, narrow_support=3, tip_on_face=0.2, frictional_tip=0.6,
                 frictional_support=2.2),
        force=dict(narrow_support=3, tip_on_face=0.2, frictional_tip=4, frictional_support=3.2),
        traj=dict(motion_in_fluid=(1, 1)),
    )
    settings_schema = {
        "links": Integer(20, "number of elastic joints n (links of length L / n); 20 keeps the shipped "
                         "scenarios within 0.2 % in tip angle (docs/backends/pybullet.md)", ge=2, le=2000),
        "dt": Quantity(1e-3, "time step; contact needs dt <= 2e-3 s at 10 links, 5e-4 s at 80", units.TIME, gt=0),
        "solver_iterations": Integer(50, "Bullet constraint-solver iterations per step", ge=1, le=10000),
        "inertia_refresh": Quantity(0.01, "change of the joint angles (2-norm) after which the implicit step's "
                                    "mass matrix is recomputed [rad] (0: every step)", units.NONE, ge=0),
    }
    quick_settings = {"links": 10, "dt": 2e-3}
    contract = {
        "arc": [dict(settings={"links": 10, "dt": 1e-3}, scenario=dict(moment="5 mN*m", duration=0.6, zeta=1.0),
                     tip=2e-3, shape=2e-3)],
        "propped": [dict(settings={"links": 10, "dt": dt}, force=0.02, tangential=0.99e-3,  # 1.01e-3 R over 1.02 R
                         scenario=dict(moment="1 mN*m", duration=0.5, zeta=1.0,
                                       box=(("20 mm", "40 mm", "20 mm"), ("105 mm", "0 mm", "-13 mm"))))
                    for dt in (1e-3, 2e-3)],
        # measured +0.3 % at the edge's far end, |F_x| / |F_z| 0.16
        "propped_friction": [dict(settings={"links": 10, "dt": 1e-3}, force=0.03, scenario=knife())],
        "unshipped": dict(quick=True),
    }

    @classmethod
    def version(cls) -> str:
        return _pybullet_version()

    def build(self) -> None:
        sc, f = self.scenario, self.scenario.finger
        if sc.fingers or sc.bodies:
            self.grasp = Grasp(self)
            return
        n, dt = self.settings["links"], self.fitted_step(self.settings["dt"])  # output times fall on steps
        self.chain = physics.staggered_chain(f.length, n)
        self.l, self.lengths = self.chain.link, self.chain.lengths
        self.kin = ChainKinematics(self.lengths, self.l / 2)
        self._set_loads(sc)
        self.point_loads = self._point_loads_of(sc)
        self.p, self.cid = self.shared or _connect()
        self.p.setTimeStep(dt, physicsClientId=self.cid)
        self.p.setGravity(0, 0, 0, physicsClientId=self.cid)  # weight and buoyancy are joint torques
        self.p.setPhysicsEngineParameter(numSolverIterations=self.settings["solver_iterations"],
                                         physicsClientId=self.cid)
        self.body = self._make_chain(f)
        self.boxes = _add_boxes(self.p, self.cid, sc)
        self.joints = list(range(n))
        self.contacts = []
        self.no_contacts, self.no_mu, self.no_links = np.zeros((0, 3), complex), np.zeros(0), np.zeros(0, np.int64)
        self.fallbacks = np.zeros(1, np.int64)  # steps whose contact active set did not settle (_coulomb)
        self.applied = np.zeros(2)  # force (x, z) [N] on the boxes of the contact impulses the torques carry
        self.box_friction = {box: ob.friction for box, ob in zip(self.boxes, sc.obstacles)}  # Bullet's product with 1
        self.force_on_boxes = np.zeros(3)
        self.q, self.v = np.zeros(n), np.zeros(n)
        self.refresh_squared = self.settings["inertia_refresh"] ** 2
        self._refresh_inertia()
        self.tau = np.zeros(n)
        self.air_kernel = None if self.fluid else _compiled_air_torques()
        if self.air_kernel is not None:  # compile (or load from the cache) inside the timed setup
            self.air_kernel(*self._air_args(0.0), self.tau.copy(), *self._held_args())
        self.coulomb = _compiled_coulomb() or _coulomb  # the NumPy path's frictional contact solve
        if any(ob.friction > 0 for ob in sc.obstacles):  # compile (or load) it inside the timed setup too
            self.coulomb(np.zeros(n), np.eye(2, n), np.eye(n, 2), np.ones(1), np.zeros(1), np.zeros(1, np.int64))
        self.fluid_kernel = compiled(_fluid_torques) if self.fluid else None
        if self.fluid_kernel is not None:
            self.fluid_kernel(*self._fluid_args(0.0), self.tau.copy())
        self.notes.append(f"chain of {n} joints at the link midpoints (first half link clamped), "
                          f"joint stiffness EI/l and damping c/l, l = {self.l * 1e3:.4g} mm, dt = {dt:g} s")
        self.notes.append("spring/damper torques linearly implicit (backward Euler with the joint-space mass "
                          "matrix); weight, buoyancy, drag and added mass applied as the generalised forces "
                          "J^T F of per-link forces at the link centres")
        self.note_adapter_physics("the joints' implicit spring/damper torques, weight, buoyancy, drag and added "
                                  "mass, and the implicit contact impulse in joint space, before each Bullet step")
        if any(ob.friction > 0 for ob in sc.obstacles):
            self.notes.append("frictional contact: the implicit step solves Signorini–Coulomb on Bullet's contact "
                              "points (|T| <= mu N each) and the joint torques carry those impulses; Bullet's "
                              "contact solve adds only its position correction; the force is both shares")
        self.fallback_noted = False

    def _set_loads(self, sc) -> None:
        """Per-link masses, inertias, added mass, drag factor and net weight (complex x + i z) [SI]."""
        f, env = sc.finger, sc.environment
        self.EI, self.c = f.bending_stiffness, f.bending_viscosity
        self.k_joint, self.c_joint = self.EI / self.l, self.c / self.l
        self.mass = f.mass_per_length * self.lengths
        self.link_inertia = self.mass * (self.lengths**2 + f.thickness**2) / 12  # strip about y at its centre
        w = physics.net_weight_per_length(sc)
        self.weight = (w[0] + 1j * w[2]) * self.lengths
        self.weight_lever = self.lengths * self.kin.beyond(self.weight)
        self.fluid = sc.fluid_loads_matter
        self.added_mass, rot_added = physics.link_added_inertia(sc, self.lengths)
        if not self.fluid:  # a light medium: left out (noted below)
            self.added_mass, rot_added = 0 * self.added_mass, 0 * rot_added
        self.drag_factor = physics.drag_factor(sc) * self.lengths
        rot = self.kin.lower  # link j turns with the sum of joints i <= j
        self.rot_mass = rot.T @ (self.link_inertia[:, None] * rot)
        self.rot_added = rot.T @ (rot_added[:, None] * rot)  # normal added mass along the link
        self.actuation = actuation.Actuation(sc)
        if not self.fluid:
            self.notes.append(f"medium {env.medium}: drag and added mass left out (below 1 % of the finger's "
                              "inertia); buoyancy kept in the net weight")

    def _make_chain(self, f) -> int:
        """The fixed-base multibody: clamped half link plus n links with revolute joints about +y."""
        p, cid, r, n = self.p, self.cid, f.collision_radius, self.lengths.size
        along_x = p.getQuaternionFromEuler([0, math.pi / 2, 0])

        def capsule(length):
            return p.createCollisionShape(p.GEOM_CAPSULE, radius=r, height=length, collisionFramePosition=[length / 2, 0, 0],
                                          collisionFrameOrientation=along_x, physicsClientId=cid)

        position, orientation = [0, 0, 0], [0, 0, 0, 1]
        if self.placement is not None:
            from scipy.spatial.transform import Rotation

            position, orientation = list(self.placement.base), Rotation.from_matrix(self.placement.frame).as_quat().tolist()
        body = p.createMultiBody(
            0.0, capsule(self.l / 2), -1, position, orientation,
            linkMasses=self.mass.tolist(), linkCollisionShapeIndices=[capsule(x) for x in self.lengths],
            linkVisualShapeIndices=[-1] * n, linkPositions=[[self.l / 2, 0, 0]] + [[self.l, 0, 0]] * (n - 1),
            linkOrientations=[[0, 0, 0, 1]] * n, linkInertialFramePositions=[[x / 2, 0, 0] for x in self.lengths],
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * n, linkParentIndices=list(range(n)),
            linkJointTypes=[p.JOINT_REVOLUTE] * n, linkJointAxis=[[0, 1, 0]] * n, physicsClientId=cid)
        for j in range(-1, n):
            # maxJointVelocity in its own call: pybullet 3.2.7 applies the other settings of a link's call
            # that sets it to the base instead (the links kept Bullet's friction 0.5, mu / 2 with every box)
            p.changeDynamics(body, j, lateralFriction=1.0, restitution=0.0, rollingFriction=0.0, spinningFriction=0.0,
                             linearDamping=0.0, angularDamping=0.0, jointDamping=0.0, physicsClientId=cid)
            p.changeDynamics(body, j, maxJointVelocity=MAX_JOINT_VELOCITY, physicsClientId=cid)
        for j in range(n):
            # Bullet would take the capsule's inertia; the strip's is m (l^2 + h^2) / 12 about y
            m, i_y = self.mass[j], self.link_inertia[j]
            p.changeDynamics(body, j, localInertiaDiagonal=[m * f.width**2 / 12, i_y, i_y], physicsClientId=cid)
        for j in range(-1, n):  # the finger meets the boxes only: no link-link pairs (capsules overlap for l < h)
            p.setCollisionFilterGroupMask(body, j, FINGER_GROUP, BOX_GROUP, physicsClientId=cid)
        p.setJointMotorControlArray(body, list(range(n)), p.VELOCITY_CONTROL, forces=[0.0] * n, physicsClientId=cid)
        return body

    # ------------------------------------------------------------------ stepping

    def _refresh_inertia(self) -> None:
        """Joint-space mass matrix (Bullet's plus the added mass) at the current q and the inverse of
        the implicit step matrix M + M_a + (dt c_j + dt^2 k_j) I; reused while q stays within
        `inertia_refresh` of this q (the stiff spring-damper terms stay implicit either way)."""
        q, dt, kin = self.q, self.step_s, self.kin
        o, c, e = kin.frames(q)
        d = kin.lever(c, o)
        inertia = (np.conj(d).T @ (self.mass[:, None] * d)).real + self.rot_mass
        self.added = np.zeros_like(inertia)
        if self.fluid:
            jn = -(np.conj(e)[:, None] * d).real  # normal velocity of link centres per joint rate
            self.added = jn.T @ (self.added_mass[:, None] * jn) + self.rot_added
        self.joint_mass = inertia + self.added
        lhs = self.joint_mass.copy()
        lhs.flat[:: q.size + 1] += dt * self.c_joint + dt * dt * self.k_joint
        self.lhs_inv = np.linalg.inv(lhs)
        self.q_inertia = q.copy()

    def _torques(self, t: float) -> np.ndarray:
        """Joint torques [N*m] for the step starting at time t, from the current q, v.

        Solves (M + M_a + dt C + dt^2 K) v_end = (M + M_a) v + dt (tau_load - K q) + G^T dt lambda
        for the end-of-step rates, with the previous step's contacts held (G v_end = 0, lambda >= 0),
        then returns the loads with spring, damper and added mass evaluated at v_end. Frictionless,
        Bullet then finds the contact forces for these torques, which match lambda for a resting
        contact; with friction lambda also has tangential rows (Coulomb) and the torques include
        G^T lambda / dt. Weight and drag (explicit, from the current velocity) are forces at the link centres.
        """
        q, v, dt, kin = self.q, self.v, self.step_s, self.kin
        moved = q - self.q_inertia
        if moved @ moved > self.refresh_squared:
            self._refresh_inertia()
        if self.air_kernel is not None and not self.point_loads:  # point loads: the NumPy path below
            self.air_kernel(*self._air_args(self.actuation.moment(t, float(q.cumsum()[-1]))), self.tau,
                            *self._held_args())
            return self.tau
        if self.fluid_kernel is not None and not self.contacts and not self.point_loads:
            self.fluid_kernel(*self._fluid_args(self.actuation.moment(t, float(q.cumsum()[-1]))), self.tau)
            return self.tau
        load, rhs = self._step_terms(t)
        contact = None
        if self.contacts:
            v_end, contact = self._held_contacts(rhs, kin.frames(q)[0])
        else:
            v_end = self.lhs_inv @ rhs
        return self._end_torques(load, v_end, contact)

    def _step_terms(self, t: float) -> tuple:
        """The joint loads tau_load [N*m] of the step from time t and the implicit step's right-hand side
        (M + M_a) v + dt (tau_load - K q) (+ the centrifugal correction in a dense fluid), both (n,)."""
        q, v, dt, kin = self.q, self.v, self.step_s, self.kin
        phi = q.cumsum()
        e = np.exp(-1j * phi)
        lever_force = self.weight_lever
        couple = 0.0
        if self.fluid:
            normal = 1j * e
            centre = kin.centre_velocities(e, v)
            v_normal = (np.conj(normal) * centre).real
            drag = -self.drag_factor * np.abs(v_normal) * v_normal * normal
            if self.added_mass.any():
                rates, munk = self._added_mass_rates(phi, e, centre, v.cumsum())
                drag = drag + rates
                couple = munk[::-1].cumsum()[::-1]  # a couple on link k turns every joint i <= k
            lever_force = lever_force + self.lengths * kin.beyond(drag)
        load = self.actuation.moment(t, float(phi[-1])) + kin.link_torques(e, lever_force) + couple
        if self.point_loads:  # inside the implicit step's load, like the weight
            load = load + self._point_torques(t)
        rhs = self.joint_mass @ v + dt * (load - self.k_joint * q)
        if self.fluid and self.added_mass.any():
            # the added mass' torque (_end_torques) uses the predicted acceleration: it must include the chain's
            # centrifugal torques, which Bullet applies itself (else against the structural mass alone,
            # 1 + m_a / mu times too strongly): J^T of -m J_dot v at the link centres
            spin = self.lengths * v.cumsum() ** 2 * e
            centrifugal = -self.mass * -(spin.cumsum() - 0.5 * spin)
            rhs += dt * kin.link_torques(e, self.lengths * kin.beyond(centrifugal))
        return load, rhs

    def _end_torques(self, load: np.ndarray, v_end: np.ndarray, contact) -> np.ndarray:
        """The joint torques [N*m] that give the end-of-step rates v_end [rad/s]: the loads with spring,
        damper and added mass at v_end, plus `contact` (joint torques of the contact forces, or None)."""
        q, v, dt = self.q, self.v, self.step_s
        tau = load - self.k_joint * (q + dt * v_end) - self.c_joint * v_end
        if contact is not None:  # frictional: the contact forces are the adapter's
            tau += contact
        if self.fluid:
            tau -= self.added @ (v_end - v) / dt
        return tau

    def _air_args(self, moment: float) -> tuple:
        """The arguments of `_air_torques` before tau, for the current state and actuator moment [N*m]."""
        return (self.q, self.v, moment, self.weight_lever, self.joint_mass, self.lhs_inv, self.k_joint, self.c_joint,
                self.step_s)

    def _held_args(self) -> tuple:
        """The arguments of `_air_torques` after tau: the link lengths, the first joint's x, the held
        contacts and the fallback counter."""
        if not self.contacts:
            return self.lengths, self.kin.x0, self.no_contacts, self.no_mu, self.no_links, self.fallbacks, self.applied
        points, normals, mu, links, gaps = zip(*self.contacts)
        # C order, as the build's warm-up call had it: a transposed (F-order) array is another numba
        # signature, compiled inside the stepping the first time a contact is held
        contacts = np.ascontiguousarray(np.array([points, normals, gaps]).T)
        return self.lengths, self.kin.x0, contacts, np.array(mu), np.array(links), self.fallbacks, self.applied

    def _fluid_args(self, moment: float) -> tuple:
        """The arguments of `_fluid_torques` before tau, for the current state and actuator moment [N*m]."""
        return (self.q, self.v, moment, self.lengths, self.weight_lever, self.drag_factor, self.added_mass, self.mass,
                self.joint_mass, self.lhs_inv, self.added, self.k_joint, self.c_joint, self.step_s)

    def _added_mass_rates(self, phi, e, centre, w):
        """The velocity terms of the links' added mass that the joint-space M_a v_dot leaves out:
        forces at the link centres (complex x + i z) [N] and couples conjugate to phi [N*m], (n,).

        The added mass is the fluid's kinetic energy 1/2 m_a v_n^2 per length (docs/physics.md), force
        -d/dt(m_a v_n n), Munk couple -m_a v_n v_t. Per link (m = m_a l, t = e, n = dt/dphi = -i e,
        dn/dt = -w t): -m (a.n) n + m w (v_t n + v_n t) and the couple -m v_t v_n; M_a v_dot holds
        -m (J v_dot . n) n, a.n adds n_k . J_dot v = -sum_{j<k} w_j^2 l_j (t_j . n_k),
        t_j . n_k = sin(phi_j - phi_k).
        """
        n = -1j * e
        vt, vn = (np.conj(e) * centre).real, (np.conj(n) * centre).real
        lever = np.tril(np.sin(phi[None, :] - phi[:, None]), -1)
        convective = -lever @ (w**2 * self.lengths)
        m = self.added_mass
        return m * ((w * vt - convective) * n + w * vn * e), -m * vt * vn

    def _held_contacts(self, rhs: np.ndarray, o: np.ndarray):
        """End-of-step joint rates with the last step's contact points held along their normals, and
        None or, with friction, the joint torques of the contact forces that the adapter applies.

        Frictionless, normal impulses that would pull are dropped one at a time (active set) and Bullet's
        contact solve then finds them itself. With friction each contact also sticks or slides within
        |lambda_t| <= mu lambda_n (`_coulomb`), and the torques carry these impulses: Bullet's solve, left
        to find them, may take the separated solution of the coupled Signorini–Coulomb problem instead
        (docs/backends/pybullet.md); `self.applied` gets their force on the boxes.
        """
        points, normals, mu, links, gaps = (np.array(x) for x in zip(*self.contacts))
        d = self.kin.lever(points, o, links)
        free = self.lhs_inv @ rhs
        velocity = -1j * d  # the contact point's velocity per joint rate, (m, n)
        if mu.max() > 0:
            rows = np.vstack([(np.conj(normals)[:, None] * velocity).real,
                              (np.conj(-1j * normals)[:, None] * velocity).real])
            response = self.lhs_inv @ rows.T
            dt, m = self.step_s, mu.size
            slack = np.maximum(gaps + dt * (rows[:m] @ self.v), 0.0) / dt  # the gap now (Bullet's is a step old) / dt
            lam = self.coulomb(free, rows, response, mu, slack, self.fallbacks)
            force = -np.sum((lam[:m] - 1j * lam[m:]) * normals) / dt  # t = -i n
            self.applied[:] = force.real, force.imag
            return free + response @ lam, rows.T @ lam / dt
        rows = (np.conj(normals)[:, None] * velocity).real  # normal velocity per joint rate, (m, n)
        response = self.lhs_inv @ rows.T
        if len(points) == 1:  # the usual case: one tip contact
            impulse = -(rows[0] @ free) / (rows[0] @ response[:, 0])
            return free + response[:, 0] * max(impulse, 0.0), None
        active = np.ones(len(points), bool)
        while active.any():
            schur = rows[active] @ response[:, active]
            schur.flat[:: active.sum() + 1] += REGULARISE * np.trace(schur) / active.sum()  # redundant points
            impulse = np.linalg.solve(schur, -rows[active] @ free)
            if impulse.min() >= 0:
                return free + response[:, active] @ impulse, None
            active[np.flatnonzero(active)[impulse.argmin()]] = False
        return free, None

    def _read_state(self) -> None:
        states = self.p.getJointStates(self.body, self.joints, physicsClientId=self.cid)
        self.q = np.array([s[0] for s in states])
        self.v = np.array([s[1] for s in states])

    def _read_contacts(self) -> None:
        """Net force of the finger on the boxes (world) and the contacts on the links, as (point, normal
        toward the finger (complex), friction coefficient, link index, distance [m], < 0 penetrating)."""
        p, cid = self.p, self.cid
        total, contacts = np.array([self.applied[0], 0.0, self.applied[1]]), []  # the adapter's share, then Bullet's
        self.applied[:] = 0.0
        for box in self.boxes:
            mu = self.box_friction[box]
            for cp in p.getContactPoints(self.body, box, physicsClientId=cid):
                normal, friction = np.asarray(cp[7]), cp[10] * np.asarray(cp[11]) + cp[12] * np.asarray(cp[13])
                total -= cp[9] * normal + friction
                if cp[3] >= 0:  # contacts on the clamped half link load the clamp only
                    contacts.append((cp[5][0] + 1j * cp[5][2], normal[0] + 1j * normal[2], mu, cp[3], cp[8]))
        self.force_on_boxes, self.contacts = total, contacts

    def advance(self, t_s: float) -> None:
        if self.grasp is not None:
            self.grasp.advance(t_s)
            return
        dt = self.step_s
        p, cid, body, joints = self.p, self.cid, self.body, self.joints
        target = int(round(t_s / dt))
        clock, spent = time.perf_counter, 0.0
        while self.steps < target:
            tau = self._torques(self.steps * dt)
            p.setJointMotorControlArray(body, joints, p.TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=cid)
            t0 = clock()
            p.stepSimulation(physicsClientId=cid)
            spent += clock() - t0  # Bullet's step only: torques, state and contact reads are adapter
            self.steps += 1
            self._read_state()
            if self.boxes:
                self._read_contacts()
        self.engine.s += spent
        if not np.all(np.isfinite(self.q)):
            raise RuntimeError(f"chain diverged at t = {self.steps * dt:g} s")
        if self.fallbacks[0] and not self.fallback_noted:
            self.fallback_noted = True
            self.notes.append("frictional contact: the active set did not settle on some steps; projected "
                              "Gauss–Seidel gave those impulses (counted in the backend's fallbacks)")

    def _point_loads_of(self, sc) -> list:
        """Per [[loads]] force: its link, its distance along the link from the joint [m], schedule,
        direction x + i z and kind; on the clamp's half link [0, l/2] it moves nothing."""
        return [(c.link, c.along, c.ramp, complex(*c.direction), c.follower)
                for c in physics.chain_loads(sc, self.chain, self.notes)]

    def _point_torques(self, t: float) -> np.ndarray:
        """Joint torques J^T F [N*m] of the point loads at time t, from the current angles; a
        follower's rest direction turns with its link."""
        o, _, e = self.kin.frames(self.q)
        links, points, forces = [], [], []
        for k, along, ramp, direction, follower in self.point_loads:
            links.append(k)
            points.append(o[k] + along * e[k])
            forces.append(ramp(t) * direction * (e[k] if follower else 1.0))
        d = self.kin.lever(np.array(points), o, np.array(links))
        return self.kin.generalised(d, np.array(forces))

    def observe(self) -> Observation:
        if self.grasp is not None:
            return self.grasp.observe()
        o, _, e = self.kin.frames(self.q)
        points = np.concatenate([[0.0], o, [o[-1] + self.lengths[-1] * e[-1]]])
        s = np.concatenate([[0.0], self.chain.joints, [self.scenario.finger.length]])
        force = self.force_on_boxes.copy() if self.boxes else None
        # each joint's spring stands for one link length of finger: its curvature is q / l
        return Observation(s, points.real, points.imag, float(self.q.sum()), force,
                           curvature_s_m=s[1:-1], curvature_1pm=self.q / self.l)

    def close(self) -> None:
        if getattr(self, "cid", None) is not None:
            self.p.disconnect(physicsClientId=self.cid)
            self.cid = None

    def bare_step(self):
        """stepSimulation on this chain from its current state, the last joint torques held (no torque
        computation, state or contact reads per step)."""
        import functools

        return functools.partial(self.p.stepSimulation, physicsClientId=self.cid)


# ----------------------------------------------------------------------------- several fingers, free bodies

ERP = 0.2  # share of a contact's overlap removed per step: Bullet's own default contact ERP


def _cone_pgs(w, b, mu, lam, sweeps, tol):
    """Projected block Gauss–Seidel on the coupled contacts: u = b + w @ lam, three rows per contact
    (normal, then two tangents); u_n >= 0, lam_n >= 0, lam_n u_n = 0 and |(lam_t1, lam_t2)| <= mu lam_n,
    each contact's tangent pair solved as a 2 x 2 block and projected on the friction disc. lam (3m,)
    [N*s] holds the start (the last step's impulses) and gets the result; returns the sweeps taken, or
    sweeps + 1 where the largest change of a sweep stayed above tol times the largest impulse."""
    m = mu.size
    for sweep in range(sweeps):
        change, size = 0.0, 0.0
        for a in range(m):
            i = 3 * a
            if w[i, i] <= 0.0:  # a contact no dof moves (the clamp on an obstacle)
                continue
            u = b[i] + w[i] @ lam
            new = lam[i] - u / w[i, i]
            if new < 0.0:
                new = 0.0
            change = max(change, abs(new - lam[i]))
            lam[i] = new
            size = max(size, new)
            if mu[a] > 0.0:
                j, k = i + 1, i + 2
                uj, uk = b[j] + w[j] @ lam, b[k] + w[k] @ lam
                a11, a12, a22 = w[j, j], w[j, k], w[k, k]
                det = a11 * a22 - a12 * a12
                if det > 1e-12 * (a11 * a22):
                    tj, tk = lam[j] - (a22 * uj - a12 * uk) / det, lam[k] - (a11 * uk - a12 * uj) / det
                else:  # one tangent moves nothing (a finger's own plane): solve the other alone
                    tj = lam[j] - uj / a11 if a11 > 0.0 else lam[j]
                    tk = lam[k] - uk / a22 if a22 > 0.0 else lam[k]
                bound, norm = mu[a] * lam[i], math.hypot(tj, tk)
                if norm > bound:
                    tj, tk = tj * bound / norm, tk * bound / norm
                change = max(change, abs(tj - lam[j]), abs(tk - lam[k]))
                lam[j], lam[k] = tj, tk
        if change <= tol * size:
            return sweep + 1
    return sweeps + 1


def _body_inertia(body) -> list:
    """Principal moments of inertia [kg*m^2] of a free body's solid about its axes (Bullet's shape frame)."""
    m, s = body.mass, body.size
    if body.shape == "box":
        return [m * (s[1] ** 2 + s[2] ** 2) / 12, m * (s[0] ** 2 + s[2] ** 2) / 12, m * (s[0] ** 2 + s[1] ** 2) / 12]
    if body.shape == "sphere":
        return [0.1 * m * s[0] ** 2] * 3  # 2/5 m r^2
    r, h = s[0] / 2, s[1]
    return [m * (3 * r * r + h * h) / 12] * 2 + [m * r * r / 2]


class Grasp:
    """Placed fingers ([[fingers]]) and free bodies ([[bodies]]) in one PyBullet world (issue 30).

    Each finger is the single finger's chain: a PybulletChain of that finger alone in its own frame
    (`Scenario.in_finger_frame`), its multibody's base at the clamp and turned to the finger's frame,
    stepped by the same implicit joint-space step (`_step_terms`, `_end_torques`). Each body is a
    Bullet multibody of its shape, mass (plus the added mass of translation in a dense medium) and
    solid inertia, in zero world gravity: trhbench applies its net weight less the support's share at
    mid-step (`Body.support_share`) and, in a dense medium, quadratic drag (explicit). Before each
    Bullet step one Signorini–Coulomb solve (`_cone_pgs`, warm-started) couples every finger's implicit
    joint space (lhs^-1, as the single finger's held contacts) and the bodies' rigid motion through the
    last step's closest points (`getClosestPoints`, within a collision radius): finger on body (the
    body's friction), finger on obstacle (its friction); the torques and the bodies' forces carry the
    impulses, and Bullet, for which fingers collide with nothing, only integrates. Overlap is pushed
    out at Bullet's default contact ERP. Bodies meet obstacles and each other through Bullet's solver.
    """

    def __init__(self, backend: "PybulletChain"):
        sc, st = backend.scenario, backend.settings
        if sc.loads:
            raise Unsupported("point loads ([[loads]]) with placed fingers or free bodies: the Grasp places no loads")
        self.backend, self.scenario = backend, sc
        p, cid = self.p, self.cid = backend.p, backend.cid = _connect()
        self.dt = dt = backend.fitted_step(st["dt"])
        p.setTimeStep(dt, physicsClientId=cid)
        p.setGravity(0, 0, 0, physicsClientId=cid)  # weights, buoyancy and support are forces of trhbench
        p.setPhysicsEngineParameter(numSolverIterations=st["solver_iterations"], physicsClientId=cid)
        self.chains = []
        for i, placed in enumerate(sc.all_fingers):
            local = sc.in_finger_frame(i)
            if physics.has_out_of_plane_gravity(local):
                raise Unsupported(f"gravity has a component across fingers[{i}]'s bending plane (the chain's "
                                  "hinges turn about its own y only: it would need out-of-plane joints)")
            chain = PybulletChain(local, st)
            chain.placement, chain.shared = placed, (p, cid)
            chain.build()
            for j in range(-1, chain.lengths.size):  # Bullet resolves no finger contact: the coupled solve does
                p.setCollisionFilterGroupMask(chain.body, j, FINGER_GROUP, 0, physicsClientId=cid)
            backend.notes += [n for n in chain.notes if n not in backend.notes]
            self.chains.append(chain)
        self.frames = [pl.frame for pl in sc.all_fingers]
        self.bases = [np.asarray(pl.base, float) for pl in sc.all_fingers]
        self.offsets = np.cumsum([0] + [c.lengths.size for c in self.chains])  # each finger's joint dofs
        self.obstacles = []
        for ob in sc.obstacles:  # fixed; bodies meet them in Bullet, the fingers in the coupled solve
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[s / 2 for s in ob.size], physicsClientId=cid)
            box = p.createMultiBody(0.0, shape, -1, list(ob.position), [0, 0, 0, 1], physicsClientId=cid)
            p.changeDynamics(box, -1, lateralFriction=ob.friction, restitution=0.0, physicsClientId=cid)
            p.setCollisionFilterGroupMask(box, -1, BOX_GROUP, BODY_GROUP, physicsClientId=cid)
            self.obstacles.append((box, ob.friction))
        self.fluid = sc.fluid_loads_matter
        self._bodies()
        self.margin = max(c.scenario.finger.collision_radius for c in self.chains)
        self.contacts, self.warm = [], {}
        n = len(self.chains)
        self.normal, self.friction, self.on_obstacles = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        self.window, self.sweeps, self.unconverged = 0, 0, 0
        self.pgs = compiled(_cone_pgs) or _cone_pgs
        self.pgs(np.eye(3), np.zeros(3), np.ones(1), np.zeros(3), 1, 1e-12)  # compile (or load) inside setup
        self._detect()
        backend.note_adapter_physics(
            "every finger's implicit joint-space step and every finger contact (one Signorini–Coulomb solve "
            "coupling the fingers, bodies and obstacles before each Bullet step), the bodies' net weight, support"
            + (", drag and added mass" if self.fluid else ""))
        if not self.fluid:
            backend.notes.append("air: the bodies' drag and added mass left out, as the fingers'")
        if n > 1:
            backend.notes.append("the fingers do not touch each other (no finger-finger contact in the model)")
        if sc.obstacles and sc.bodies:
            backend.notes.append("a body on an obstacle: Bullet's contact, friction the product of the two")

    def _bodies(self) -> None:
        """The free bodies as Bullet multibodies; their net weight [N], mass with added mass [kg], inertia."""
        from scipy.spatial.transform import Rotation

        p, cid, sc = self.p, self.cid, self.scenario
        self.bodies, self.net_weight, self.mass, self.inertia = [], [], [], []
        for spec_body in sc.bodies:
            s = spec_body.size
            if spec_body.shape == "box":
                shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[x / 2 for x in s], physicsClientId=cid)
            elif spec_body.shape == "sphere":
                shape = p.createCollisionShape(p.GEOM_SPHERE, radius=s[0] / 2, physicsClientId=cid)
            else:  # Bullet's cylinder lies along its z, as the spec's axis (the rotation's third column)
                shape = p.createCollisionShape(p.GEOM_CYLINDER, radius=s[0] / 2, height=s[1], physicsClientId=cid)
            mass = spec_body.mass + (solids.added_mass(spec_body, sc) if self.fluid else 0.0)
            quat = Rotation.from_rotvec(spec_body.rotation).as_quat().tolist()
            body = p.createMultiBody(mass, shape, -1, list(spec_body.position), quat, physicsClientId=cid)
            inertia = _body_inertia(spec_body)  # the solid's: the added mass is translation's only
            p.changeDynamics(body, -1, lateralFriction=spec_body.friction, restitution=0.0, rollingFriction=0.0,
                             spinningFriction=0.0, linearDamping=0.0, angularDamping=0.0,
                             localInertiaDiagonal=inertia, physicsClientId=cid)
            p.setCollisionFilterGroupMask(body, -1, BODY_GROUP, BOX_GROUP | BODY_GROUP, physicsClientId=cid)
            self.bodies.append(body)
            self.net_weight.append(solids.net_weight(spec_body, sc))
            self.mass.append(mass)
            self.inertia.append(np.array(inertia))
        self.state = [self._body_state(j) for j in range(len(self.bodies))]

    def _body_state(self, j: int) -> tuple:
        """Body j's centre (3,) [m], rotation (3, 3), velocity (3,) [m/s] and angular velocity (3,) [rad/s]."""
        p, cid, body = self.p, self.cid, self.bodies[j]
        position, quat = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        v, w = p.getBaseVelocity(body, physicsClientId=cid)
        return (np.array(position), np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3), np.array(v), np.array(w))

    # ------------------------------------------------------------------ stepping

    def advance(self, t_s: float) -> None:
        """Step to t_s [s]: the coupled contact solve and every finger's torques and body's forces
        before each Bullet step, the states and closest points read after it."""
        p, cid, dt = self.p, self.cid, self.dt
        backend = self.backend
        n = int(round(t_s / dt)) - backend.steps
        for tally in (self.normal, self.friction, self.on_obstacles):
            tally.fill(0.0)
        clock, spent = time.perf_counter, 0.0
        for _ in range(n):
            self._step(backend.steps * dt)
            t0 = clock()
            p.stepSimulation(physicsClientId=cid)
            spent += clock() - t0  # Bullet's step only: the implicit steps and the contact solve are adapter
            backend.steps += 1
            for chain in self.chains:
                chain._read_state()
            self.state = [self._body_state(j) for j in range(len(self.bodies))]
            self._detect()
        self.window = n
        backend.engine.s += spent
        if not all(np.all(np.isfinite(c.q)) for c in self.chains):
            raise RuntimeError(f"a finger diverged at t = {t_s:g} s")
        if self.unconverged and not getattr(self, "unconverged_noted", False):
            self.unconverged_noted = True
            backend.notes.append("coupled contact solve: some steps ended at the sweep limit (counted in the "
                                 "backend's contact_unconverged)")

    def _step(self, t: float) -> None:
        """The joint torques of every finger and the forces on every body for the step from t [s]."""
        p, cid, dt, sc = self.p, self.cid, self.dt, self.scenario
        terms, free = [], []
        for chain in self.chains:
            moved = chain.q - chain.q_inertia
            if moved @ moved > chain.refresh_squared:
                chain._refresh_inertia()
            load, rhs = chain._step_terms(t)
            terms.append(load)
            free.append(chain.lhs_inv @ rhs)
        loads = []
        for spec_body, (x, rot, v, w), weight, mass in zip(sc.bodies, self.state, self.net_weight, self.mass):
            force = weight * (1.0 - spec_body.support_share(t + dt / 2))  # the ramp at mid-step: its impulse exact
            if self.fluid:
                force = force + solids.drag(spec_body, sc, v, rot)
            loads.append(force)
            free.append(np.concatenate([v + dt * force / mass, w]))
        impulse = self._solve(np.concatenate(free)) if self.contacts else None
        for i, chain in enumerate(self.chains):
            lo, hi = self.offsets[i], self.offsets[i + 1]
            contact = None if impulse is None else impulse[lo:hi]
            v_end = free[i] if contact is None else free[i] + chain.lhs_inv @ contact
            tau = chain._end_torques(terms[i], v_end, None if contact is None else contact / dt)
            p.setJointMotorControlArray(chain.body, chain.joints, p.TORQUE_CONTROL, forces=tau.tolist(),
                                        physicsClientId=cid)
        for j, (body, (x, *_), force) in enumerate(zip(self.bodies, self.state, loads)):
            torque = np.zeros(3)
            if impulse is not None:
                lo = self.offsets[-1] + 6 * j
                force, torque = force + impulse[lo:lo + 3] / dt, impulse[lo + 3:lo + 6] / dt
            p.applyExternalForce(body, -1, force.tolist(), x.tolist(), p.WORLD_FRAME, physicsClientId=cid)
            p.applyExternalTorque(body, -1, torque.tolist(), p.WORLD_FRAME, physicsClientId=cid)

    def _detect(self) -> None:
        """This state's closest points of every finger to every body and obstacle, within `margin`:
        (finger, link or -1 for the clamp, body index or None for an obstacle, point on the finger,
        point on the other (3,) [m], normal toward the finger (3,), distance [m], friction)."""
        p, cid, contacts = self.p, self.cid, []
        others = [(body, j, b.friction) for j, (body, b) in enumerate(zip(self.bodies, self.scenario.bodies))]
        others += [(box, None, mu) for box, mu in self.obstacles]
        for i, chain in enumerate(self.chains):
            for other, j, mu in others:
                for cp in p.getClosestPoints(chain.body, other, self.margin, physicsClientId=cid):
                    contacts.append((i, cp[3], j, np.array(cp[5]), np.array(cp[6]), np.array(cp[7]), cp[8], mu))
        self.contacts = contacts

    def _solve(self, free: np.ndarray) -> np.ndarray:
        """The contact impulses' generalised impulses G^T lambda (every finger's joints, then each body's
        force and couple impulse) [N*s, N*m*s], from the end-of-step rates without contact `free`."""
        dt, m = self.dt, len(self.contacts)
        g = np.zeros((3 * m, free.size))
        bias, mu, keys, self.directions = np.zeros(3 * m), np.zeros(m), [], []
        frames = [chain.kin.frames(chain.q)[0] for chain in self.chains]  # joint positions, local x + i z
        for a, (i, link, j, on_finger, on_other, normal, gap, friction) in enumerate(self.contacts):
            frame, base = self.frames[i], self.bases[i]
            t1 = np.cross(normal, frame[:, 1])  # in the finger's bending plane
            if np.linalg.norm(t1) < 1e-9:
                t1 = np.cross(normal, frame[:, 0])
            t1 /= np.linalg.norm(t1)
            directions = (normal, t1, np.cross(normal, t1))
            self.directions.append(directions)
            if link >= 0:  # the finger's joints i <= link move the point: velocity -i d per rate (local x + i z)
                local = frame.T @ (on_finger - base)
                d = (local[0] + 1j * local[2]) - frames[i][:link + 1]
                lo = self.offsets[i]
                for r, u in enumerate(directions):
                    ul = frame.T @ u
                    g[3 * a + r, lo:lo + link + 1] = (np.conj(ul[0] + 1j * ul[2]) * (-1j * d)).real
            if j is not None:  # the body's point moves the other way: minus (u, r x u)
                lo, lever = self.offsets[-1] + 6 * j, on_other - self.state[j][0]
                for r, u in enumerate(directions):
                    g[3 * a + r, lo:lo + 3] = -u
                    g[3 * a + r, lo + 3:lo + 6] = -np.cross(lever, u)
            bias[3 * a] = (gap if gap >= 0.0 else ERP * gap) / dt  # a gap may close within the step; overlap is pushed out
            mu[a] = friction
            keys.append((i, link, j))
        response = np.zeros((free.size, 3 * m))
        for i, chain in enumerate(self.chains):
            lo, hi = self.offsets[i], self.offsets[i + 1]
            response[lo:hi] = chain.lhs_inv @ g[:, lo:hi].T
        for j, (mass, inertia) in enumerate(zip(self.mass, self.inertia)):
            lo, rot = self.offsets[-1] + 6 * j, self.state[j][1]
            response[lo:lo + 3] = g[:, lo:lo + 3].T / mass
            response[lo + 3:lo + 6] = rot @ ((rot.T @ g[:, lo + 3:lo + 6].T) / inertia[:, None])
        w, b = g @ response, g @ free + bias
        lam = np.zeros(3 * m)
        for a, key in enumerate(keys):
            if key in self.warm:
                lam[3 * a:3 * a + 3] = self.warm[key]
        taken = self.pgs(w, b, mu, lam, PGS_SWEEPS, PGS_TOLERANCE)
        self.sweeps = max(self.sweeps, taken)
        self.unconverged += taken > PGS_SWEEPS
        self.warm = {key: lam[3 * a:3 * a + 3].copy() for a, key in enumerate(keys)}
        self._tally(lam)
        return g.T @ lam

    def _tally(self, lam) -> None:
        """Add this step's force of each finger on the bodies (normal and friction parts) and on the obstacles [N]."""
        dt = self.dt
        for a, ((i, _, j, *_), (normal, t1, t2)) in enumerate(zip(self.contacts, self.directions)):
            on_normal = -lam[3 * a] * normal / dt  # the finger pushes the other along -normal
            on_friction = -(lam[3 * a + 1] * t1 + lam[3 * a + 2] * t2) / dt
            if j is None:
                self.on_obstacles[i] += on_normal + on_friction
            else:
                self.normal[i] += on_normal
                self.friction[i] += on_friction

    # ------------------------------------------------------------------ output

    def observe(self) -> Observation:
        """Finger 0's observation (world x, z), with every finger's FingerState and every body's BodyState."""
        from scipy.spatial.transform import Rotation

        scale = 1.0 / self.window if self.window else 0.0  # mean over the last advance()
        states, first = [], None
        for i, (chain, frame, base) in enumerate(zip(self.chains, self.frames, self.bases)):
            obs = PybulletChain.observe(chain)
            world = base[:, None] + frame[:, [0, 2]] @ np.vstack([obs.x_m, obs.z_m])
            states.append(FingerState(obs.s_m, world[0], world[2], obs.tip_angle_rad, self.normal[i] * scale,
                                      self.friction[i] * scale))
            if first is None:
                first = Observation(obs.s_m, world[0].copy(), world[2].copy(), obs.tip_angle_rad,
                                    self.on_obstacles[0] * scale if self.obstacles else None,
                                    curvature_s_m=obs.curvature_s_m, curvature_1pm=obs.curvature_1pm)
        first.fingers = states
        first.bodies = [BodyState(x.copy(), Rotation.from_matrix(rot).as_rotvec(), v.copy()) for x, rot, v, _ in self.state]
        return first


PGS_SWEEPS, PGS_TOLERANCE = 2000, 1e-10  # the coupled solve's sweep limit and relative change at which it stops


# ----------------------------------------------------------------------------- FEM soft body

def pitch(p, orientation) -> float:
    """Rotation about +y [rad] in (-pi, pi] of a quaternion: the angle from +x toward -z of its x axis."""
    r = p.getMatrixFromQuaternion(orientation)
    return math.atan2(-r[6], r[0])


FRICTION_FORCE_UNMEASURED = (
    "contact force not reported with friction (unsupported: the held box's constraint force is no measurement "
    "there): on a cantilever propped at its tip under a tip couple it read a tangential force above mu times "
    "the normal one at mu = 0.5 (0.10 N against 0.072 N) and half the frictionless normal force; on a 2.5 mm "
    "knife edge at mu = 0.3 it wandered between 0.85 and 1.49 x 3M/(2L) over t = 0.3-0.6 s, with an "
    "out-of-plane |F_y| up to 0.12 |F_z| in a planar case, where frictionless it settles at 0.93-0.97. The "
    "friction itself (Bullet's kDF 1 times the box's mu) is not validated")


class PybulletFem(Backend):
    """Linear tetrahedra with Bullet's Neo-Hookean FEM (deformable world); base nodes anchored.

    The tip face's nodes are anchored to a rigid cap (createSoftBodyAnchor) that carries the couple
    M(t, theta) - (c / L) theta_dot about +y. A couple at the free end is the same uniform internal
    moment along the finger as the actuator's, whatever the other loads; -(c / L) theta_dot is the
    Kelvin–Voigt moment c kappa_dot of a uniform bend. Bullet's own Neo-Hookean damping stays off:
    with the cap it made the tip oscillation grow and the contact reactions miss the weight they
    carry. The cap is a device, not finger: it collides with nothing, its weight is cancelled each
    step, and its mass only adds tip inertia. Bullet couples anchors to a rigid body explicitly, so
    the step is `cfl` times the time a pressure wave needs to cross the smallest element.

    Obstacles are dynamic boxes held by fixed constraints: the constraint's force minus the box's
    weight is the force of the finger on it (getContactPoints gives no usable force for soft bodies).
    """

    requires = ("pybullet",)
    quasi_static, models_drag, models_added_mass, models_buoyancy = False, False, False, True
    models_obstacles = models_friction = models_out_of_plane_gravity = reports_contact_force = True
    why_not = {name: "applyExternalForce has no effect on soft-body nodes in the deformable world; buoyancy "
               "alone would be reduced gravity" for name in ("models_drag", "models_added_mass")} | grasp_locked(69)
    validation_subset = 5  # bench validate: the first 5 cases of each family (about 12 s a case at the defaults)
    # measured on seed 1, 5 cases a family (the fluid families are unsupported by the capabilities above;
    # on tip_on_face the force reads -100 % in 5 of 5 cases)
    validation_unsupported = locked_in_bending({"free_bending": 69, "narrow_support": 69, "frictional_support": 68,
                                                "tip_on_face": 60, "frictional_tip": 59})
    settings_schema = {
        **mesh_settings(20, 2, length_note="6 tets each"),
        "cfl": Quantity(0.5, "time step as a multiple of h_min / c_p, the smallest element edge over the "
                        "P-wave speed (the cap's anchors diverged at 1.0 and 1.5 on 10x1x1)", units.NONE, gt=0),
        "cap_mass": Quantity(0.25, "mass of the rigid tip cap as a fraction of the finger's (tip inertia only: "
                             "its weight is cancelled)", units.NONE, gt=0),
    }
    quick_settings = {"elements_length": 5, "elements_thickness": 1}
    contract = {
        "arc": [],  # linear tets lock in bending: test_pybullet checks the arc and its refinement
        # the support's top one collision margin (h / 20) under the finger; measured -5 % under the tip
        # couple (FEM shear and locking), +5 % under the weight (Bullet's equal node masses)
        "propped": [dict(settings={"elements_length": 10, "elements_thickness": 1}, force=0.1, tangential=1e-3,
                         tip_held=1e-5, scenario=dict(load=load, moment="5 mN*m", duration=0.6, interval=0.1, zeta=1.0,
                                                      box=(("2.5 mm", "40 mm", "20 mm"), ("100 mm", "0 mm", "-13.3 mm"))))
                    for load in ("moment", "weight")],
        # unsupported: with friction the held box's reading never settled (0.85-1.49 x 3M/(2L), |F_y| up to
        # 0.12 |F_z|, measured), so the backend reports no force and its note says why
        "propped_friction": [dict(settings={"elements_length": 10, "elements_thickness": 1}, force=0.03,
                                  scenario=knife(), xfail="contact force unsupported with friction")],
        "unshipped": dict(quick=True, unsupported="drag and added mass"),
    }

    @classmethod
    def version(cls) -> str:
        return _pybullet_version()

    def build(self) -> None:
        sc = self.scenario
        f = sc.finger
        shape = mesh_shape(self.settings)
        self.points, tets = strip_tet_mesh(f.length, f.width, f.thickness, *shape)
        self.actuation = actuation.Actuation(sc)
        h_min = min(f.length / shape[0], f.width / shape[1], f.thickness / shape[2])
        nu = f.poisson_ratio
        c_p = math.sqrt(f.youngs_modulus * (1 - nu) / ((1 + nu) * (1 - 2 * nu)) / f.density)
        self.dt = self.fitted_step(self.settings["cfl"] * h_min / c_p)  # output times fall on steps
        self.p, self.cid = _connect()
        p, cid = self.p, self.cid
        p.resetSimulation(p.RESET_USE_DEFORMABLE_WORLD, physicsClientId=cid)
        p.setTimeStep(self.dt, physicsClientId=cid)
        # buoyancy as reduced gravity: the medium's weight share is taken off every node's load
        self.g = physics.net_weight_per_length(sc) / f.mass_per_length
        p.setGravity(*self.g, physicsClientId=cid)
        self.body = self._load_soft_body(f, tets)
        self.cap = self._make_cap(f)
        self.theta = 0.0
        self.tip_damper = f.bending_viscosity / f.length  # [N*m*s]
        self.boxes, self.holds, self.box_mass = self._held_boxes()
        self.s, self.section = stations(self.scenario.finger.length, *shape)
        self.notes.append(f"{len(tets)} linear tets ({shape[0]}x{shape[1]}x{shape[2]} hexahedra x 6), "
                          f"{len(self.points)} nodes, dt = {self.dt:.3g} s; linear tets lock in bending "
                          "(far too stiff when coarse, more so at nu near 0.5)")
        self.notes.append("Neo-Hookean mu = E/(2(1+nu)), lambda = E nu/((1+nu)(1-2nu)), every node the same mass; "
                          "actuator moment and bending damping c/L * theta_dot as a couple on a rigid cap anchored "
                          f"to the tip face (cap mass {self.settings['cap_mass']:g} x the finger's, weight cancelled)")
        self.frictional = sc.frictional
        if self.frictional:
            self.notes.append(FRICTION_FORCE_UNMEASURED)
        elif self.boxes:
            self.notes.append("contact force: reaction of the fixed constraints holding the boxes, minus their weight")

    def _load_soft_body(self, f, tets) -> int:
        """Write the mesh to a temporary .vtk, load it as a Neo-Hookean body and anchor the x = 0 nodes."""
        p, cid = self.p, self.cid
        self.tmp = tempfile.TemporaryDirectory(prefix="trhbench_pybullet_")
        path = os.path.join(self.tmp.name, "finger.vtk")
        write_vtk(path, self.points, tets)
        E, nu = f.youngs_modulus, f.poisson_ratio
        body = p.loadSoftBody(path, basePosition=[0, 0, 0], scale=1.0, mass=f.mass_per_length * f.length,
                              useNeoHookean=1, NeoHookeanMu=E / (2 * (1 + nu)),
                              NeoHookeanLambda=E * nu / ((1 + nu) * (1 - 2 * nu)), NeoHookeanDamping=0.0,
                              # Bullet's soft-rigid friction is kDF times the box's: 1 here, mu on each box
                              collisionMargin=f.thickness / 20, useSelfCollision=0, frictionCoeff=1.0,
                              physicsClientId=cid)
        nodes = self._nodes_of(body)
        if nodes.shape != self.points.shape or not np.allclose(nodes, self.points, atol=1e-9):
            raise RuntimeError("loadSoftBody reordered or moved the mesh nodes")
        for i in np.flatnonzero(self.points[:, 0] <= 1e-12):
            p.createSoftBodyAnchor(body, int(i), -1, -1, physicsClientId=cid)
        return body

    def _make_cap(self, f) -> int:
        """A rigid h x b x h box just beyond the tip, anchored to every tip-face node, colliding with nothing."""
        p, cid = self.p, self.cid
        self.cap_mass = self.settings["cap_mass"] * f.mass_per_length * f.length
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[f.thickness / 2, f.width / 2, f.thickness / 2],
                                       physicsClientId=cid)
        cap = p.createMultiBody(self.cap_mass, shape, -1, [f.length + f.thickness / 2, 0, 0], [0, 0, 0, 1],
                                physicsClientId=cid)
        p.setCollisionFilterGroupMask(cap, -1, 0, 0, physicsClientId=cid)
        p.setCollisionFilterPair(self.body, cap, -1, -1, 0, physicsClientId=cid)
        for i in np.flatnonzero(self.points[:, 0] >= f.length - 1e-12):
            p.createSoftBodyAnchor(self.body, int(i), cap, -1, physicsClientId=cid)
        return cap

    def _held_boxes(self):
        """Obstacles as dynamic boxes held in place by fixed constraints, whose force can be read."""
        p, cid, sc = self.p, self.cid, self.scenario
        mass = sc.finger.mass_per_length * sc.finger.length  # its weight is subtracted: keep it small
        boxes = _add_boxes(p, cid, sc, mass)
        holds = [p.createConstraint(body, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], list(ob.position),
                                    physicsClientId=cid) for body, ob in zip(boxes, sc.obstacles)]
        return boxes, holds, mass

    def _nodes_of(self, body) -> np.ndarray:
        data = self.p.getMeshData(body, -1, flags=self.p.MESH_DATA_SIMULATION_MESH, physicsClientId=self.cid)
        return np.asarray(data[1], float)

    def advance(self, t_s: float) -> None:
        dt, p, cid, cap = self.dt, self.p, self.cid, self.cap
        target = int(round(t_s / dt))
        lift = [-self.cap_mass * g for g in self.g]
        moment = self.actuation.moment
        clock, spent = time.perf_counter, 0.0
        while self.steps < target:
            position, orientation = p.getBasePositionAndOrientation(cap, physicsClientId=cid)
            turn = pitch(p, orientation) - self.theta
            self.theta += turn - 2 * math.pi * round(turn / (2 * math.pi))  # unwrapped past +-180 deg
            rate = p.getBaseVelocity(cap, physicsClientId=cid)[1][1]
            couple = moment(self.steps * dt, self.theta) - self.tip_damper * rate
            p.applyExternalTorque(cap, -1, [0.0, couple, 0.0], p.WORLD_FRAME, physicsClientId=cid)
            p.applyExternalForce(cap, -1, lift, position, p.WORLD_FRAME, physicsClientId=cid)
            t0 = clock()
            p.stepSimulation(physicsClientId=cid)
            spent += clock() - t0  # Bullet's step only: the cap's moment and lift are adapter
            self.steps += 1
        self.engine.s += spent

    def _box_force(self) -> np.ndarray:
        """Net force of the finger on the boxes [N]: minus the holding forces, minus the boxes' weight."""
        held = sum(np.asarray(self.p.getConstraintState(c, physicsClientId=self.cid)[:3]) for c in self.holds)
        return -held - len(self.boxes) * self.box_mass * self.g  # the world gravity set in build

    def observe(self) -> Observation:
        nodes = self._nodes_of(self.body)
        # a finger clamped at the origin cannot reach beyond twice its length: anything else is a blow-up
        if not np.all(np.isfinite(nodes)) or np.abs(nodes).max() > 2 * self.scenario.finger.length:
            raise RuntimeError(f"soft body diverged at t = {self.steps * self.dt:g} s (dt = {self.dt:.3g} s)")
        centre = nodes[self.section].mean(axis=1)
        force = self._box_force() if self.boxes and not self.frictional else None
        return Observation(self.s.copy(), centre[:, 0], centre[:, 2], self.theta, force)

    def close(self) -> None:
        if getattr(self, "cid", None) is not None:
            self.p.disconnect(physicsClientId=self.cid)
            self.cid = None
        if getattr(self, "tmp", None) is not None:
            self.tmp.cleanup()
            self.tmp = None

    def bare_step(self):
        """stepSimulation on this soft body from its current state, the cap's last couple held (no
        couple update or cap-state read per step)."""
        import functools

        return functools.partial(self.p.stepSimulation, physicsClientId=self.cid)
