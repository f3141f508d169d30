"""Exudyn 2-D beam finite elements: the finger as geometrically exact (or ANCF cable) beam elements.

The finger lies in Exudyn's X–Y plane with Exudyn (X, Y) = world (x, z); inflation curls it
toward -z, i.e. clockwise, so the Exudyn rotation and curvature are minus the benchmark's tip
angle and curvature. The pneumatic moment is a rest curvature kappa0 = -M / EI on every element,
set from `actuation.Actuation(scenario).moment(t, theta)` before each step (dynamic) or solved
consistently with the tip angle (static). Contact: Exudyn's GeneralContact between spheres of
radius thickness / 2 on the beam nodes and the triangles of each box; with ancf elements also a small
circle in each box corner against the cable's two faces (ObjectContactFrictionCircleCable2D), so that
a box edge between two node spheres meets the finger's face instead of the spheres' sides.
"""
from __future__ import annotations

import math

import numpy as np

from trhbench import physics
from trhbench.backends.base import Backend, Observation, RodEngine, Unsupported, claims
from trhbench.backends.contract_cases import SLOPE, knife, ramp
from trhbench.backends.kernels import compiled
from trhbench.physics import actuation
from trhbench.spec import units
from trhbench.spec.fields import Choice, Integer, Quantity

STIFFNESS = (0, 1, -2)  # dimension of N/m
THETA_TOL = 1e-9  # (rad) consistency of the static tip angle with the actuator moment it was solved at
MAX_SPLITS = 8  # a failed static load step is halved at most this many times (1/256 of an output step)
EDGE_RADIUS = 0.05  # corner rounding of a box edge against the cable's faces, as a fraction of the thickness
EDGE_SEGMENTS = 4  # linear contact segments per element face that a box edge touches
# stick stiffness of an edge over its normal stiffness: at 1 (and dt = 1 ms) an edge on a segment joint
# flipped its friction every output (F_x +-0.003 N, F_z +-15 %); at 0.1 it holds (docs/backends/exudyn.md)
EDGE_STICK = 0.1
FIRST_LOAD_STEPS = 20  # load steps of the first static solve, which applies gravity and buoyancy


