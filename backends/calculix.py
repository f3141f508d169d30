"""CalculiX (ccx) backend: the finger as a 3-D hex-meshed solid, NLGEOM static steps along the load
path, the pneumatic moment as an end couple on a rigid tip face, fixed boxes as contact pairs.

The deck comes from `trhbench.interop.abaqus` (dialect "calculix"); ccx runs it in a temporary folder and
the displacements and the obstacles' reactions are read back from the .dat file.
"""
from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path

import numpy as np

from trhbench.backends.base import Backend, Observation, Unsupported, claims
from trhbench.backends.contract_cases import knife
from trhbench.backends.fem import mesh_settings, mesh_shape
from trhbench.interop import abaqus, ccx
from trhbench.physics import actuation
from trhbench.physics.torque import ModelRangeError
from trhbench.reference import model
from trhbench.spec import units
from trhbench.spec.fields import Choice, Integer, Quantity

MAX_STEP = 0.5  # (rad) largest secant correction of a tip rotation, against overshoot past a fold
class CalculixSolid(Backend):
    """3-D solid finger in CalculiX: one static step per solve time, the moment iterated on theta."""

    requires = ()  # an executable, not a Python package: see missing()
    quasi_static, models_drag, models_added_mass = True, False, False  # static steps: no inertia
    models_buoyancy = models_obstacles = models_friction = models_out_of_plane_gravity = True
    models_square_tip = True  # finger.tip: the solid's own end face, or a rigid half-cylinder cap
    models_point_loads = True  # dead [[loads]] as *CLOAD on the cross-sections around the arclength; followers refused
    why_not = {"models_contact_thickness": "the solid's own surface is its contact surface",
               # a free body has no static equilibrium until contacts fix its six rigid motions
               **dict.fromkeys(("models_several_fingers", "models_free_bodies"), "a static step cannot hold a free body")}
    validation_subset = 5  # bench validate: the first 5 cases of each family (about 20 s a case at the defaults)
    # claims on the 90th percentile, measured on seed 1 (5 cases a family) at the defaults, with 25 % margin
    # rounded up: the solid at nu > 0 is stiffer than the beam (median 3.8 %: docs/backends/calculix.md)
    validation_claims = claims(tip=dict(free_bending=7, hydrostatics=7, narrow_support=7, frictional_support=7),
                               force=dict(narrow_support=5, frictional_support=4))
    validation_unsupported = {
        "motion_in_fluid": "quasi-static: no inertia, drag or added mass (traj RMS 11 % median on seed 1); only the settled state compares",
        "tip_on_face": "ccx finds no contact in 2 of 5 seed-1 cases (F = 0, the finger ends past the face at its free angle, "
                       "tip +36 %), also at 5 % increments: docs/backends/calculix.md, contact families",
        "frictional_tip": "ccx finds no contact in 1 of 5 seed-1 cases (F = 0, tip +40 %); the others read F -6 % to -11 %: "
                          "docs/backends/calculix.md, contact families",
    }
    reports_contact_force = True
    settings_schema = {
        "element": Choice("C3D8I", "hex element: C3D8I (incompatible modes) or C3D20R", abaqus.ELEMENTS),
        **mesh_settings(40, 4, width=2, length_note="C3D8I or C3D20R elements, one per hexahedron", least_length=2),
        "material": Choice("linear", "linear elastic (St Venant-Kirchhoff under NLGEOM) or "
                           "compressible neo-Hookean, both from E and nu", abaqus.MATERIALS),
        "solve_times": Integer(5, "evenly spaced static solves over the duration (plus schedule knots)", ge=1, le=1000),
        "theta_tolerance": Quantity(1e-3, "the secant on the tip rotation stops when L |M_fem - M_act| "
                                    "/ EI is below this [rad]", units.NONE, gt=0),
        # friction_slide took 11: the stuck tip's dM/dtheta is ~12 EI/L, kinked where it starts to slip
        "max_iterations": Integer(20, "most ccx runs of the secant on the tip rotation", ge=1, le=100),
        "contact_stiffness": Quantity(20.0, "contact penalty slope as a multiple of E / element size",
                                      units.NONE, gt=0),
        "initial_increment": Quantity(0.25, "first increment as a fraction of each step", units.NONE,
                                      gt=0, le=1),
        "threads": Integer(1, "OMP_NUM_THREADS of ccx", ge=1, le=256),
        "timeout": Quantity(600.0, "wall-clock limit of one ccx run", units.TIME, gt=0),
    }
    quick_settings = {"elements_length": 20, "elements_thickness": 4, "solve_times": 2}  # 2 through h lost the frictional grasp's secant
    contract = {
        "arc": [dict(settings={"elements_length": 20, "elements_width": 2, "elements_thickness": 2, "solve_times": 1},
                     scenario=dict(moment="15 mN*m", duration=1.0, finger=dict(poisson_ratio=0.0)),
                     tip=0.01, tip_position=0.01)],  # nu = 0: a solid in pure bending is the beam
        "propped": [dict(settings={"elements_length": 20, "elements_width": 2, "elements_thickness": 2,
                                   "solve_times": 1},
                         force=0.03, tangential=0.05, contact=(0.099, 0.1),  # on the last 1 mm
                         scenario=dict(load="weight", duration=1.0, finger=dict(poisson_ratio=0.0, tip=f'"{tip}"'),
                                       box=(("20 mm", "40 mm", "20 mm"), ("109 mm", "0 mm", "-13 mm"))))
                    for tip in ("square", "rounded")],
        # measured +0.3 % at the edge's far end, |F_x| / |F_z| 0.300
        "propped_friction": [dict(settings={"elements_length": 20, "elements_width": 2, "elements_thickness": 2,
                                            "solve_times": 1}, force=0.03,
                                  scenario=knife(duration=1.0, finger={"poisson_ratio": 0.0}))],
        "unshipped": dict(quick=True),
    }

    @classmethod
    def missing(cls) -> list[str]:
        """What this backend needs that is not installed (empty when it can run)."""
        return [] if ccx.installed() else ["ccx executable (apt-get install calculix-ccx)"]

    @classmethod
    def version(cls) -> str:
        found = ccx.version()
        return "ccx not installed" if found is None else f"CalculiX {found}"

    def build(self) -> None:
        if self.missing():
            raise RuntimeError("CalculiX is not installed: " + "; ".join(self.missing()))
        s, f = self.settings, self.scenario.finger
        if any(ld.kind == "follower" for ld in self.scenario.loads):
            raise Unsupported("follower point loads: ccx's *CLOAD keeps its direction through a static step, so "
                              "a follower's turn with the finger would need an outer iteration; dead loads only")
        self.mesh = abaqus.finger_mesh(f, *mesh_shape(s), s["element"])
        self.times = np.concatenate([[0.0], abaqus.solve_times(self.scenario, s["solve_times"])])
        self.act = actuation.Actuation(self.scenario)
        self.step_times, self.state_of = self._distinct_loads()
        self.stations = self.mesh.stations()  # node ids per cross-section, clamp to tip
        self.faces = self._section_faces()
        self.workdir = Path(tempfile.mkdtemp(prefix="trhbench-ccx-"))
        self.solution = None
        self.current = 0
        self.ccx_seconds = 0.0  # wall time inside ccx itself, to measure the adapter's overhead
        self.ccx_runs = 0  # ccx runs the tip moment balance took (its secant iterations)
        self.notes += self._modelling_notes()

    def _modelling_notes(self) -> list[str]:
        s, sc = self.settings, self.scenario
        notes = [f"3-D solid: {s['elements_length']}x{s['elements_width']}x{s['elements_thickness']} "
                 f"{s['element']}, {s['material']} material from E and nu = {sc.finger.poisson_ratio:g}; "
                 "a solid with nu > 0 is stiffer in bending than the beam's EI (anticlastic and clamp "
                 "restraint), see docs/backends/calculix.md",
                 "moment: rigid tip face (*RIGID BODY); its rotation is prescribed and iterated (secant) "
                 "until the reaction moment equals M(t, theta) (ccx's moment-loaded rigid body diverges "
                 "beyond ~100 deg)" + ("; the tip's rotations about x and z are held (zero in the planar "
                 "equilibrium; they stop an out-of-plane mode ccx does not converge on)"
                 if sc.environment.gravity[1] == 0 else ""),
                 "static: solved at t = " + ", ".join(f"{t:g}" for t in self.times) + " s only (a time "
                 "whose load equals the previous one reuses its state); between solves the last solution "
                 "is reported; no inertia or damping"]
        if sc.fluid_loads_matter:
            notes.append("fluid: buoyancy as the net density in *DLOAD GRAV; drag and added mass are "
                         "left out, so only the final (settled) state is comparable, not the transient")
        if sc.obstacles:
            notes.append("contact: penalty contact with fixed boxes; " + (
                "the tip carries a rigid half-cylinder of radius thickness/2 (C3D6 wedges, part of the rigid "
                "tip) in place of its end face" if sc.finger.tip == "rounded" else "the square tip's own end face"))
        return notes

    def _distinct_loads(self):
        """Times that need a ccx step (the load changed since the last one) and, per solve time, the
        index of its step (-1: the unloaded rest state). ccx cannot converge a step without change."""
        act = self.act
        points = lambda t: tuple(abaqus.load_magnitudes(self.scenario, [t])[0])
        actuator = (lambda t: act.supply(t)) if act.supply else (lambda t: act.prescribed(t))
        load = lambda t: (actuator(t), points(t))
        rest = (0.0, tuple(0.0 for _ in self.scenario.loads))
        previous = None if self.scenario.environment.g > 0 else rest  # rest state = no load, no gravity
        step_times, state_of = [], []
        for t in self.times:
            if previous is None or load(t) != previous:
                step_times.append(t)
                previous = load(t)
            state_of.append(len(step_times) - 1)
        return np.array(step_times), state_of

    def advance(self, t_s: float) -> None:
        if self.solution is None:
            self.solution = self._solve_path()
        self.current = int(np.searchsorted(self.times, t_s + 1e-9, side="right") - 1)

    def observe(self) -> Observation:
        index = self.state_of[self.current]
        disp, force = self.solution[index] if self.solution and index >= 0 else (None, None)
        pos = self.mesh.coords + (0.0 if disp is None else disp)
        centre = np.array([pos[ids - 1].mean(axis=0) for ids in self.stations])
        s = np.array([self.mesh.coords[ids[0] - 1, 0] for ids in self.stations])
        contact = None if not self.scenario.obstacles else (np.zeros(3) if force is None else force)
        return Observation(s, centre[:, 0], centre[:, 2], self._tip_angle(pos), contact)

    def close(self) -> None:
        shutil.rmtree(getattr(self, "workdir", ""), ignore_errors=True)

    # ------------------------------------------------------------------------- the load path

    def _solve_path(self) -> list:
        """Secant on the tip rotation of every solve time until the rigid tip's reaction moment
        equals the actuator's M(t, theta); returns (disp, contact force) per solve time."""
        f, s = self.scenario.finger, self.settings
        if not len(self.step_times):
            return []  # never loaded: the rest state throughout
        stiffness = f.bending_stiffness / f.length  # beam estimate of dM/dtheta, for the first step only
        theta = self._moments(np.zeros(len(self.step_times))) / stiffness
        history = []
        for run in range(1, s["max_iterations"] + 1):
            states, reaction = self._run_ccx(theta)
            residual = reaction - self._moments(theta)
            error = float(np.max(np.abs(residual)) / stiffness)
            if error < s["theta_tolerance"]:
                self.notes.append(f"moment balance: {run} ccx run(s), L |M_fem - M_act| / EI = {error:.2g} rad")
                self._check_range(theta)
                return states
            history.append((theta, residual))
            theta = _secant(history, stiffness)
        raise RuntimeError(f"tip moment balance not reached after {run} ccx runs "
                           f"(L |M_fem - M_act| / EI = {error:.3g} rad)")

    def _moments(self, theta) -> np.ndarray:
        """M(t, theta) [N*m] per step; an iterate past the torque model's range gets the moment at
        the edge of the range (the converged angles are checked by _check_range)."""
        return np.array([self._moment_in_range(t, th) for t, th in zip(self.step_times, theta)])

    def _moment_in_range(self, t: float, theta: float) -> float:
        try:
            return self.act.moment(t, theta)
        except ModelRangeError:
            inside, outside = 0.0, theta  # theta = 0 is always inside the range
            for _ in range(30):
                middle = (inside + outside) / 2
                try:
                    self.act.moment(t, middle)
                    inside = middle
                except ModelRangeError:
                    outside = middle
            return self.act.moment(t, inside)

    def _check_range(self, theta) -> None:
        for t, th in zip(self.step_times, theta):
            self.act.moment(t, th)  # raises ModelRangeError outside the torque model's range

    def _run_ccx(self, rotations):
        """Run ccx with the tip rotations [rad] of the steps; returns the states and the reaction
        moments about +y [N*m] at the tip, shape (steps,)."""
        opts = {**self.settings, "dialect": "calculix", "control": "rotation"}
        forces = abaqus.load_magnitudes(self.scenario, self.step_times)
        lines, ids = abaqus.deck_lines(self.scenario, self.mesh, rotations, opts, forces)
        self.ccx_runs += 1
        proc, spent = ccx.run("\n".join(lines) + "\n", self.workdir, threads=self.settings["threads"],
                              timeout=self.settings["timeout"])
        self.ccx_seconds += spent
        self.engine.s += spent  # the ccx process is the engine; deck writing and .dat parsing are adapter
        self.steps += ccx.increments(self.workdir / "finger.sta")
        result = read_dat(self.workdir / "finger.dat", len(rotations), self.mesh.n_nodes, ids)
        if result is None:
            raise RuntimeError("ccx did not finish every step: " + ccx.errors(proc.stdout, self.workdir))
        return result


    def _section_faces(self) -> list:
        """(top, bottom) node-row indices of each cross-section, for the section angles."""
        k_top = self.mesh.shape[2] * self.mesh.step
        out = []
        for ids in self.stations:
            layer = self.mesh.grid[ids - 1, 2]
            out.append((ids[layer == k_top] - 1, ids[layer == 0] - 1))
        return out

    def _tip_angle(self, pos) -> float:
        """Tip tangent angle [rad] from the section normals (bottom-to-top vectors), unwrapped along x."""
        angles = []
        for top, bottom in self.faces:
            v = pos[top].mean(axis=0) - pos[bottom].mean(axis=0)
            angles.append(math.atan2(v[0], v[2]))
        return float(np.unwrap(angles)[-1])


