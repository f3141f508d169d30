"""Dynamic reference: convergence in resolution and tolerance, wall times, and the published engines'
underwater_drag trajectories against it (the tables of docs/dynamic-reference.md).

    .venv/bin/python benchmarks/dynamic_reference.py
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from trhbench import physics
from trhbench import spec
from trhbench.reference import dynamics, model
from trhbench.studies import sweep

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ("fold_inflation", "underwater_drag")
MODES = (3, 4, 5, 6, 8, 10, 12, 16)
RTOLS = (1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
FINEST = {"n": 20, "rtol": 1e-11}  # the comparison solution of the convergence tables


def output_times(scenario) -> np.ndarray:
    """The scenario's output grid [s]."""
    sim = scenario.simulation
    return np.arange(0.0, sim.duration + 1e-9, sim.output_interval)


def solve(scenario, n, rtol, t=None):
    return dynamics.DynamicReference(scenario, n, rtol).solve(output_times(scenario) if t is None else t)


def max_diff_deg(a, b) -> float:
    return float(np.degrees(np.max(np.abs(a.tip_angle_rad - b.tip_angle_rad))))


def order_rows(values, errors):
    """Per step between successive resolutions: the observed algebraic order (`sweep.local_orders`,
    values as counts) and the decimal digits gained per unit of v (the measure of exponential,
    spectral convergence)."""
    orders = [None, *sweep.local_orders(values, errors)]
    rows = []
    for i, (v, e, p) in enumerate(zip(values, errors, orders)):
        d = f"{-math.log10(e / errors[i - 1]) / (v - values[i - 1]):.2f}" if p is not None else ""
        rows.append((v, e, "" if p is None else f"{p:.1f}", d))
    return rows


def convergence_tables(scenario) -> None:
    finest = solve(scenario, FINEST["n"], FINEST["rtol"])
    print(f"\n### {scenario.id}: against n = {FINEST['n']}, rtol = {FINEST['rtol']:g} "
          f"({finest.info['wall_s']:.1f} s)\n")
    print("| n (rtol 1e-11) | max tip-angle error [deg] | observed order | digits per mode | wall [s] |")
    print("|---|---|---|---|---|")
    runs = [solve(scenario, n, FINEST["rtol"]) for n in MODES]
    for (n, e, p, d), run in zip(order_rows(MODES, [max_diff_deg(r, finest) for r in runs]), runs):
        print(f"| {n} | {e:.2e} | {p} | {d} | {run.info['wall_s']:.2f} |")
    print("\n| rtol (n 12) | max tip-angle error [deg] | observed order in rtol | steps | wall [s] |\n|---|---|---|---|---|")
    runs = [solve(scenario, 12, r) for r in RTOLS]
    errors = [max_diff_deg(r, finest) for r in runs]
    for (r, e, p, _), run in zip(order_rows([1 / r for r in RTOLS], errors), runs):
        print(f"| {1 / r:.0e} | {e:.2e} | {p} | {run.info['steps']} | {run.info['wall_s']:.2f} |")


def default_row(scenario) -> dynamics.DynamicSolution:
    start = time.perf_counter()
    sol = dynamics.dynamic_reference(scenario, output_times(scenario))
    total = time.perf_counter() - start
    i = sol.info
    print(f"| {scenario.id} | {i['n_segments']} | {i['rtol']:g} | {i['wall_s']:.2f} | {total:.2f} | "
          f"{sol.error_deg:.1e} | {i['space_error_deg']:.1e} | {i['time_error_deg']:.1e} |")
    return sol


def first_peak(t, angle_deg, final_deg):
    """First local maximum above half the final angle (parabola through the sampled one):
    time [s], angle [deg]; (nan, nan) when the series has none."""
    above = (angle_deg[1:-1] > 0.5 * final_deg) & (angle_deg[1:-1] >= angle_deg[:-2]) & (angle_deg[1:-1] > angle_deg[2:])
    if not np.any(above):
        return float("nan"), float("nan")
    i = int(np.argmax(above)) + 1
    a, b, c = angle_deg[i - 1: i + 2]
    shift = 0.5 * (a - c) / (a - 2 * b + c)
    return t[i] + shift * (t[i + 1] - t[i]), b - 0.25 * (a - c) * shift


def reference_series(scenario, t, fine, added_mass):
    """(series at t [deg], series on the fine grid [deg], error_deg) of the converged reference."""
    sol = dynamics.dynamic_reference(scenario, t)
    n, rtol = sol.info["n_segments"], sol.info["rtol"]
    at = lambda times: np.degrees(dynamics.DynamicReference(scenario, n, rtol, added_mass=added_mass)
                                  .solve(times).tip_angle_rad)
    return at(t), at(fine), sol.error_deg


