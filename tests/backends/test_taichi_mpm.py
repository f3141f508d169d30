"""taichi_mpm against independent values: the weight a table carries (a force balance), the step
count and particle metric, the refusal of mass scaling in a fluid, a heavy strip's sag and a moment
against gravity (a clamped heavy elastica solved here with solve_bvp), the CUDA path against the
CPU (where a CUDA device is present), the serial step blocks against per-step launches, the grid band,
the clear error after a re-initialisation, the Coulomb cone of an underwater contact and the tip pressed on
a cube against the reference. The arc, the propped cantilever, the knife edge and an unshipped spec are in
test_physics_contract.py.

Cases share one ti.init where their precision agrees (the backend initialises Taichi once per
process); the gravity cases run at the default resolution, the others on coarse grids.
"""
import ctypes
import dataclasses
import json
import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest

pytest.importorskip("taichi")

from trhbench import physics, spec  # noqa: E402
from trhbench.backends.base import Unsupported  # noqa: E402
from trhbench.run.simulate import Session
from trhbench.spec import output_times  # noqa: E402
from trhbench.testing.scenarios import box, from_toml, moment, toml_text  # noqa: E402

FINGER = """
[finger]
length = {length}
thickness = {thickness}
damping_ratio = {damping}
"""


def _scenario(body: str, length=0.05, thickness=0.01, damping=0.5):
    text = 'id = "t-v1"\n' + FINGER.format(length=length, thickness=thickness, damping=damping) + body
    return spec.from_dict(tomllib.loads(text))


def _moment_case(moment: float, extra: str = "", duration=0.12, ramp=0.05):
    return f"""
[actuator]
model = "constant_moment"
moment = {{ times = [0.0, {ramp}, 1.0], values = ["0 N*m", "{moment} N*m", "{moment} N*m"] }}
[environment]
gravity = [0, 0, 0]
{extra}
[simulation]
duration = "{duration} s"
output_interval = "0.01 s"
"""


def test_table_carries_the_weight():
    """Gravity on, a frictional table under the whole finger: the table carries the weight, less at most
    the part the clamp's held nodes reach (nodes to x = dx / 2, B-spline support 1.5 dx: the particles
    at x < 2 dx, 2 dx / L = 6.7 %); every step is counted and the particle count reported."""
    sc = from_toml(toml_text("t-v1", finger={"length": 0.06, "thickness": 0.006, "damping_ratio": 0.5},
                             actuator=moment("0 N*m"), simulation={"duration": "0.08 s", "output_interval": "0.02 s"},
                             obstacles=[box((100, 40, 10), (50, 0, -8), friction=0.5)]))
    with Session(sc, "taichi_mpm", {"cells_per_thickness": 3}) as run:
        for t in output_times(sc):
            force = run.step_to(t)["contact_force_n"]
        dt, particles, dx = run.backend.dt, run.backend.n_particles, run.backend.dx
    weight = sc.finger.mass_per_length * sc.finger.length * 9.81
    assert -1.01 * weight < force[2] < -weight * (1 - 2 * dx / sc.finger.length)
    assert abs(force[0]) < 0.05 * weight
    assert run.trace.steps == int(round(sc.simulation.duration / dt))
    assert run.trace.extra_metrics["particles"] == particles > 0


def test_mass_scaling_is_refused_where_fluid_loads_matter():
    """Mass scaling would change the dynamics that drag and added mass act on."""
    sc = _scenario(_moment_case(0.01, 'medium = "sea_water"'))
    session = Session(sc, "taichi_mpm", {"mass_scale": 4.0})
    with pytest.raises(Unsupported, match="mass_scale"):
        session.build()  # not simulate(): Session.close() reads extra_metrics of an unbuilt model


def _heavy_elastica(alpha: float, moment: float) -> tuple[float, float]:
    """Clamped planar elastica under a dead load along -z and a tip moment, solved here with
    solve_bvp (independent of trhbench.reference.model): EI phi'' = -q cos(phi) (L - s), phi(0) = 0,
    EI phi'(L) = M, in units of L and EI/L. alpha = q L^3 / EI (negative: load along +z),
    moment = M L / EI; phi is the tangent angle below +x. Returns (tip angle [rad], tip z / L)."""
    from scipy.integrate import solve_bvp

    def rhs(s, y):  # y = (phi, phi', z / L)
        return np.vstack([y[1], -alpha * np.cos(y[0]) * (1 - s), -np.sin(y[0])])

    s = np.linspace(0.0, 1.0, 201)
    sol = solve_bvp(rhs, lambda a, b: np.array([a[0], b[1] - moment, a[2]]), s, np.zeros((3, s.size)),
                    tol=1e-9, max_nodes=100000)
    assert sol.success
    return float(sol.y[0, -1]), float(sol.y[2, -1])