def _secant(history, stiffness: float) -> np.ndarray:
    """Next tip rotations [rad]: a secant step on residual(theta) per solve time, a Newton step
    with the beam stiffness EI / L [N*m] while there is one point only (or the secant is flat)."""
    theta, residual = history[-1]
    slope = np.full_like(theta, stiffness)
    if len(history) > 1:
        prev_theta, prev_residual = history[-2]
        moved = np.abs(theta - prev_theta) > 1e-12
        secant = (residual - prev_residual) / np.where(moved, theta - prev_theta, 1.0)
        slope = np.where(moved & (secant > 0.05 * stiffness), secant, stiffness)
    return theta - np.clip(residual / slope, -MAX_STEP, MAX_STEP)


def read_dat(path: Path, n_steps: int, n_nodes: int, ids):
    """Read ccx's .dat: per step (ending at total time 1, 2, ...) the finger displacements, shape
    (n_nodes, 3) [m], and the net force of the finger on the obstacles, shape (3,) [N] (minus their
    support reactions) or None; and the reaction moments about +y at the rigid tip [N*m], shape (steps,).

    Returns None when a step's end is missing (ccx stopped early).
    """
    if not path.exists():
        return None
    blocks = ccx.blocks(path.read_text())
    states, moments = [], []
    for step in range(1, n_steps + 1):
        block = blocks.get(float(step), {})
        disp, tip = block.get(("displacements", "NFINGER")), block.get(("forces", "TIPREF"))
        if disp is None or len(disp) != n_nodes or tip is None:
            return None
        force = None
        if ids.obstacle_sets:
            force = -sum(block[("total force", name)][0, :3] for name in ids.obstacle_sets)
        states.append((disp[:, 1:4], force))
        moments.append(tip[tip[:, 0] == ids.rot_node, 2][0])
    return states, np.array(moments)
