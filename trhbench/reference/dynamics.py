"""Converged dynamic reference: the planar inextensible Kirchhoff rod of docs/physics.md in time.

The curvature is a Legendre series in arclength, kappa(s, t) = sum_k a_k(t) P_k(2 s / L - 1),
so the clamp phi(0) = 0 holds by construction and the tip angle is L a_0. The unknowns are the
modal coordinates of the straight rod in that space (mass matrix near the identity). Lagrange's
equations (Ritz–Galerkin) with Gauss–Legendre quadrature give A(q) q_dd = Q(q, q_d, t); SciPy's
Radau integrates them with a central-difference Jacobian evaluated in one vectorised call.
Conventions as in `trhbench.reference.model`: (u, v) = (x, -z) internally, phi from +x toward -z, SI units.
See docs/dynamic-reference.md.
"""
from __future__ import annotations

import math
import time

import numpy as np
from numpy.polynomial import legendre
from scipy.integrate import OdeSolution, solve_ivp
from scipy.linalg import eigh

from trhbench import physics
from trhbench.physics import actuation
from trhbench.physics.torque import ModelRangeError
from trhbench.reference import model
from trhbench.spec import Scenario

DEFAULT_MODES = 12  # Legendre curvature modes; measured converged to ~1e-6 deg (docs/dynamic-reference.md)
DEFAULT_RTOL = 1e-8  # Radau relative tolerance
SPACE_REFINE = 1.5  # resolution factor of the error estimate's second solve
TIME_REFINE = 100.0  # tolerance factor of the error estimate's third solve
TARGET_ERROR_DEG = 0.01  # dynamic_reference refines until its own error estimate is below this
MAX_REFINEMENTS = 3
N_ACCUMULATED = 3  # extra states: damping and drag dissipation, actuator work [J]
METHOD = ("planar inextensible Kirchhoff rod, Legendre–Galerkin curvature (Ritz), Gauss–Legendre "
          "quadrature, Lagrangian added mass on the normal motion, scipy Radau")
_CACHE: dict = {}


def _check_supported(scenario: Scenario) -> None:
    if scenario.obstacles:
        raise ModelRangeError("dynamic reference: contact in time is not resolved yet; the transient is unscored")
    if abs(scenario.environment.gravity[1]) > 1e-12:
        raise ModelRangeError("dynamic reference: the planar rod needs gravity in the x–z plane")