class ExudynBeam(RodEngine):
    """Clamped 2-D beam (Exudyn ObjectBeamGeometricallyExact2D or ObjectANCFCable2D)."""

    requires = ("exudyn",)
    # solver = "static" notes its own omissions; node spheres and edge faces sit finger.collision_radius
    # from the axis; a point load is a LoadForceVector on a body marker at its arclength, set every step
    why_not = {"models_out_of_plane_gravity": "a 2-D beam in the x–z plane cannot bend sideways"}
    # bench validate claims on the 90th percentile, measured on seed 1 (n = 20) at the defaults, with 25 % margin
    # with friction_zone 1e-5 (issue 29; at 1e-3 the held friction crept: force p90 21 % and 14 %); the
    # edges' friction is the corner circles' stick stiffness, which the zone does not touch
    # frictional_tip's force on n = 100 (p90 0.41 %: 20 cases had put it at 0.31 %, and seed 2 read 0.47 %)
    validation_claims = claims(
        tip=dict(free_bending=0.01, hydrostatics=0.01, narrow_support=2, tip_on_face=0.5, frictional_tip=0.2, frictional_support=2),
        force=dict(narrow_support=1, tip_on_face=0.5, frictional_tip=0.6, frictional_support=16),
        traj=dict(motion_in_fluid=(0.5, 0.5)),
    )
    settings_schema = {
        "element": Choice("ancf", "ancf: ObjectANCFCable2D (Euler–Bernoulli, cubic, like the elastica "
                          "reference); beam2d: ObjectBeamGeometricallyExact2D (linear, with the strip's "
                          "shear compliance 5/6 G A)", ("ancf", "beam2d")),
        "n_elements": Integer(16, "beam elements along the finger", ge=2, le=2000),
        "solver": Choice("dynamic", "dynamic: generalised-alpha time integration; static: SolveStatic "
                         "at the load of each output time (no inertia, drag or friction)",
                         ("static", "dynamic")),
        "dt": Quantity(1e-3, "time step of the dynamic solver", units.TIME, gt=0),
        "newton_rtol": Quantity(1e-8, "relative Newton tolerance", units.NONE, gt=0, lt=1),
        "newton_atol": Quantity(1e-8, "absolute Newton tolerance (residual norm, SI)", units.NONE, gt=0),
        "contact_stiffness": Quantity(1e4, "penalty stiffness of a sphere–triangle contact (each side; "
                                      "they act in series)", STIFFNESS, gt=0),
        "contact_damping_ratio": Quantity(0.5, "contact damping as a fraction of critical for one element's "
                                          "mass on the contact's stiffness (it vanishes at rest; without it "
                                          "the finger bounced on a narrow support for ever)", units.NONE, ge=0, le=10),
        # 1e-5: a held grasp keeps its force within 1 % (1e-3: +5 %/s, +52 % after 5 s; 1e-6: 0.03 %/s
        # at twice the wall time), frictional_tip force p90 21 % -> 0.6 % (benchmarks/friction_creep.py)
        "friction_zone": Quantity(1e-5, "GeneralContact's frictionProportionalZone: below this slip speed the "
                                  "friction force is proportional to it (a held load creeps at about its share "
                                  "of mu N times this)", units.VELOCITY, gt=0, le=1),
    }
    quick_settings = {"n_elements": 8, "dt": 2e-3}
    contract = {
        "arc": [dict(settings={"element": e, "solver": s, "n_elements": 16}, tip=tol, tip_position=max(tol, 1e-3),
                     scenario=dict(moment=ramp("12 mN*m", 0.3, 1.0), duration=1.0))
                for e, s, tol in (("ancf", "static", 1e-4), ("beam2d", "static", 1e-4), ("ancf", "dynamic", 5e-3))],
        # the finger rests on the box's edge at 97 mm, not on its tip (the analytic reference: -0.05339 N, and
        # F_x / F_z 0.024 from the tilted normal); measured -0.6 % of that, -5.1 % with node spheres alone
        "propped": [dict(settings={"solver": "static", "n_elements": 16}, force=0.01, tangential=SLOPE,
                         contact=(0.097, 0.1),
                         scenario=dict(load="weight", duration=0.02, interval=0.01,
                                       box=(("20 mm", "40 mm", "20 mm"), ("107 mm", "0 mm", "-13 mm"))))],
        # dynamic (statics has no friction); measured -1.4 % at the edge's far end, the friction couple
        # (frictionless +0.1 %), |F_x| / |F_z| 0.316 (slipping); with node spheres alone it was -25 %
        "propped_friction": [dict(settings={}, force=0.03, scenario=knife())],
        "unshipped": dict(quick=True),
    }

    @classmethod
    def version(cls) -> str:
        import exudyn

        return f"exudyn {exudyn.__version__}"

    # ------------------------------------------------------------------ build

    def build(self) -> None:
        import exudyn as exu

        self._check_supported()
        self.exu = exu
        self.SC = exu.SystemContainer()
        self.mbs = self.SC.AddSystem()
        self.act = actuation.Actuation(self.scenario)
        self.EI = self.scenario.finger.bending_stiffness
        self.static = self.settings["solver"] == "static"
        self._add_beam()
        self._add_clamp()
        self._add_net_weight()
        self._add_fluid()
        self._add_contact()
        self._add_point_loads()
        self.theta, self.t, self.loads_applied = 0.0, 0.0, False
        self.kappa0, self.tip_last = 0.0, 0.0
        if not self.static:
            self.mbs.SetPreStepUserFunction(self.adapter_callback(self._pre_step))  # actuator update: adapter time
        self.mbs.Assemble()
        self._index_coordinates()
        self._update_edges()
        self.sim = self._simulation_settings()
        if not self.static:
            self.solver = exu.MainSolverImplicitSecondOrder()
            self.solver.InitializeSolver(self.mbs, self.sim)

    def _check_supported(self) -> None:
        sc = self.scenario
        if self.settings["solver"] == "static" and any(ld.kind == "follower" for ld in sc.loads):
            raise Unsupported("solver = 'static' takes dead point loads only (a follower's direction would lag "
                              "the static solve); use solver = 'dynamic'")
        if self.settings["solver"] == "static" and any(b.friction > 0 for b in physics.in_plane_boxes(sc)):
            raise Unsupported("solver = 'static' has no Coulomb friction (GeneralContact regularises it by "
                              "velocity); use solver = 'dynamic'")

    def _add_beam(self) -> None:
        """Nodes and elements along +x; stores node/element indices and the rest arclength."""
        from exudyn.itemInterface import (NodePoint2DSlope1, NodeRigidBody2D, ObjectANCFCable2D,
                                          ObjectBeamGeometricallyExact2D, VObjectANCFCable2D,
                                          VObjectBeamGeometricallyExact2D)

        f, n = self.scenario.finger, self.settings["n_elements"]
        self.ancf = self.settings["element"] == "ancf"
        self.s = np.linspace(0.0, f.length, n + 1)
        le = f.length / n
        if self.ancf:
            self.nodes = [self.mbs.AddNode(NodePoint2DSlope1(referenceCoordinates=[x, 0, 1, 0])) for x in self.s]
        else:
            self.nodes = [self.mbs.AddNode(NodeRigidBody2D(referenceCoordinates=[x, 0, 0])) for x in self.s]
        common = dict(length=le, massPerLength=f.mass_per_length, bendingStiffness=self.EI,
                      axialStiffness=f.youngs_modulus * f.area, bendingDamping=f.bending_viscosity)
        self.elements = []
        for a, b in zip(self.nodes, self.nodes[1:]):
            if self.ancf:
                item = ObjectANCFCable2D(nodeNumbers=[a, b], **common, visualization=VObjectANCFCable2D(show=False))
            else:
                item = ObjectBeamGeometricallyExact2D(nodeNumbers=[a, b], **common,
                                                      crossSectionInertia=_rotary_inertia(f),
                                                      shearStiffness=_shear_stiffness(f),
                                                      visualization=VObjectBeamGeometricallyExact2D(show=False))
            self.elements.append(self.mbs.AddObject(item))
        self.notes.append(f"{n} {'ObjectANCFCable2D' if self.ancf else 'ObjectBeamGeometricallyExact2D'} "
                          f"elements; EA = E A" + ("" if self.ancf else ", shear stiffness 5/6 G A (Timoshenko)"))

    def _add_clamp(self) -> None:
        """Fix the base node: position and angle (ANCF: position and slope_y, leaving stretch free)."""
        from exudyn.itemInterface import CoordinateConstraint, MarkerNodeCoordinate, NodePointGround

        ground = self.mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=self.mbs.AddNode(NodePointGround()),
                                                         coordinate=0))
        self.clamp = []
        for k in ((0, 1, 3) if self.ancf else (0, 1, 2)):
            marker = self.mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=self.nodes[0], coordinate=k))
            self.clamp.append(self.mbs.AddObject(CoordinateConstraint(markerNumbers=[ground, marker])))

    def _add_point_loads(self) -> None:
        """[[loads]]: a LoadForceVector on a marker of the element that holds each load's arclength,
        its vector written before every step (`_set_point_loads`)."""
        from trhbench.physics.actuation import Ramp
        from exudyn.itemInterface import LoadForceVector, MarkerBodyPosition

        n, le = len(self.elements), self.scenario.finger.length / len(self.elements)
        self.point_loads = []
        for ld in self.scenario.loads:
            e = min(int(ld.arclength / le), n - 1)
            local = ld.arclength - e * le - (0.0 if self.ancf else le / 2)  # the 2-D beam's origin is its centre
            marker = self.mbs.AddMarker(MarkerBodyPosition(bodyNumber=self.elements[e], localPosition=[local, 0, 0]))
            load = self.mbs.AddLoad(LoadForceVector(markerNumber=marker, loadVector=[0.0, 0.0, 0.0]))
            self.point_loads.append((load, e, Ramp(ld.force), (ld.direction[0], ld.direction[2]), ld.kind == "follower"))

    def _set_point_loads(self, t: float) -> None:
        """The point loads' vectors at time t [s]; a follower's turns with its element's chord."""
        position = self.exu.OutputVariableType.Position
        for load, e, ramp, (dx, dz), follower in self.point_loads:
            f = ramp(t)
            if follower:
                a = self.mbs.GetNodeOutput(self.nodes[e], position)
                b = self.mbs.GetNodeOutput(self.nodes[e + 1], position)
                dx, dz = physics.follower_direction((dx, dz), b[0] - a[0], b[1] - a[1])
            self.mbs.SetLoadParameter(load, "loadVector", [f * dx, f * dz, 0.0])

    def _add_net_weight(self) -> None:
        """Weight minus buoyancy as a mass-proportional load (an effective gravity w / mu)."""
        from exudyn.itemInterface import LoadMassProportional, MarkerBodyMass

        w = physics.net_weight_per_length(self.scenario)
        if not np.any(w):
            return
        g_eff = [w[0] / self.scenario.finger.mass_per_length, w[2] / self.scenario.finger.mass_per_length, 0.0]
        for element in self.elements:
            marker = self.mbs.AddMarker(MarkerBodyMass(bodyNumber=element))
            self.mbs.AddLoad(LoadMassProportional(markerNumber=marker, loadVector=g_eff))
        if self.scenario.environment.fluid_density > 0:
            self.notes.append("buoyancy: the gravity load uses the net weight (mu - rho_fluid A) g per length")

    def _add_fluid(self) -> None:
        """Normal drag and normal added mass on the nodes, as one ObjectGenericODE2 (dynamic only)."""
        from exudyn.itemInterface import ObjectGenericODE2, VObjectGenericODE2

        sc = self.scenario
        if not sc.fluid_loads_matter:
            self.notes.append(f"{sc.environment.medium}: drag and added mass below 1 % of the finger's inertia, left out")
            return
        if self.static:
            self.notes.append("static solver: drag and added mass vanish at equilibrium and are not modelled")
            return
        self.fluid = FluidLoads(sc, self.s, self.ancf)
        n = self.fluid.size
        self.mbs.AddObject(ObjectGenericODE2(nodeNumbers=self.nodes, massMatrix=np.zeros((n, n)),
                                             forceUserFunction=self.adapter_callback(self.fluid.force),
                                             massMatrixUserFunction=self.adapter_callback(self.fluid.mass),
                                             jacobianUserFunction=self.adapter_callback(self.fluid.jacobian),
                                             visualization=VObjectGenericODE2(show=False)))
        self.notes.append("fluid: quadratic normal drag from each node's normal velocity and added mass "
                          "m_a n n^T per node (lumped over the node's share of length), implicit")
        self.note_adapter_physics("drag and added mass, in Python user functions Exudyn's solver calls")

    def _add_contact(self) -> None:
        """GeneralContact: node spheres (radius finger.collision_radius) against the triangles of each box."""
        from exudyn.itemInterface import MarkerBodyRigid, MarkerNodePosition, MarkerNodeRigid, ObjectGround

        self.contact, self.edge_clamps = None, []
        boxes = physics.in_plane_boxes(self.scenario)
        if len(boxes) < len(self.scenario.obstacles):
            self.notes.append("obstacles beside the finger's width (in y) cannot touch it and are left out")
        if not boxes:
            return
        k, f = self.settings["contact_stiffness"], self.scenario.finger
        c = self._contact_damping(k / 2)  # of the pair; each side has twice it, in series
        gc = self.mbs.AddGeneralContact()
        gc.verboseMode, gc.sphereSphereContact, gc.computeContactForces = 0, False, True
        gc.SetFrictionPairings(_friction_pairings(boxes))
        gc.frictionProportionalZone = self.settings["friction_zone"]
        ground = self.mbs.AddMarker(MarkerBodyRigid(bodyNumber=self.mbs.AddObject(ObjectGround())))
        for i, ob in enumerate(boxes):
            points, triangles = _box_mesh(ob)
            gc.AddTrianglesRigidBodyBased(rigidBodyMarkerIndex=ground, contactStiffness=k, contactDamping=2 * c,
                                          frictionMaterialIndex=i + 1, pointList=points,
                                          triangleList=triangles, staticTriangles=True)
        marker = MarkerNodePosition if self.ancf else MarkerNodeRigid
        for node in self.nodes[1:]:
            gc.AddSphereWithMarker(self.mbs.AddMarker(marker(nodeNumber=node)), radius=f.collision_radius,
                                   contactStiffness=k, contactDamping=2 * c, frictionMaterialIndex=0)
        self.box_extents = [_box_rectangle(b) for b in boxes]
        lo, hi = _search_box(boxes, f.length)
        gc.SetSearchTreeBox(pMin=lo, pMax=hi)
        gc.SetSearchTreeCellSize(numberOfCells=[16, 16, 1])
        self.contact = gc
        if self.ancf:
            self._add_edge_contact(boxes, k)
        if f.length / self.settings["n_elements"] > f.thickness:
            self.notes.append("node spacing exceeds the thickness: a box edge can pass between two contact "
                              "spheres (use n_elements >= length / thickness; ancf's edge circles catch it "
                              "only while the contact is stable for dt)")
        self.notes.append(f"contact: GeneralContact, spheres of radius h/2 on the {len(self.nodes) - 1} free "
                          f"nodes vs box triangles, penalty {k:g} N/m each side; friction regularised "
                          f"below {gc.frictionProportionalZone:g} m/s")

    def _add_edge_contact(self, boxes, k: float) -> None:
        """Box edges against the cable's two faces (ObjectContactFrictionCircleCable2D): a small circle
        rounds each corner of each box's x–z section, so an edge between two node spheres still meets
        the finger's face. Each circle sits on a body fixed by three constraints, whose reactions give
        its contact force. Stiffness k / 2 per segment: finger and box in series, as for the spheres."""
        from exudyn.itemInterface import (MarkerBodyCable2DShape, NodeGenericData,
                                          ObjectContactFrictionCircleCable2D as Contact,
                                          VObjectContactFrictionCircleCable2D as VContact)

        h, n = self.scenario.finger.thickness, EDGE_SEGMENTS
        faces = [(i, self.mbs.AddMarker(MarkerBodyCable2DShape(bodyNumber=e, numberOfSegments=n,
                                                               verticalOffset=side * self.scenario.finger.collision_radius)))
                 for i, e in enumerate(self.elements) for side in (-1, 1)]
        pairs = []  # (contact object, element index, corner x, corner z)
        for ob in boxes:
            r = min(EDGE_RADIUS * h, (ob.x_hi - ob.x_lo) / 4, (ob.z_hi - ob.z_lo) / 4)  # circles apart
            for x, z in _box_corners(ob, r):
                circle = self._fixed_circle(x, z)
                for element, face in faces:
                    data = self.mbs.AddNode(NodeGenericData(initialCoordinates=[0.1] * n + [-2] * n + [0.0] * n,
                                                            numberOfDataCoordinates=3 * n))  # open, state unknown
                    pairs.append((self.mbs.AddObject(Contact(
                        markerNumbers=[circle, face], nodeNumber=data, numberOfContactSegments=n,
                        contactStiffness=k / 2, contactDamping=self._contact_damping(k / 2),
                        frictionStiffness=EDGE_STICK * k / 2,
                        frictionCoefficient=ob.friction, circleRadius=r, visualization=VContact(show=False))),
                                  element, x, z))
        objects, elements, x, z = zip(*pairs)
        # an element farther than its length plus the thickness from a corner cannot touch it within a step
        self.edges = dict(objects=objects, elements=np.array(elements), corners=np.column_stack([x, z]),
                          reach=self.scenario.finger.length / len(self.elements) + h,
                          active=np.ones(len(pairs), bool))
        self.notes.append(f"box edges: circles of radius {EDGE_RADIUS:g} h in each box corner against the ANCF "
                          f"faces (ObjectContactFrictionCircleCable2D, {n} segments per element face, penalty "
                          f"{k / 2:g} N/m per segment, stick stiffness {EDGE_STICK:g} of it, then Coulomb slip)")

    def _contact_damping(self, stiffness: float) -> float:
        """Damping [N*s/m] at contact_damping_ratio of critical for one element's mass on `stiffness` [N/m]:
        an undamped penalty contact kept the finger bouncing on a narrow support (the force 0 and 0.21 N
        in turn, measured), and damping is zero at rest, so the equilibrium is unchanged."""
        f = self.scenario.finger
        mass = f.mass_per_length * f.length / self.settings["n_elements"]
        return 2 * self.settings["contact_damping_ratio"] * math.sqrt(stiffness * mass)

    def _update_edges(self) -> bool:
        """Switch on the edge contacts of the elements near each corner and off the others (they cost
        Newton time); True when one was switched on."""
        if not self.edge_clamps:
            return False
        e, q = self.edges, self._coordinates()
        x, z = q[self.ix], q[self.iy]
        middle = np.column_stack([x[:-1] + x[1:], z[:-1] + z[1:]])[e["elements"]] / 2
        near = np.hypot(*(middle - e["corners"]).T) < e["reach"]
        for i in np.flatnonzero(near != e["active"]):
            self.mbs.SetObjectParameter(e["objects"][i], "activeConnector", bool(near[i]))
        switched_on = bool(np.any(near & ~e["active"]))
        e["active"] = near
        return switched_on

    def _fixed_circle(self, x: float, z: float) -> int:
        """A rigid marker at (x, z) on a body held by three coordinate constraints; returns the marker
        and keeps the (x, z) constraints, whose forces are the corner's contact force."""
        from exudyn.itemInterface import (CoordinateConstraint, MarkerBodyRigid, MarkerNodeCoordinate,
                                          NodePointGround, NodeRigidBody2D, ObjectRigidBody2D)

        node = self.mbs.AddNode(NodeRigidBody2D(referenceCoordinates=[x, z, 0.0]))
        body = self.mbs.AddObject(ObjectRigidBody2D(nodeNumber=node, mass=1.0, inertia=1.0))
        ground = self.mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=self.mbs.AddNode(NodePointGround()),
                                                         coordinate=0))
        held = [self.mbs.AddObject(CoordinateConstraint(markerNumbers=[
            ground, self.mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=node, coordinate=c))])) for c in range(3)]
        self.edge_clamps.append(held[:2])
        return self.mbs.AddMarker(MarkerBodyRigid(bodyNumber=body))

    def _index_coordinates(self) -> None:
        """ODE2 indices of the nodes' x, y and (rotation or slope) coordinates, shape (n_nodes,)."""
        start = np.array([self.mbs.GetNodeODE2Index(n) for n in self.nodes])
        self.ix, self.iy = start, start + 1
        self.ia = start + 2  # rotation (beam2d) or slope_x (ancf; slope_y follows)
        self.ref = self.mbs.systemData.GetODE2Coordinates(configuration=self.exu.ConfigurationType.Reference)

    def _simulation_settings(self):
        ss = self.exu.SimulationSettings()
        ss.solution.file.write, ss.solution.sensors.active = False, False
        ss.linearSolver.solverType = self.exu.LinearSolverType.EigenSparse
        for newton in (ss.timeIntegration.newton, ss.staticSolver.newton):
            newton.relativeTolerance = self.settings["newton_rtol"]
            newton.absoluteTolerance = self.settings["newton_atol"]
        st = ss.staticSolver
        st.verboseMode, st.useLoadFactor, st.numberOfLoadSteps = 0, False, 1
        # GeneralContact adds no Jacobian of its own: a system-wide numerical one lets Newton converge
        for newton in (ss.timeIntegration.newton, st.newton):
            newton.numericalDifferentiation.doSystemWideDifferentiation = self.contact is not None
        ti = ss.timeIntegration
        duration, dt = self.scenario.simulation.duration, self.fitted_step(self.settings["dt"])  # whole steps per output
        ti.verboseMode, ti.endTime, ti.numberOfSteps = 0, duration, max(1, int(round(duration / dt)))
        ti.automaticStepSize = False
        ti.reuseConstantMassMatrix = not hasattr(self, "fluid")
        ti.generalizedAlpha.spectralRadius = 0.8
        return ss

    # ------------------------------------------------------------------ actuation

    def _coordinates(self) -> np.ndarray:
        """Current absolute ODE2 coordinates (reference + displacement)."""
        return self.mbs.systemData.GetODE2Coordinates() + self.ref

    def _tip_angle(self) -> float:
        """Current tip angle [rad], positive toward -z, continued from the last one (one node, no arrays)."""
        q = self.mbs.GetNodeOutput(self.nodes[-1], self.exu.OutputVariableType.Coordinates)
        if not self.ancf:
            return -float(q[2])
        wrapped = -math.atan2(q[3], 1.0 + q[2])
        turns = round((self.tip_last - wrapped) / (2 * math.pi))
        self.tip_last = wrapped + 2 * math.pi * turns
        return self.tip_last

    def _angles(self, q) -> np.ndarray:
        """Exudyn tangent angle of every node [rad] from absolute coordinates q, shape (n_nodes,)."""
        if not self.ancf:
            return q[self.ia]
        return np.unwrap(np.arctan2(q[self.ia + 1], q[self.ia]))

    def _set_rest_curvature(self, moment: float) -> None:
        """Rest curvature -M / EI on every element; skipped when it moved less than 1e-3 of the Newton
        tolerance (relative), which saves the per-element calls once the finger has settled."""
        kappa0 = -moment / self.EI
        if abs(kappa0 - self.kappa0) <= 1e-3 * self.settings["newton_rtol"] * abs(kappa0):
            return
        self.kappa0 = kappa0
        set_parameter = self.mbs.SetObjectParameter
        for element in self.elements:
            set_parameter(element, "referenceCurvature", kappa0)

    def _pre_step(self, mbs, t: float) -> bool:
        """Before each dynamic step: the actuator moment from the current tip angle."""
        try:
            self._set_rest_curvature(self.act.moment(t, self._tip_angle()))
            if self.point_loads:
                self._set_point_loads(t)
            self._update_edges()
        except Exception as exc:  # kept so that advance() re-raises it instead of Exudyn's wrapper
            self.error = exc
            return False
        self.steps += 1
        return True

    # ------------------------------------------------------------------ stepping

    def advance(self, t_s: float) -> None:
        if self.static:
            self._static_to(t_s, MAX_SPLITS)
        else:
            self._solve_steps(t_s)
        self.t = t_s
        if self.contact is not None:
            self._check_not_through()

    def _check_not_through(self) -> None:
        """Raise when a node's centre is inside a box: the penalty contact let the finger through."""
        q = self._coordinates()
        for lo, hi in self.box_extents:
            inside = np.all((q[self.ix, None] > lo[0], q[self.ix, None] < hi[0],
                             q[self.iy, None] > lo[1], q[self.iy, None] < hi[1]), axis=0)
            if np.any(inside):
                raise RuntimeError(f"contact lost at t = {self.t:g} s: a node of the finger is inside a box "
                                   "(penalty too stiff for dt, or too soft for the load: change dt or "
                                   "contact_stiffness)")

    def _solve_steps(self, t_s: float) -> None:
        """Dynamic steps up to t_s; an error raised in the pre-step function surfaces unchanged."""
        self.solver.it.endTime, self.error = t_s, None
        try:
            with self.engine:  # the callbacks inside are adapter_callback-timed and taken back out
                ok = self.solver.SolveSteps(self.mbs, self.sim)
        except Exception:
            if self.error is None:
                raise
            ok = False
        if self.error is not None:
            raise self.error
        if not ok:
            raise RuntimeError(f"Exudyn dynamic solver failed before t = {t_s:g} s")

    def _static_to(self, t_s: float, splits: int) -> None:
        """Static solutions up to the load of t_s, halving the load step where Newton fails."""
        state = self.mbs.systemData.GetSystemState(), self.theta, self.tip_last
        try:
            self._static_solve(t_s)
        except self.exu.SolverError:
            if splits == 0:
                raise
            self._restore(*state)
            middle = 0.5 * (self.t + t_s)
            self._static_to(middle, splits - 1)
            self.t = middle
            self._static_to(t_s, splits - 1)

    def _static_solve(self, t_s: float) -> None:
        """Equilibrium at the load of t_s with the moment consistent with its own tip angle (secant)."""
        th0, g0 = self.theta, self._static_residual(t_s, self.theta)
        th1 = th0 + g0
        for _ in range(50):
            g1 = self._static_residual(t_s, th1)
            if abs(g1) < THETA_TOL:
                break
            slope = (g1 - g0) / (th1 - th0) if th1 != th0 else -1.0  # secant d(solved - theta)/d theta
            th0, g0, th1 = th1, g1, (th1 - g1 / slope) if slope != 0 else th1 + g1
        else:
            raise self.exu.SolverError("tip angle and actuator moment did not become consistent")
        self.theta = self._tip_angle()

    def _static_residual(self, t_s: float, theta: float) -> float:
        """Solve statically with the moment M(t_s, theta); return (solved tip angle) - theta [rad]."""
        self._set_rest_curvature(self.act.moment(t_s, theta))
        if self.point_loads:
            self._set_point_loads(t_s)
        self._solve_static_from_current()
        self.steps += 1
        return self._tip_angle() - theta

    def _solve_static_from_current(self) -> None:
        """One static solve from the current state; the first one ramps the loads (gravity) in steps
        so that a contact met on the way is found rather than jumped over."""
        st = self.sim.staticSolver
        for _ in range(3):  # again while the solve reached a box corner whose edge contacts were off
            state = self.mbs.systemData.GetSystemState()
            self.mbs.systemData.SetSystemState(systemStateList=state, configuration=self.exu.ConfigurationType.Initial)
            first = not self.loads_applied
            st.useLoadFactor, st.numberOfLoadSteps = first, FIRST_LOAD_STEPS if first else 1
            with self.engine:
                self.mbs.SolveStatic(self.sim, storeSolver=False)
            self.loads_applied = True
            if not self._update_edges():
                break

    def _restore(self, state, theta: float, tip_last: float) -> None:
        """Back to a saved state and tip angle; the rest curvature is re-set on the next solve."""
        for config in (self.exu.ConfigurationType.Initial, self.exu.ConfigurationType.Current):
            self.mbs.systemData.SetSystemState(systemStateList=state, configuration=config)
        self.theta, self.tip_last, self.kappa0 = theta, tip_last, math.nan

    # ------------------------------------------------------------------ output

    def observe(self) -> Observation:
        q = self._coordinates()
        return Observation(self.s.copy(), q[self.ix], q[self.iy], -float(self._angles(q)[-1]),
                           self._contact_force())

    def _contact_force(self):
        """Net force of the finger on all boxes [N], world (x, y, z): minus the contact forces on its nodes."""
        if self.contact is None:
            return None
        forces = self.contact.GetSystemODE2RhsContactForces(copy=True)
        total = np.zeros(3) if forces.size == 0 else -np.array([forces[self.ix].sum(), 0.0, forces[self.iy].sum()])
        return total + self._edge_force()

    def _edge_force(self) -> np.ndarray:
        """Force of the finger on the box corners [N], world (x, y, z): the constraints' reactions."""
        force = self.exu.OutputVariableType.Force
        x, z = (sum(self.mbs.GetObjectOutput(held[c], force) for held in self.edge_clamps) for c in (0, 1))
        # the static solver's multipliers have the other sign (measured: 0.0531 N both ways, opposite signs)
        return (-1.0 if self.static else 1.0) * np.array([x, 0.0, z], float)

    @property
    def node_angles_rad(self) -> np.ndarray:
        """Tangent angle of every node now [rad], positive toward -z like tip_angle_rad, shape (n_nodes,)."""
        return -self._angles(self._coordinates())

    def close(self) -> None:
        if getattr(self, "solver", None) is not None:
            self.solver.FinalizeSolver(self.mbs, self.sim)
        self.solver = self.mbs = self.SC = None