def _settled(scenario_text: str) -> tuple[object, object]:
    """The scenario and the final observation of a default-resolution run."""
    sc = spec.from_dict(tomllib.loads(scenario_text))
    with Session(sc, "taichi_mpm", {}) as run:
        for t in output_times(sc):
            run.step_to(t, observe=False)
        return sc, run.backend.observe()


def test_heavy_strip_sags_as_the_elastica():
    """A soft strip clamped horizontally under its weight, q L^3 / EI = 4.4 (large deflection): the tip
    sinks within 3 % of the heavy elastica's. Settled: 0.8 s is over two periods of the first mode at
    damping ratio 0.5 (the tip moves < 0.2 % between 0.8 s and 2 s)."""
    sc, obs = _settled('id = "heavy-v1"\n[finger]\nyoungs_modulus = 0.85e6\ndamping_ratio = 0.5\n'
                       '[actuator]\nmodel = "constant_moment"\nmoment = "0 N*m"\n'
                       '[simulation]\nduration = "0.8 s"\noutput_interval = "0.1 s"\n')
    f = sc.finger
    alpha = -physics.net_weight_per_length(sc)[2] * f.length**3 / f.bending_stiffness
    assert alpha == pytest.approx(4.4, rel=0.01)
    _, sag = _heavy_elastica(alpha, 0.0)
    assert obs.z_m[-1] / f.length == pytest.approx(sag, rel=0.03)


def test_moment_against_upward_gravity():
    """The default finger (q L^3 / EI = 1.25) with gravity along +z and a moment that alone would bend
    it to 90 deg: the tip angle within 3 % of the heavy elastica's."""
    sc, obs = _settled('id = "uphill-v1"\n[finger]\ndamping_ratio = 0.5\n[actuator]\nmodel = "constant_moment"\n'
                       'moment = { times = [0.0, 0.2, 1.0], values = ["0 N*m", "0.01696 N*m", "0.01696 N*m"] }\n'
                       '[environment]\ngravity = [0, 0, 9.81]\n'
                       '[simulation]\nduration = "0.8 s"\noutput_interval = "0.1 s"\n')
    f = sc.finger
    alpha = -physics.net_weight_per_length(sc)[2] * f.length**3 / f.bending_stiffness
    m = 0.01696 * f.length / f.bending_stiffness
    assert m == pytest.approx(math.pi / 2, rel=0.01)
    tip, _ = _heavy_elastica(alpha, m)
    assert obs.tip_angle_rad == pytest.approx(tip, rel=0.03)


def _cuda_devices() -> int:
    """CUDA devices the driver reports (0 without a driver), asked without initialising Taichi."""
    try:
        cuda = ctypes.CDLL("libcuda.so.1")
    except OSError:
        return 0
    count = ctypes.c_int(0)
    if cuda.cuInit(0) != 0 or cuda.cuDeviceGetCount(ctypes.byref(count)) != 0:
        return 0
    return count.value


_ARC = _moment_case(0.01, duration=0.1, ramp=0.05)
_CUDA_RUN = """
import json, sys, tomllib
from trhbench import spec
from trhbench.run.simulate import Session
from trhbench.spec import output_times
sc = spec.from_dict(tomllib.loads(sys.argv[1]))
with Session(sc, "taichi_mpm", {"arch": "cuda", "cells_per_thickness": 3}) as run:
    for t in output_times(sc):
        run.step_to(t, observe=False)
    print(json.dumps({"arch": run.backend.arch, "tip": run.backend.observe().tip_angle_rad}))
"""