def _cumulative_matrix(x: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Matrix taking values at Gauss nodes x to int_{-1}^{at} of their interpolant (spectral)."""
    to_coef = np.linalg.inv(legendre.legvander(x, len(x) - 1))
    return legendre.legval(at, legendre.legint(to_coef, lbnd=-1)).T


def _angle_basis(x: np.ndarray, n: int, length: float) -> np.ndarray:
    """phi at points x in [-1, 1] per unit curvature coefficient: (len(x), n) [m]."""
    return legendre.legval(x, legendre.legint(np.eye(n), lbnd=-1)).T * length / 2


class DynamicReference:
    """The rod of a scenario, discretised with `n_segments` Legendre curvature modes.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario; obstacles are refused (ModelRangeError), contact in time is not modelled.
    n_segments : int, optional
        Resolution: number of Legendre modes of the curvature (polynomial degree + 1).
    rtol : float, optional
        Relative tolerance of the Radau integrator; absolute tolerances scale with it.
    added_mass : {"lagrangian", "morison"}
        "lagrangian" (default): kinetic energy 1/2 m_a v_n^2 per length, i.e. the rate of the fluid
        momentum m_a v_n n plus the Munk couple -m_a v_n v_t (energy-consistent strip theory, as the
        seed's §3.2); "morison": the force -m_a (n . a) n only, for measuring what the choice changes.
    """

    def __init__(self, scenario: Scenario, n_segments: int | None = None, rtol: float | None = None,
                 *, added_mass: str = "lagrangian"):
        _check_supported(scenario)
        f, env = scenario.finger, scenario.environment
        self.scenario, self.act = scenario, actuation.Actuation(scenario)
        self.n = int(n_segments or DEFAULT_MODES)
        self.rtol = float(rtol or DEFAULT_RTOL)
        self.L, self.EI, self.c = f.length, f.bending_stiffness, f.bending_viscosity
        self.mu, self.ma = f.mass_per_length, physics.added_mass_per_length(scenario)
        if added_mass not in ("lagrangian", "morison"):
            raise ValueError(f"added_mass must be 'lagrangian' or 'morison', not {added_mass!r}")
        self.added_mass = added_mass
        self.gyroscopic = self.ma if added_mass == "lagrangian" else 0.0
        self.drag = 0.5 * env.drag_coefficient * env.fluid_density * f.width  # [kg/m^2]
        w = physics.net_weight_per_length(scenario)
        self.weight = complex(w[0], -w[2])  # net weight per length, (u, v) as u + i v [N/m]
        self._grid()

    def _grid(self) -> None:
        # 2n + 8 nodes integrate the quadratic forms of degree ~2n exactly and resolve exp(i phi)
        x, w = legendre.leggauss(2 * self.n + 8)
        self.x, self.w = x, w * self.L / 2
        legendre_basis = _angle_basis(x, self.n, self.L)
        self.cumint = _cumulative_matrix(x, x) * self.L / 2
        self.to_legendre, self.stiffness = self._straight_modes(legendre_basis)
        self.basis = legendre_basis @ self.to_legendre
        self.tip_row = self.L * self.to_legendre[0]  # tip angle L a_0 per modal coordinate [rad]
        omega1 = 1.8751**2 * math.sqrt(self.EI / (self.mu * self.L**4))
        unit = math.sqrt(self.mu * self.L) * self.L  # modal amplitude of an O(L) displacement [kg^0.5*m]
        scale = np.r_[np.full(self.n, unit), np.full(self.n, omega1 * unit), np.full(N_ACCUMULATED, self.EI / self.L)]
        self.atol = self.rtol * scale  # O(L) motion, its rate at omega_1, EI/L of energy
        self.point_loads = [self._point_load(ld) for ld in self.scenario.loads]

    def _point_load(self, load):
        """A [[loads]] force: the quadrature row integrating to its arclength, the modal basis of the
        angle there, its schedule and its direction (u + i v; a follower's in the local frame)."""
        at = np.array([2 * load.arclength / self.L - 1])
        row = _cumulative_matrix(self.x, at)[0] * self.L / 2
        angle = _angle_basis(at, self.n, self.L)[0] @ self.to_legendre
        return row, angle, actuation.Ramp(load.force), complex(load.direction[0], -load.direction[2]), load.kind == "follower"

    def _straight_modes(self, legendre_basis: np.ndarray):
        """Mass-normalised modes of the straight rod in Legendre coefficients, and omega^2 [1/s^2].

        Modal coordinates keep the mass matrix near the identity: in Legendre coefficients its
        condition number grows like n^4 (7e7 at n = 12) and Radau's Newton iteration stalls.
        """
        self.basis = legendre_basis
        zero = np.zeros((self.n, 1))
        mass = self._mass(self._kinematics(zero, zero))[0]
        omega2, vectors = eigh(np.diag(self.EI * self.L / (2 * np.arange(self.n) + 1)), mass)
        return vectors, omega2

    # ------------------------------------------------------------------ kinematics and forces

    def _kinematics(self, a: np.ndarray, ad: np.ndarray) -> dict:
        """Quadrature-point kinematics for states in columns: a, ad of shape (n, k)."""
        phi, phid = self.basis @ a, self.basis @ ad
        tang = np.exp(1j * phi)
        norm = 1j * tang
        nq, k = phi.shape
        jac = (self.cumint @ (norm[:, None, :] * self.basis[:, :, None]).reshape(nq, -1)).reshape(nq, self.n, k)
        vel = self.cumint @ (norm * phid)
        conv = -(self.cumint @ (tang * phid**2))  # dJ/dt a_d: centripetal part of the acceleration
        return {"phid": phid, "tang": tang, "norm": norm, "jn": _dot(norm[:, None], jac), "jt": _dot(tang[:, None], jac),
                "jac": jac, "vn": _dot(norm, vel), "vt": _dot(tang, vel), "cn": _dot(norm, conv), "ct": _dot(tang, conv)}

    def _mass(self, kin: dict) -> np.ndarray:
        """Generalised mass A (k, n, n): rod inertia plus added mass on the normal motion [kg*m^2]."""
        jn, jt = kin["jn"], kin["jt"]
        return (np.einsum("i,ikb,ilb->bkl", self.w * (self.mu + self.ma), jn, jn)
                + np.einsum("i,ikb,ilb->bkl", self.w * self.mu, jt, jt))

    def _moments(self, t: float, a: np.ndarray) -> np.ndarray:
        """Actuator moment M(t, theta_tip) per state column [N*m]."""
        return np.array([self.act.moment(t, float(th)) for th in self.tip_row @ a])

    def _forces(self, t: float, a: np.ndarray, ad: np.ndarray, kin: dict) -> np.ndarray:
        """Generalised forces Q (n, k) [N*m]: elastic, viscous, actuator, weight, drag, inertial."""
        jn, jt, vn, vt = kin["jn"], kin["jt"], kin["vn"], kin["vt"]
        inertial = (self.mu + self.ma) * kin["cn"][:, None] * jn + self.mu * kin["ct"][:, None] * jt
        # Lagrangian added mass T_a = 1/2 m_a v_n^2: gyroscopic terms from the turning normal
        gyro = self.gyroscopic * kin["phid"][:, None] * (vt[:, None] * jn + vn[:, None] * jt)
        weight = (np.conj(self.weight) * kin["jac"]).real
        drag = -self.drag * (np.abs(vn) * vn)[:, None] * jn
        q = np.einsum("i,ikb->kb", self.w, weight + drag + gyro - inertial)
        q -= self.gyroscopic * self.basis.T @ (self.w[:, None] * vn * vt)  # Munk couple
        q -= self.stiffness[:, None] * (a + self.c / self.EI * ad)
        q += self.tip_row[:, None] * self._moments(t, a)
        for row, angle, ramp, direction, follower in self.point_loads:
            f = ramp(t)
            if f:
                jac = np.einsum("i,ikb->kb", row, kin["norm"][:, None, :] * self.basis[:, :, None])  # d r_p / d q
                force = f * direction * (np.exp(1j * (angle @ a)) if follower else 1.0)
                q += (np.conj(force) * jac).real
        return q

    def _power(self, t: float, a: np.ndarray, ad: np.ndarray, kin: dict) -> np.ndarray:
        """Rates [W] of damping dissipation, drag dissipation and actuator work, (3, k)."""
        damping = self.c / self.EI * np.sum(self.stiffness[:, None] * ad**2, axis=0)
        drag = self.drag * np.einsum("i,ib->b", self.w, np.abs(kin["vn"]) ** 3)
        return np.vstack([damping, drag, self._moments(t, a) * (self.tip_row @ ad)])

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """d/dt of the state [a, a_d, E_damping, E_drag, W_actuator]; y of shape (m,) or (m, k)."""
        cols = y.reshape(y.shape[0], -1)
        a, ad = cols[: self.n], cols[self.n: 2 * self.n]
        kin = self._kinematics(a, ad)
        q = self._forces(t, a, ad, kin)
        acc = np.linalg.solve(self._mass(kin), q.T[..., None])[..., 0].T
        return np.vstack([ad, acc, self._power(t, a, ad, kin)]).reshape(y.shape)

    def jacobian(self, t: float, y: np.ndarray) -> np.ndarray:
        """d(rhs)/dy by central differences in one vectorised call; the accumulated energies feed
        back into nothing, so their columns are exactly zero (scipy's num_jac inflates its step there)."""
        m = 2 * self.n
        step = 1e-6 * np.maximum(np.abs(y[:m]), self.atol[:m] / self.rtol)
        probes = y[:, None] + np.vstack([np.diag(step), np.zeros((N_ACCUMULATED, m))]) * np.r_[1, -1][:, None, None]
        f = self.rhs(t, np.hstack(list(probes)))
        jac = np.zeros((y.size, y.size))
        jac[:, :m] = (f[:, :m] - f[:, m:]) / (2 * step)
        return jac

    # ------------------------------------------------------------------ analysis

    def linear_modes(self, count: int = 3) -> tuple[np.ndarray, np.ndarray]:
        """Small-amplitude modes about the straight rod (no gravity prestress).

        Returns angular frequencies [rad/s] and shapes (count, n) of curvature coefficients [1/m]
        normalised to a tip angle of 1 rad, usable as `y0` amplitudes in `solve`.
        """
        zero = np.zeros((self.n, 1))
        mass = self._mass(self._kinematics(zero, zero))[0]
        omega2, vectors = eigh(np.diag(self.stiffness), mass)
        shapes = self.to_legendre @ vectors[:, :count] / (self.tip_row @ vectors[:, :count])
        return np.sqrt(omega2[:count]), shapes.T

    def state_vector(self, curvature_coef=None, rate_coef=None) -> np.ndarray:
        """Initial state [a, a_d, 0, 0, 0] from curvature coefficients [1/m] and rates [1/(m*s)]."""
        y = np.zeros(2 * self.n + N_ACCUMULATED)
        if curvature_coef is not None:
            y[: self.n] = np.linalg.solve(self.to_legendre, curvature_coef)
        if rate_coef is not None:
            y[self.n: 2 * self.n] = np.linalg.solve(self.to_legendre, rate_coef)
        return y

    def _breaks(self, t_end: float) -> np.ndarray:
        """Times where the load has a kink (schedule knots, membrane pressure crossing zero) [s]."""
        act = self.scenario.actuator
        times, values = (act.pressure or act.moment)
        times, values = np.asarray(times, float), np.asarray(values, float)
        cuts = list(times) + [k for load in self.scenario.loads for k in load.force[0]]
        if act.pressure:
            p = values + self.act.pressure_offset
            for t0, t1, p0, p1 in zip(times, times[1:], p, p[1:]):
                if p0 * p1 < 0:
                    cuts.append(t0 + (t1 - t0) * p0 / (p0 - p1))
        inner = [t for t in cuts if 0.0 < t < t_end]
        return np.unique(np.r_[0.0, inner, t_end])

    def solve(self, t_out, y0=None) -> "DynamicSolution":
        """Integrate from rest and straight (or from the state `y0`) over the output times.

        Parameters
        ----------
        t_out : array_like
            Output times [s], increasing, starting at 0.
        y0 : ndarray, optional
            Initial state from `state_vector`.
        """
        t_out = np.asarray(t_out, float)
        y = self.state_vector() if y0 is None else np.asarray(y0, float)
        start, pieces, steps = time.perf_counter(), [], 0
        breaks = self._breaks(float(t_out[-1]))
        for t0, t1 in zip(breaks, breaks[1:]):
            sol = solve_ivp(self.rhs, (t0, t1), y, method="Radau", rtol=self.rtol, atol=self.atol,
                            jac=self.jacobian, dense_output=True, vectorized=True)
            if not sol.success:
                raise ModelRangeError(f"dynamic reference: Radau failed at t = {sol.t[-1]:.4g} s: {sol.message}")
            pieces.append(sol.sol)
            y, steps = sol.y[:, -1], steps + sol.t.size - 1
        info = {"n_segments": self.n, "rtol": self.rtol, "solver": "scipy Radau", "steps": steps,
                "wall_s": time.perf_counter() - start, "added_mass": self.added_mass, "method": METHOD}
        return DynamicSolution(self, _join(pieces), t_out, info)


def _dot(unit: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """Real dot product of complex-encoded planar vectors."""
    return (np.conj(unit) * vec).real


def _join(pieces: list) -> OdeSolution:
    """One dense output from the dense outputs of consecutive intervals."""
    ts = np.concatenate([pieces[0].ts] + [p.ts[1:] for p in pieces[1:]])
    return OdeSolution(ts, [f for p in pieces for f in p.interpolants])


class DynamicSolution:
    """Trajectory of the dynamic reference.

    Attributes
    ----------
    t_s : ndarray (n,)
        Output times [s].
    tip_angle_rad : ndarray (n,)
        Tip angle phi(L) [rad], positive curling toward -z.
    tip_x_m, tip_z_m : ndarray (n,)
        Tip position [m].
    error_deg : float
        Self-reported error: largest tip-angle difference over the run between this solve and
        solves at finer resolution and tighter tolerance [deg]; NaN for a single solve.
    info : dict
        n_segments, rtol, solver, steps, wall_s [s], method (and the error's parts once estimated).
    """

    def __init__(self, reference: DynamicReference, dense: OdeSolution, t_out: np.ndarray, info: dict):
        self.reference, self.dense, self.info = reference, dense, info
        self.t_s = t_out
        self.tip_angle_rad = reference.tip_row @ dense(t_out)[: reference.n]
        tips = [self._centreline(self.state(t), np.array([1.0])) for t in t_out]
        self.tip_x_m = np.array([tip[1][0] for tip in tips])
        self.tip_z_m = np.array([tip[2][0] for tip in tips])
        self.error_deg = float("nan")

    def state(self, t: float) -> np.ndarray:
        """State vector [a, a_d, E_damping, E_drag, W_actuator] at time t [s] (dense output)."""
        return self.dense(float(t))

    def _centreline(self, y: np.ndarray, sigma: np.ndarray):
        """phi [rad], x, z [m] at sigma = s / L, positions integrated spectrally."""
        ref = self.reference
        x = 2 * sigma - 1
        tang = np.exp(1j * (ref.basis @ y[: ref.n]))
        r = _cumulative_matrix(ref.x, x) @ tang * ref.L / 2
        return _angle_basis(x, ref.n, ref.L) @ (ref.to_legendre @ y[: ref.n]), r.real, -r.imag

    def at(self, t: float, n_points: int = 201) -> dict:
        """Centreline at time t [s]: s_m, x_m, z_m [m], curvature_1pm [1/m], tip_angle_rad [rad]."""
        ref, y = self.reference, self.state(t)
        sigma = np.linspace(0.0, 1.0, n_points)
        phi, x, z = self._centreline(y, sigma)
        kappa = legendre.legval(2 * sigma - 1, ref.to_legendre @ y[: ref.n])
        return {"s_m": sigma * ref.L, "x_m": x, "z_m": z, "curvature_1pm": kappa, "tip_angle_rad": float(phi[-1])}

    def energy(self, t: float) -> dict:
        """Energy account at time t [J] (point loads' work not included): kinetic (with added mass), elastic, potential (net weight),
        damping and drag dissipated so far, actuator work done so far."""
        ref, y = self.reference, self.state(t)
        a, ad = y[: ref.n, None], y[ref.n: 2 * ref.n, None]
        kin = ref._kinematics(a, ad)
        kinetic = 0.5 * float(ad[:, 0] @ ref._mass(kin)[0] @ ad[:, 0])
        r = ref.cumint @ kin["tang"][:, 0]
        potential = -float(ref.w @ (np.conj(ref.weight) * r).real)
        elastic = 0.5 * float(ref.stiffness @ a[:, 0] ** 2)
        damping, drag, work = y[2 * ref.n:]
        return {"kinetic": kinetic, "elastic": elastic, "potential": potential, "damping": float(damping),
                "drag": float(drag), "actuator_work": float(work)}


def _max_diff_deg(a: DynamicSolution, b: DynamicSolution) -> float:
    return float(np.degrees(np.max(np.abs(a.tip_angle_rad - b.tip_angle_rad))))


def estimate_error(scenario: Scenario, t_out, n_segments: int, rtol: float) -> DynamicSolution:
    """Solve at (n, rtol) and report in error_deg the larger tip-angle difference to (1.5 n, rtol)
    and to (n, rtol / 100) over the run [deg]."""
    base = DynamicReference(scenario, n_segments, rtol).solve(t_out)
    space = DynamicReference(scenario, math.ceil(SPACE_REFINE * n_segments), rtol).solve(t_out)
    tight = DynamicReference(scenario, n_segments, rtol / TIME_REFINE).solve(t_out)
    parts = {"space_error_deg": _max_diff_deg(base, space), "time_error_deg": _max_diff_deg(base, tight)}
    base.error_deg = max(parts.values())
    base.info.update(parts, error_wall_s=space.info["wall_s"] + tight.info["wall_s"])
    return base


def dynamic_reference(scenario: Scenario, t_out) -> DynamicSolution:
    """The converged default: refine resolution and tolerance until error_deg < TARGET_ERROR_DEG.

    Cached in memory by spec_hash and output times. Raises ModelRangeError when the scenario is
    outside the reference (obstacles) or it does not converge.
    """
    t_out = np.asarray(t_out, float)
    key = (scenario.spec_hash, t_out.tobytes())
    if key not in _CACHE:
        n, rtol = DEFAULT_MODES, DEFAULT_RTOL
        for _ in range(MAX_REFINEMENTS):
            sol = estimate_error(scenario, t_out, n, rtol)
            if sol.error_deg < TARGET_ERROR_DEG:
                break
            n, rtol = math.ceil(SPACE_REFINE * n), rtol / 10
        else:
            raise ModelRangeError(f"dynamic reference did not converge: error {sol.error_deg:.3g} deg")
        _CACHE[key] = sol
    return _CACHE[key]