class FluidLoads:
    """Normal drag and normal added mass lumped on the beam nodes (Exudyn ObjectGenericODE2 user functions).

    Node i carries the length share l_i (half an element at the ends); its unit normal comes from the
    node's rotation (beam2d) or slope (ancf). Coordinates arrive as displacements from the reference.
    """

    def __init__(self, scenario, s: np.ndarray, ancf: bool):
        share = (np.diff(s, prepend=s[0]) + np.diff(s, append=s[-1])) / 2
        self.scenario, self.share, self.ancf = scenario, share, ancf
        self.per_node = 4 if ancf else 3
        self.size = self.per_node * s.size
        self.ref = np.zeros(self.size)
        self.ref[0::self.per_node] = s
        if ancf:
            self.ref[2::4] = 1.0
        self.added = physics.added_mass_per_length(scenario) * share  # (kg) per node
        self.munk = bool(self.added.any())
        self.k_drag = physics.drag_factor(scenario)
        self.normal = np.zeros((s.size, 3))  # per node: n_x, n_y, |r'| (1 for beam2d)
        kernels = tuple(map(compiled, (_fluid_normals, _fluid_force, _fluid_blocks)))
        self.kernels = None if None in kernels else kernels  # None: the NumPy paths below
        if self.kernels:  # compiled (or loaded from numba's cache) now: ~0.1 s each, else stepping time
            self.force(None, 0.0, 0, self.ref * 0, self.ref * 0)
            self._blocks(self.ref * 0, self.ref * 0, self.added, 1.0, 1.0, False)

    def _normals(self, q) -> np.ndarray:
        """Unit normals of the nodes, shape (n_nodes, 2)."""
        q = np.asarray(q) + self.ref
        if self.ancf:
            tx, ty = q[2::4], q[3::4]
            norm = np.hypot(tx, ty)
            return np.column_stack([-ty / norm, tx / norm])
        phi = q[2::3]
        return np.column_stack([-np.sin(phi), np.cos(phi)])

    def force(self, mbs, t, item, q, q_t):
        """Drag on the nodes' translational coordinates [N], shape (size,)."""
        if self.kernels:
            normals, force, _ = self.kernels
            out = np.empty(self.size)
            normals(self._floats(q), self.ref, self.per_node, self.normal)
            force(self._floats(q_t), self.normal, self.share, self.added, self.k_drag, self.per_node, out)
            return out
        n = self._normals(q)
        q_t = np.asarray(q_t)
        v = np.column_stack([q_t[0::self.per_node], q_t[1::self.per_node]])
        drag = physics.drag_per_length(self.scenario, np.einsum("ij,ij->i", v, n)) * self.share
        out = np.zeros(self.size)
        out[0::self.per_node], out[1::self.per_node] = drag * n[:, 0], drag * n[:, 1]
        if self.munk:
            self._gyroscopic(out, q, q_t, v, n)
        return out

    def _gyroscopic(self, out, q, q_t, v, n) -> None:
        """Add the velocity terms of the Lagrangian added mass to `out` (generalised forces).

        The added mass is the fluid's kinetic energy 1/2 m_a v_n^2 per length (docs/physics.md): the
        mass matrix m_a n n^T gives its -m_a (a.n) n; with t the node's unit tangent, n = dt/dphi
        and dn/dt = -phi_dot t, the rest is the force m_a phi_dot (v_t n + v_n t) and the Munk couple
        -m_a v_n v_t, on the rotation (beam2d) or, as C n / |r'|, on the slope coordinates (ancf).
        """
        t = n[:, ::-1] * np.array([1.0, -1.0])  # n = (-t_y, t_x)
        if self.ancf:
            slope = (np.asarray(q) + self.ref)
            slope = np.column_stack([slope[2::4], slope[3::4]])
            size = np.hypot(slope[:, 0], slope[:, 1])
            rate = np.einsum("ij,ij->i", np.column_stack([q_t[2::4], q_t[3::4]]), n) / size
        else:
            rate = q_t[2::3]
        vt, vn = np.einsum("ij,ij->i", v, t), np.einsum("ij,ij->i", v, n)
        g = self.added * rate
        out[0::self.per_node] += g * (vt * n[:, 0] + vn * t[:, 0])
        out[1::self.per_node] += g * (vt * n[:, 1] + vn * t[:, 1])
        couple = -self.added * vn * vt
        if self.ancf:
            out[2::4] += couple * n[:, 0] / size
            out[3::4] += couple * n[:, 1] / size
        else:
            out[2::3] += couple

    def jacobian(self, mbs, t, item, q, q_t, f_q, f_v):
        """Newton Jacobian of the object's LHS (minus the drag): -f_v d(drag)/d(q_t), shape (size, size).

        d(drag)/d(v) = -2 k |v_n| l_i n n^T per node (k = 1/2 C_D rho b, physics.drag_factor); the slower
        change of the normals with q is left out (it only affects the Newton rate, not the residual).
        """
        if self.kernels:
            return self._blocks(q, q_t, self.share, 2 * self.k_drag, f_v, True)
        n = self._normals(q)
        q_t = np.asarray(q_t)
        v_n = q_t[0::self.per_node] * n[:, 0] + q_t[1::self.per_node] * n[:, 1]
        slope = 2 * physics.drag_factor(self.scenario) * np.abs(v_n) * self.share
        return self._node_blocks(f_v * slope, n)

    def _node_blocks(self, weight, n) -> np.ndarray:
        """Dense matrix with weight_i n_i n_i^T on each node's (x, y) block, shape (size, size)."""
        out = np.zeros((self.size, self.size))
        i = np.arange(n.shape[0]) * self.per_node
        for a in range(2):
            for b in range(2):
                out[i + a, i + b] = weight * n[:, a] * n[:, b]
        return out

    def mass(self, mbs, t, item, q, q_t):
        """Added-mass matrix m_a,i n_i n_i^T on each node's (x, y), shape (size, size) [kg]."""
        if self.kernels:
            return self._blocks(q, q_t, self.added, 1.0, 1.0, False)
        return self._node_blocks(self.added, self._normals(q))

    def _blocks(self, q, q_t, weight, factor: float, scale: float, by_speed: bool) -> np.ndarray:
        """`_node_blocks` through the compiled kernels, shape (size, size)."""
        normals, _, blocks = self.kernels
        out = np.zeros((self.size, self.size))
        normals(self._floats(q), self.ref, self.per_node, self.normal)
        blocks(self._floats(q_t), self.normal, weight, factor, scale, self.per_node, by_speed, out)
        return out

    def _floats(self, values) -> np.ndarray:
        """Exudyn's coordinate list as a float array, shape (size,): fromiter takes half asarray's time."""
        return np.fromiter(values, np.float64, self.size)


