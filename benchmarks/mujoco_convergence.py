"""Convergence and speed of the MuJoCo backends: the measured blocks of docs/backends/mujoco.md.

    .venv/bin/python benchmarks/mujoco_convergence.py [--quick | --dry | --only NAME]

Tip-angle error on fold_inflation over elements x timesteps with the observed order (and held at
rest to 3 s, as the static reference assumes), the adapter against a bare mj_step loop, the shipped
scenarios at the defaults, and the checks that damping, added mass and buoyancy are really there.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from trhbench.physics import added_mass_per_length
from trhbench.reference import model
from trhbench.run.simulate import simulate
from trhbench.studies.convergence import Bare, Block, Table, main, variant
from trhbench.testing.scenarios import from_toml, gravity_sag, ring_down

DOC = Path(__file__).resolve().parents[1] / "docs" / "backends" / "mujoco.md"
HELD = variant("fold_inflation", "fold_inflation_held-v1", simulation__duration="3.0 s")
COLUMNS = ("dt", "tip_angle_error_pct", "order:tip_angle_error_pct", "tip_position_error_rel", "steps_per_s",
           "realtime_factor", "us_per_step", "setup_s")
ROD = {"dt": [1e-3, 2e-3, 4e-3], "n_elements": [5, 10, 16]}  # 16: the most MuJoCo compiles (n < L / thickness)
CHAIN = {"dt": [5e-4, 1e-3, 2e-3], "n_links": [5, 10, 20, 40, 80]}
SHIPPED = ("fold_inflation", "grasp_cube", "underwater_drag")
HELD_COLUMNS = ("tip_angle_error_pct", "order:tip_angle_error_pct", "not_settled")




def ring_down_of(name, settings, zeta, rho):
    """Free vibration after a released moment: (period [s], damping ratio) of the smoothed tip z."""
    trace = simulate(from_toml(ring_down(rho, zeta)), name, settings)
    zs = np.array([f["z_m"][-1] for f in trace.frames[1:]][100:])
    z = np.convolve(zs - zs.mean(), np.ones(15) / 15, mode="valid")  # 15 ms: removes higher-mode ripple
    up = np.nonzero((z[:-1] < 0) & (z[1:] >= 0))[0]
    period = float(np.mean(np.diff(up - z[up] / (z[up + 1] - z[up])))) * 1e-3
    z = np.convolve(zs - zs[-200:].mean(), np.ones(9) / 9, mode="valid")
    peaks = [i for i in range(1, len(z) - 1) if z[i] > max(z[i - 1], 0) and z[i] >= z[i + 1]]
    delta = math.log(z[peaks[0]] / z[peaks[1]])
    return period, delta / math.hypot(2 * math.pi, delta)


def physics(ctx) -> str:
    """Damping ratio, added-mass period ratio and buoyancy sag ratio of both models, against the spec's."""
    water = from_toml(ring_down(1000.0))
    mu, m_a = water.finger.mass_per_length, added_mass_per_length(water)
    out = ["| backend | damping ratio / spec | T_air / T_water / expected | sag ratio / expected |", "|---|---|---|---|"]
    for name, settings in list({"mujoco_rod": {"n_elements": 10, "dt": 1e-3}, "mujoco_chain": {"n_links": 10}}.items())[
            :1 if ctx.quick else 2]:
        (_, zeta), (t_air, zeta0) = ring_down_of(name, settings, 0.1, 0.5), ring_down_of(name, settings, 0.0, 0.5)
        t_water, _ = ring_down_of(name, settings, 0.0, 1000.0)
        sags = [simulate(from_toml(gravity_sag(rho)), name, settings).final["z_m"][-1]
                for rho in (0.5, 575.0)]
        out.append(f"| {name} | {zeta:.3f} (numerical {zeta0:.3f}) / 0.100 | {t_air / t_water:.3f} / "
                   f"{math.sqrt(mu / (mu + m_a)):.3f} | {sags[1] / sags[0]:.3f} / 0.500 |")
    return "\n".join(out)


PARTS = [
    Table("rod", ("mujoco_rod",), ("fold_inflation",), ("n_elements", *COLUMNS), ROD, order="n_elements"),
    Table("rod-held", ("mujoco_rod",), (HELD,), ("n_elements", *HELD_COLUMNS), {**ROD, "dt": [1e-3]}, order="n_elements"),
    Table("chain", ("mujoco_chain",), ("fold_inflation",), ("n_links", *COLUMNS), CHAIN, order="n_links"),
    Table("chain-held", ("mujoco_chain",), (HELD,), ("n_links", *HELD_COLUMNS), {**CHAIN, "dt": [5e-4]}, order="n_links"),
    Bare("bare", ("mujoco_rod", "mujoco_chain"), ("fold_inflation", "underwater_drag")),
    Table("shipped", ("mujoco_rod", "mujoco_chain"), SHIPPED,
          ("scenario", "backend", "tip_angle_deg", "tip_angle_ref_deg", "tip_angle_error_pct", "tip_position_error_rel",
           "contact_force_n", "contact_force_ref_n", "contact_force_error_pct", "realtime_factor", "setup_s")),
    Block("physics", physics),
]

if __name__ == "__main__":  # the fork server re-imports this module in each case's process
    sys.exit(main(DOC, PARTS))