@pytest.mark.skipif(not _cuda_devices(), reason="needs a CUDA device; the driver reports none here")
def test_cuda_path_matches_the_cpu():
    """On a CUDA device (one particle per thread, atomic P2G) the arc's tip angle equals the CPU's up to
    the reordered sums' round-off (0.5 %); the arch obtained is cuda, not the silent CPU fallback.
    The CUDA run is its own process: Taichi holds one arch per process."""
    text = 'id = "t-v1"\n' + FINGER.format(length=0.05, thickness=0.01, damping=0.5) + _ARC
    out = subprocess.run([sys.executable, "-c", _CUDA_RUN, text], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    gpu = json.loads(out.stdout.strip().splitlines()[-1])
    assert gpu["arch"] == "cuda"
    sc = spec.from_dict(tomllib.loads(text))
    with Session(sc, "taichi_mpm", {"cells_per_thickness": 3}) as run:
        for t in output_times(sc):
            run.step_to(t, observe=False)
        cpu = run.backend.observe().tip_angle_rad
    assert gpu["tip"] == pytest.approx(cpu, rel=5e-3)


def test_grid_band_covers_every_particle_stencil():
    """The grid is cleared and updated only in each column's band of rows: while the finger bends to
    a fold, every particle's 3 x 3 quadratic B-spline stencil lies inside the band, and the band is
    smaller than the bounding box once the finger is bent."""
    sc = _scenario(_moment_case(0.0, duration=0.1, ramp=0.08), length=0.05, thickness=0.01)
    moment = sc.finger.bending_stiffness * math.pi / sc.finger.length  # a half circle
    sc = _scenario(_moment_case(moment, duration=0.1, ramp=0.08), length=0.05, thickness=0.01)
    with Session(sc, "taichi_mpm", {"cells_per_thickness": 2}) as run:
        b, narrower = run.backend, False
        for t in output_times(sc):
            run.step_to(t, observe=False)
            s = b.solver
            base = np.floor(s.x.to_numpy().astype(np.float64) / b.dx + np.array(b.origin) - 0.5).astype(int)
            lo, hi, (i0, i1, j0, j1) = s.col_lo.to_numpy(), s.col_hi.to_numpy(), s.bbox.to_numpy()
            for di in range(3):
                i = base[:, 0] + di
                assert ((i0 <= i) & (i <= i1)).all()
                assert ((lo[i] <= base[:, 1]) & (base[:, 1] + 2 <= hi[i])).all()
            band = np.maximum(hi[i0:i1 + 1] - lo[i0:i1 + 1] + 1, 0).sum()
            narrower |= band < 0.8 * (i1 - i0 + 1) * (j1 - j0 + 1)
        assert math.degrees(b.theta_now) > 90
    assert narrower


def test_serial_blocks_follow_the_per_step_launches():
    """The serial schedule runs up to 64 steps per launch with the actuator moment exact in time and
    linear in the tip angle's change within the block; the parallel one launches each step with the
    moment at the last step's angle. A flexor (angle-dependent moment) bending the default finger: the
    two tip-angle histories agree within 0.2 % of the largest angle."""
    sc = spec.load(spec.resolve("fold_inflation"))
    sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, duration=0.3, output_interval=0.05))
    tips = {}
    for schedule in ("serial", "parallel"):
        with Session(sc, "taichi_mpm", {"cells_per_thickness": 2, "schedule": schedule}) as run:
            tips[schedule] = np.array([run.step_to(t)["tip_angle_rad"] for t in output_times(sc)])
    assert np.abs(tips["serial"] - tips["parallel"]).max() < 2e-3 * np.abs(tips["parallel"]).max()


def test_point_loads_act_at_their_arclength():
    """[[loads]] shared by the bins around each arclength: at rest, straight, gravity off, the bins'
    loads have the x resultant of the one load along x and the first moments sum_k f_k x_k of all
    three about the clamp (a load between the clamp and the first bin centre gives the clamp its
    share, at zero arm); after stepping to t the next step's magnitude is the schedule's at t."""
    L, at = 0.05, (0.0005, 0.0237, 0.05)  # [m] by the clamp, between two bin centres, at the tip
    loads = [{"arclength": at[0], "force": 1.0, "direction": [0, 0, -1]},
             {"arclength": at[1], "force": {"times": [0, 0.02], "values": [2.0, 0.0]}, "direction": [1, 0, 0]},
             {"arclength": at[2], "force": 3.0, "direction": [0, 0, -1], "kind": "follower"}]
    sc = spec.from_dict({"id": "t-v1", "finger": {"length": L, "thickness": 0.01, "damping_ratio": 0.5},
                         "actuator": {"model": "constant_moment", "moment": 0.0}, "environment": {"gravity": [0, 0, 0]},
                         "simulation": {"duration": 0.02, "output_interval": 0.01}, "loads": loads})
    with Session(sc, "taichi_mpm", {"cells_per_thickness": 2}) as run:
        b = run.backend
        f = b.solver.bin_f.to_numpy().astype(np.float64) * (b.n_lattice / b.n_bins)  # [N] per bin
        x = b.solver.bin_c.to_numpy()[:, 0].astype(np.float64)
        assert f[:, 0].sum() == pytest.approx(2.0, rel=1e-5)
        assert f[:, 0] @ x == pytest.approx(2.0 * at[1], rel=1e-5)
        assert f[:, 1] @ x == pytest.approx(-(1.0 * at[0] + 3.0 * at[2]), rel=1e-5)
        assert -4.0 < f[:, 1].sum() < -3.0
        run.step_to(0.01, observe=False)
        assert b.solver.load_mag.to_numpy()[1] == pytest.approx(1.0, rel=1e-5)