def _fluid_normals(q, ref, per_node, normal):
    """Unit normal (n_x, n_y) and |r'| (ancf; 1 for beam2d) of each node into `normal`, (n_nodes, 3),
    from the displacements q and the reference coordinates ref (loop form for numba)."""
    for i in range(normal.shape[0]):
        b = i * per_node
        if per_node == 4:
            sx, sy = q[b + 2] + ref[b + 2], q[b + 3] + ref[b + 3]
            size = math.hypot(sx, sy)
            normal[i, 0], normal[i, 1], normal[i, 2] = -sy / size, sx / size, size
        else:
            phi = q[b + 2] + ref[b + 2]
            normal[i, 0], normal[i, 1], normal[i, 2] = -math.sin(phi), math.cos(phi), 1.0


def _fluid_force(q_t, normal, share, added, k_drag, per_node, out):
    """`FluidLoads.force` in loop form for numba (the same equations): drag and the added mass'
    velocity terms written into `out` [generalised forces, N or N*m], (size,)."""
    for i in range(share.size):
        b = i * per_node
        nx, ny, size = normal[i, 0], normal[i, 1], normal[i, 2]
        rate = (q_t[b + 2] * nx + q_t[b + 3] * ny) / size if per_node == 4 else q_t[b + 2]
        vx, vy = q_t[b], q_t[b + 1]
        tx, ty = ny, -nx
        vn, vt = vx * nx + vy * ny, vx * tx + vy * ty
        drag = -k_drag * abs(vn) * vn * share[i]
        g = added[i] * rate
        out[b] = drag * nx + g * (vt * nx + vn * tx)
        out[b + 1] = drag * ny + g * (vt * ny + vn * ty)
        couple = -added[i] * vn * vt
        if per_node == 4:
            out[b + 2], out[b + 3] = couple * nx / size, couple * ny / size
        else:
            out[b + 2] = couple


