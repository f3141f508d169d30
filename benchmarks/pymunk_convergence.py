"""Convergence and speed of the pymunk chain backend: the measured blocks of docs/backends/pymunk.md.

    .venv/bin/python benchmarks/pymunk_convergence.py [--quick | --dry | --only NAME]

Error against the elastica reference versus the number of links (settled constant moment with
gravity, so that only the discretisation is measured) and versus the time step (fold inflation,
against the finest step), accuracy against speed, the shipped scenarios at the default and quick
settings, the adapter against the bare space.step, and what pymunk's own DampedRotarySpring damping
gives instead of the joint-space Kelvin–Voigt solve.
"""
from __future__ import annotations

import sys
from pathlib import Path

from trhbench import spec
from trhbench.metrics import registry
from trhbench.run.simulate import simulate
from trhbench.studies.convergence import Bare, Block, Table, main, scenario_file, score
from trhbench.testing.scenarios import settled_moment

DOC = Path(__file__).resolve().parents[1] / "docs" / "backends" / "pymunk.md"
SHIPPED = ("fold_inflation", "grasp_cube", "underwater_drag")
ERRORS = ("tip_angle_error_pct", "tip_position_error_rel")


def native_damping(ctx) -> str:
    """pymunk's own DampedRotarySpring damping c/l instead of the joint-space solve, 20 links, 1 s."""
    from trhbench.backends.pymunk import PymunkChain

    class NativeDamping(PymunkChain):
        def build(self):
            super().build()
            c = self.scenario.finger.bending_viscosity / self.link / (self.u.torque * self.u.T)
            for con in self.space.constraints:
                if isinstance(con, self._pm.DampedRotarySpring):
                    con.damping = c

        def _correct_velocities(self):
            self._read_state()  # the actuator still sees the tip angle

    sc = spec.load(scenario_file(settled_moment("1.0 s", zeta=0.2)
                                 .replace("settled_moment", "settled_moment_zeta02"), ctx.folder))
    out = ["| damping | dt [ms] | tip angle at 1 s [deg] | tip err [%] |", "|---|---|---|---|"]
    for label, cls, dt in (("joint-space Kelvin–Voigt (this backend)", None, 1e-3),
                           ("DampedRotarySpring damping c/l", NativeDamping, 1e-4),
                           ("DampedRotarySpring damping c/l", NativeDamping, 2e-5))[:2 if ctx.quick else 3]:
        try:
            record = score(simulate(sc, "pymunk", {"n_links": 20, "dt": dt}, backend_class=cls), sc)
            out.append(f"| {label} | {dt * 1e3:g} | {registry.cell(record, 'tip_angle_deg')} | "
                       f"{registry.cell(record, 'tip_angle_error_pct')} |")
        except Exception as exc:  # a blow-up is a result here
            out.append(f"| {label} | {dt * 1e3:g} | failed: {exc} | — |")
    return "\n".join(out)


PARTS = [
    Table("links", ("pymunk",), (settled_moment("1.5 s"),), ("n_links", "tip_angle_deg", "tip_angle_ref_deg", ERRORS[0],
                                             "order:" + ERRORS[0], ERRORS[1], "order:" + ERRORS[1]),
          {"dt": [1e-3], "n_links": [5, 10, 20, 40, 80]}, order="n_links"),
    Table("dt", ("pymunk",), ("fold_inflation",), ("dt", "self:trajectory", "order:self:trajectory", *ERRORS),
          {"n_links": [20], "dt": [8e-3, 4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4]}, order="dt"),
    Table("speed", ("pymunk",), ("fold_inflation",), ("n_links", "dt", *ERRORS, "steps_per_s", "realtime_factor"),
          [{"n_links": n, "dt": dt} for n, dt in ((5, 5e-3), (10, 5e-3), (10, 2e-3), (20, 2e-3), (20, 1e-3), (40, 1e-3))]),
    Table("shipped", ("pymunk",), SHIPPED, ("scenario", "settings", "tip_angle_deg", "tip_angle_ref_deg", *ERRORS,
                                           "contact_force_error_pct", "setup_s", "steps_per_s", "realtime_factor"),
          ({}, {"quick": True})),
    Bare("bare", ("pymunk",), SHIPPED, ({"n_links": 10}, {"n_links": 20}, {"n_links": 40})),
    Block("native-damping", native_damping),
]

if __name__ == "__main__":  # the fork server re-imports this module in each case's process
    sys.exit(main(DOC, PARTS))
