"""The analytic model as backends: the quasi-static elastica (the reference itself) and the seed's
constant-curvature Lagrangian dynamics (§3.2), so that the harness, metrics and viewer run
without any simulator and the seed's own dynamic model is scored like an engine."""
from __future__ import annotations

import numpy as np

from trhbench.backends.base import Backend, Observation, Unsupported, claims
from trhbench.backends.contract_cases import BOX_13
from trhbench.physics.torque import ModelRangeError
from trhbench.reference import model
from trhbench.spec import units
from trhbench.spec.fields import Integer, Quantity


class QuasiStaticElastica(Backend):
    """Planar elastica (solve_bvp) at each output time, continued along the load path; no inertia."""

    settings_schema = {"points": Integer(41, "centreline points reported", ge=3, le=10000)}
    quasi_static = True
    models_buoyancy = models_obstacles = reports_contact_force = True
    models_friction = True  # Coulomb contact on box faces (trhbench.reference.contact), through model.QuasiStatic
    models_square_tip = models_contact_thickness = True  # the reference models both (trhbench.reference.contact)
    models_point_loads = True  # the reference's discrete rod takes them (trhbench.reference.contact)
    batch_safe = True  # plain Python and SciPy: nothing outlives a case
    models_out_of_plane_gravity = False
    why_not = {"models_out_of_plane_gravity": "the reference is planar"}
    # bench validate claims on the 90th percentile, measured on seed 1 (n = 20) at the defaults, with 25 % margin
    validation_claims = claims(
        tip=dict(free_bending=0.01, hydrostatics=0.01, narrow_support=0.01, frictional_support=0.01, tip_on_face=0.01, frictional_tip=0.01),
        force=dict(narrow_support=0.01, frictional_support=0.01, tip_on_face=0.01, frictional_tip=0.01),
    )
    validation_unsupported = {
        "motion_in_fluid": "quasi-static: no inertia, drag or added mass (traj RMS 13 % median on seed 1); it is the static reference, not a dynamic model",
    }
    contract = {
        "arc": [dict(settings={}, scenario=dict(moment="5 mN*m", duration=0.3), tip=1e-6, shape=1e-6)],
        # measured 1.7e-4 under 3 M / (2 L): the elastica's own departure from small deflection
        "propped": [dict(settings={}, scenario=dict(moment="1 mN*m", box=BOX_13, duration=1.0, interval=0.5),
                         force=1e-3, tangential=1e-9)],
        # refused: "friction at a box edge or corner is not modelled by the reference"
        "propped_friction": [],
        "unshipped": dict(settings={}),  # the reference now resolves Coulomb friction
    }

    @classmethod
    def version(cls) -> str:
        import scipy

        return f"scipy {scipy.__version__}"

    def build(self) -> None:
        self.path = model.QuasiStatic(self.scenario)
        self.shape = self._step(0.0)
        self.notes.append("quasi-static: no inertia, drag or added mass (they vanish at equilibrium)")

    def advance(self, t_s: float) -> None:
        self.shape = self._step(t_s)
        self.steps = self.path.solves

    def _step(self, t_s: float):
        try:
            with self.engine:  # the continuation of solve_bvp solves is this backend's engine
                return self.path.step(t_s)
        except ModelRangeError as exc:  # the reference's own limit: no number to give, not a failure
            raise Unsupported(f"no reference can be had at t = {t_s:g} s: {exc}") from exc

    def observe(self) -> Observation:
        sh, n = self.shape, self.settings["points"]
        idx = np.linspace(0, len(sh.s) - 1, n).round().astype(int)
        force = sh.contact_force if self.scenario.obstacles else None
        return Observation(sh.s[idx], sh.x[idx], sh.z[idx], sh.tip_angle, force)


class ConstantCurvatureLagrangian(Backend):
    """The seed's Lagrangian model: one curvature coordinate, added mass, buoyancy, drag (DOP853)."""

    settings_schema = {
        "points": Integer(41, "centreline points reported", ge=3, le=10000),
        "rtol": Quantity(1e-8, "relative tolerance of solve_ivp", units.NONE, gt=0, lt=1),
    }
    quick_settings = {"rtol": 1e-6}
    models_drag = models_added_mass = models_buoyancy = True
    models_obstacles = models_out_of_plane_gravity = False
    models_point_loads = True  # their generalised force on the arc's one coordinate (an arc, not the elastica)
    batch_safe = True  # plain Python and SciPy: nothing outlives a case
    why_not = {"models_obstacles": "the constant-curvature model (seed §3.2) has no contact",
               "models_out_of_plane_gravity": "the model is planar"}
    # bench validate claims on the 90th percentile, measured on seed 1 (n = 20) at the defaults, with 25 % margin
    validation_claims = claims(
        tip=dict(free_bending=7, hydrostatics=2),
        traj=dict(motion_in_fluid=(20, 15)),
    )
    contract = {  # dynamic: settled after 2 s
        "arc": [dict(settings={}, scenario=dict(moment="5 mN*m", duration=2.0, interval=0.1), tip=1e-6, shape=1e-6)],
        "propped": [],  # no contact: refused in (c)
        "propped_friction": [],  # no contact
        "unshipped": dict(settings={}, unsupported="no contact"),
    }

    @classmethod
    def version(cls) -> str:
        import scipy

        return f"scipy {scipy.__version__}"

    def build(self) -> None:
        self.lagrangian = model.Lagrangian(self.scenario)
        self.t, self.y = 0.0, np.zeros(2)

    def advance(self, t_s: float) -> None:
        from scipy.integrate import solve_ivp

        rtol = self.settings["rtol"]
        with self.engine:  # solve_ivp (with the model's right-hand side) is this backend's engine
            sol = solve_ivp(self.lagrangian.rhs, (self.t, t_s), self.y, method="DOP853", rtol=rtol, atol=rtol * 1e-3)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed: {sol.message}")
        self.t, self.y = t_s, sol.y[:, -1]
        self.steps += sol.t.size - 1

    def observe(self) -> Observation:
        s, x, z = self.lagrangian.centreline(self.y[0], self.settings["points"])
        return Observation(s, x, z, float(self.y[0] * self.lagrangian.L), None)
