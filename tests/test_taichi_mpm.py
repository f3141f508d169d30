"""taichi_mpm against independent values: the weight a table carries (a force balance), the step
count and particle metric, and the refusal of mass scaling in a fluid. The arc, the propped
cantilever and an unshipped spec are in test_physics_contract.py.

All cases share one ti.init (the backend initialises Taichi once per process) and use coarse grids
(3 cells across the thickness) so that the file runs in well under a minute.
"""
import tomllib

import pytest

pytest.importorskip("taichi")

from trhbench import spec  # noqa: E402
from trhbench.backends.base import Unsupported  # noqa: E402
from trhbench.simulate import Session, output_times  # noqa: E402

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
    """Gravity on, a frictional table under the whole finger: the table carries the weight, less the
    part next to the clamp (within a cell: dx/L = 3.3 %, tolerance 5 %); every step is counted and
    the particle count reported."""
    body = """
[actuator]
model = "constant_moment"
moment = "0 N*m"
[[obstacles]]
size = ["100 mm", "40 mm", "10 mm"]
position = ["50 mm", "0 mm", "-8 mm"]
friction = 0.5
[simulation]
duration = "0.08 s"
output_interval = "0.02 s"
"""
    sc = _scenario(body, length=0.06, thickness=0.006)
    with Session(sc, "taichi_mpm", {"cells_per_thickness": 3}) as run:
        for t in output_times(sc):
            force = run.step_to(t)["contact_force_n"]
        dt, particles = run.backend.dt, run.backend.n_particles
    weight = sc.finger.mass_per_length * sc.finger.length * 9.81
    assert force[2] == pytest.approx(-weight, rel=0.05)
    assert abs(force[0]) < 0.05 * weight
    assert run.trace.steps == int(round(sc.simulation.duration / dt))
    assert run.trace.extra_metrics["particles"] == particles > 0


def test_mass_scaling_is_refused_where_fluid_loads_matter():
    """Mass scaling would change the dynamics that drag and added mass act on."""
    sc = _scenario(_moment_case(0.01, 'medium = "sea_water"'))
    session = Session(sc, "taichi_mpm", {"mass_scale": 4.0})
    with pytest.raises(Unsupported, match="mass_scale"):
        session.build()  # not simulate(): Session.close() reads extra_metrics of an unbuilt model