def _fluid_blocks(q_t, normal, weight, factor, scale, per_node, by_speed, out):
    """w_i n_i n_i^T into each node's (x, y) block of `out`, (size, size), in loop form for numba:
    w_i = scale factor |v_n,i| weight_i with by_speed (the drag's Jacobian), else weight_i (the added mass)."""
    for i in range(weight.size):
        b = i * per_node
        nx, ny = normal[i, 0], normal[i, 1]
        w = scale * (factor * abs(q_t[b] * nx + q_t[b + 1] * ny) * weight[i]) if by_speed else weight[i]
        out[b, b], out[b, b + 1] = w * nx * nx, w * nx * ny
        out[b + 1, b], out[b + 1, b + 1] = w * ny * nx, w * ny * ny


def _rotary_inertia(finger) -> float:
    """Rotary inertia per length rho I [kg*m] of the strip about y."""
    return finger.density * finger.width * finger.thickness**3 / 12


def _shear_stiffness(finger) -> float:
    """Shear stiffness k G A [N] of the strip with the rectangle's k = 5/6."""
    return 5 / 6 * finger.youngs_modulus / (2 * (1 + finger.poisson_ratio)) * finger.area


def _box_rectangle(box):
    """A physics.Box's section in the x–z plane as (lower corner, upper corner), each shape (2,) [m]."""
    return np.array([box.x_lo, box.z_lo]), np.array([box.x_hi, box.z_hi])