def engine_table(scenario) -> None:
    records = json.loads((ROOT / "results" / "results.json").read_text())["records"]
    t = output_times(scenario)
    fine = np.linspace(0.0, t[-1], 15001)
    refs = {am: reference_series(scenario, t, fine, am) for am in ("lagrangian", "morison")}
    peaks = {am: first_peak(fine, r[1], r[1][-1]) for am, r in refs.items()}
    final = refs["lagrangian"][1][-1]
    print(f"\nElastica at the end: {math.degrees(model.equilibrium(scenario, t[-1]).tip_angle):.2f} deg; "
          f"reference error_deg {refs['lagrangian'][2]:.0e}\n")
    print("| series | first peak [deg] | time to peak [ms] | peak − ref [deg] | RMS vs ref [deg] | max vs ref [deg] "
          "| peak − Morison ref [deg] | RMS vs Morison ref [deg] |\n|---|---|---|---|---|---|---|---|")
    rows = [(f"**reference ({am} added mass)**", fine, refs[am][1]) for am in refs]
    rows += [(r["backend"], np.asarray(r["series"]["t_s"]), np.asarray(r["series"]["tip_angle_deg"]))
             for r in records if r["scenario"] == scenario.id and r["status"] == "ok" and r["backend"] != "analytic"]
    lag = model.Lagrangian(scenario)
    rows.append(("lagrangian (rerun here)", t, np.degrees(lag.simulate(t)[0] * lag.L)))
    for name, ts, deg in rows:
        tp, ap = first_peak(ts, deg, final)
        cells = [f"{ap:.2f}", f"{tp * 1e3:.0f}"]
        for am in refs:
            diff = np.interp(t, ts, deg) - refs[am][0]
            cells += [f"{ap - peaks[am][1]:+.2f}", f"{np.sqrt(np.mean(diff**2)):.2f}"]
            cells += [f"{np.max(np.abs(diff)):.2f}"] if am == "lagrangian" else []
        print("| " + " | ".join([name] + cells) + " |")


def closed_form_checks() -> None:
    """The tests' closed-form checks with their measured relative deviations (tests/reference/test_dynamic.py)."""
    sys.path.insert(0, str(ROOT / "tests"))
    import test_dynamic as td
    from conftest import moment_scenario

    vac = moment_scenario(moment="0 mN*m", env=td.VACUUM, zeta=0.0)
    water = moment_scenario(moment="0 mN*m", env='medium = "fresh_water"\ndrag_coefficient = 0', zeta=0.0)
    kv = moment_scenario(moment="0 mN*m", env=td.VACUUM, zeta=0.05)
    sea = moment_scenario(moment="0 mN*m", env='medium = "sea_water"', zeta=0.0)
    w_vac, w_water = td.measured_omega(td.free_mode1(vac, 1e-3, 4)), td.measured_omega(td.free_mode1(water, 1e-3, 3))
    zeta = kv.finger.bending_viscosity * td.omega1_closed_form(kv.finger) / (2 * kv.finger.bending_stiffness)
    sol = td.free_mode1(kv, 1e-3, 4)
    p = np.abs(td.peaks(sol.t_s, sol.tip_angle_rad))
    sol = td.free_mode1(sea, 0.03, 4, per_period=200)
    amp = np.abs(td.peaks(sol.t_s, sol.tip_z_m))
    rows = [("first-mode frequency, vacuum [rad/s]", w_vac, td.omega1_closed_form(vac.finger)),
            ("added-mass frequency ratio", w_water / w_vac,
             (1 + physics.added_mass_per_length(water) / water.finger.mass_per_length) ** -0.5),
            ("log decrement, zeta = 0.05", 2 * np.mean(np.log(p[:-1] / p[1:])), 2 * np.pi * zeta / math.sqrt(1 - zeta**2)),
            ("drag: d(1/A)/d(cycle) [1/m]", np.polyfit(np.arange(len(amp)) / 2, 1 / amp, 1)[0],
             8 / 3 * td.galerkin_drag_beta(sea))]
    print("| check | measured | closed form | relative deviation |\n|---|---|---|---|")
    for name, got, want in rows:
        print(f"| {name} | {got:.6g} | {want:.6g} | {got / want - 1:+.2e} |")


def main() -> None:
    print("## Closed-form checks\n")
    closed_form_checks()
    print("\n## Convergence")
    for name in SHIPPED:
        convergence_tables(spec.load(name))
    print("\n## Default (dynamic_reference)\n")
    print("| scenario | n | rtol | solve wall [s] | with error estimate [s] | error_deg | space part | time part |")
    print("|---|---|---|---|---|---|---|---|")
    for name in SHIPPED:
        default_row(spec.load(name))
    print("\n## underwater_drag: published engine series against the reference")
    engine_table(spec.load("underwater_drag"))


if __name__ == "__main__":
    main()