def test_a_second_precision_releases_the_first_model_with_a_clear_error():
    """Taichi holds one precision per process: building an f64 model after an f32 one re-initialises it,
    and the first model then refuses to step (instead of reading freed fields)."""
    sc = spec.from_dict(tomllib.loads('id = "t-v1"\n' + FINGER.format(length=0.03, thickness=0.01, damping=0.5)
                                      + _moment_case(0.005, duration=0.02, ramp=0.01)))
    with Session(sc, "taichi_mpm", {"cells_per_thickness": 2, "precision": "f32"}) as first:
        first.step_to(0.01)
        with Session(sc, "taichi_mpm", {"cells_per_thickness": 2, "precision": "f64"}) as second:
            second.step_to(0.01)
            assert any("re-initialised" in n for n in second.backend.notes)
        with pytest.raises(RuntimeError, match="re-initialised Taichi"):
            first.step_to(0.02)


def test_underwater_contact_stays_in_the_friction_cone():
    """grasp_cube_underwater (mu = 0.2, added mass twice the finger's own) with the square tip, whose
    own particles (carrying the added mass) touch the cube: its top face pushes the finger within the
    Coulomb cone, |F_x| <= mu |F_z|, at every output while in contact. A node of anisotropic mass
    tensor m I + m_a n n^T stopped along the face normal needs an impulse outside that cone (measured
    0.99 |F_z| before, the tip then slid off the cube to 149 deg); the boundary's impulse lies in it."""
    sc = spec.load(spec.resolve("grasp_cube_underwater"))
    sc = dataclasses.replace(sc, finger=dataclasses.replace(sc.finger, tip="square"))
    mu = sc.obstacles[0].friction
    with Session(sc, "taichi_mpm", {"cells_per_thickness": 2}) as run:
        forces = np.array([run.step_to(t)["contact_force_n"] for t in output_times(sc)])
    pressing = -forces[:, 2] > 0.01  # [N]
    assert pressing.sum() > 10
    assert (np.abs(forces[pressing, 0]) <= mu * np.abs(forces[pressing, 2]) * (1 + 1e-6)).all()


def test_tip_presses_on_the_cube_as_the_reference():
    """grasp_cube (rounded tip, frictionless) at 3 cells per thickness against the elastica with its tip
    contact (trhbench.reference.model, solve_bvp): the point contacts act where the finger's surface touches the
    cube, so the tip angle is off by the section's own bending error (the arc's +0.68 % at 3 cells,
    roughly doubled by the contact; measured +1.48 %) and the force within 3 % (measured -0.7 %). The
    grid boundary engaged up to 1.5 dx above the face (measured -5.1 % in tip angle with the old
    defaults at 3 cells)."""
    from trhbench.reference import model

    sc = spec.load(spec.resolve("grasp_cube"))
    ref = model.equilibrium(sc, sc.simulation.duration)
    with Session(sc, "taichi_mpm", {"cells_per_thickness": 3}) as run:
        for t in output_times(sc):
            last = run.step_to(t, observe=t == output_times(sc)[-1])
    tip, force = last["tip_angle_rad"], np.asarray(last["contact_force_n"])
    assert abs(tip / ref.tip_angle - 1) < 0.02
    assert abs(np.linalg.norm(force) / np.linalg.norm(ref.contact_force) - 1) < 0.03
    assert abs(force[0]) < 1e-3 * abs(force[2])  # frictionless on a horizontal face


def test_the_last_closed_instance_finalises_taichi_so_its_kernel_cache_is_written():
    """A worker ends with os._exit, which skips Taichi's finalise at exit (where it writes the
    offline kernel cache): closing the process's last live instance finalises it instead, and the
    next build initialises Taichi again."""
    from trhbench.backends import taichi_mpm

    sc = spec.load("fold_inflation")
    with Session(sc, "taichi_mpm", quick=True) as first:  # entering builds
        with Session(sc, "taichi_mpm", quick=True):
            pass
        assert "want" in taichi_mpm._TAICHI  # one instance still lives: its fields stay
        first.step_to(0.01)
        generation = taichi_mpm._TAICHI["generation"]
    assert "want" not in taichi_mpm._TAICHI and taichi_mpm._TAICHI["generation"] == generation + 1
    with Session(sc, "taichi_mpm", quick=True) as again:
        assert np.isfinite(again.step_to(0.01)["tip_angle_rad"])