def _box_corners(box, r: float):
    """Centres [m] of circles of radius r rounding the four corners of the box's x–z section (inset by r)."""
    return [(x, z) for x in (box.x_lo + r, box.x_hi - r) for z in (box.z_lo + r, box.z_hi - r)]


def _box_mesh(box):
    """The box as 12 outward-facing triangles in Exudyn's frame (X, Y) = world (x, z); Z spans +-1 m."""
    lo, hi = (np.append(corner, z) for corner, z in zip(_box_rectangle(box), (-1.0, 1.0)))
    corners = np.array([[(hi if (k >> d) & 1 else lo)[d] for d in range(3)] for k in range(8)])
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    triangles = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    return [list(p) for p in corners], [list(t) for t in triangles]


def _friction_pairings(boxes) -> np.ndarray:
    """Symmetric friction matrix: material 0 is the finger, material i + 1 box i."""
    mu = np.zeros((len(boxes) + 1, len(boxes) + 1))
    for i, ob in enumerate(boxes):
        mu[0, i + 1] = mu[i + 1, 0] = ob.friction
    return mu


def _search_box(boxes, length: float):
    """Search-tree bounds covering the finger's reach (a disc of radius L) and the boxes [m]."""
    lo, hi = np.array([-length, -length, -1.0]), np.array([length, length, 1.0])
    for box in boxes:
        lo[:2] = np.minimum(lo[:2], [box.x_lo, box.z_lo])
        hi[:2] = np.maximum(hi[:2], [box.x_hi, box.z_hi])
    margin = 0.1 * length
    return list(lo - margin), list(hi + margin)
