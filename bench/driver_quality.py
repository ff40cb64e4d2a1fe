"""Driver-model quality per drive cycle (issue 12 item 6): overrun fuel-cut chatter, band tracking, throttle at
gear changes. Runs the real plant core + stoichiometric feed-forward injector behind the ECU base functions
(afr_bench.lab.stoich.StoichController: overrun fuel cut and rev limiter of controllers.yaml ``ecu_functions``) +
the drive-cycle core in one process (the lockstep schedule of ``afr_bench.lab.harness.run_closed_loop``, 10 ms
control period).

Usage: .venv/bin/python bench/driver_quality.py [--cycles ece15,nedc,ftp75] [--gear-strategy NAME]
                                                [--detail] [--fresh-map]

Gear strategy: by default each cycle runs with the strategy the experiments use for it (``afr-bench
experiments`` cycles, afr_bench.experiments.specs: nedc -> table 6.6 ``nedc``, ftp75 -> 6.8 ``ftp75``,
japan_10_15mode -> 6.10 ``japan_10_15mode``); a cycle the experiments do not run uses its own default
(gear_strategies.yaml ``cycle_defaults``: ECE-15 = the regulation gear column). ``--gear-strategy NAME`` forces
one strategy for all cycles (``regulation`` = the trace's gear column).

``--fresh-map`` builds the driver's torque map from the current plant in memory (afr_bench.lab.make_torque_map,
nothing written) instead of the shipped config/torque_map.yaml: use it while a plant change has not yet been
followed by a regenerated map.

Per cycle it prints:
* fuel-cut entries: rising edges of the plant's FLAG_FUEL_CUT (output column O_FLAGS: the engine ran on a zero
  fuel command, i.e. the ECU base functions cut), and how many of them lasted under 1 s (the chatter of a driver
  toggling the throttle around the closed-throttle torque); ``ecu`` = the base functions' own count of entries;
* time outside +-2 km/h (the profile's band count) and the largest speed error;
* gear changes: the largest throttle commanded from the moment the clutch opens for a shift until 0.5 s after
  it locks again, next to the throttle the trace's acceleration needs there (steady map throttle for the
  torque that gives the trace acceleration at the new gear and speed, the same law the locked driver uses),
  and the largest excess of the first over the second.
Figures only, no assertions (test/drive_cycle/test_driver_coast.py asserts).
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

import engine_plant_node.core as plant
from engine_plant_node.core import layout as L
from afr_bench.lab.harness import run_closed_loop
from afr_bench.lab.stoich import StoichController
from drive_cycle_node.core import make_scenario
from drive_cycle_node.core.drive_cycle import LOCKED

#: gear-change window tail: the throttle is watched this long after the clutch locks again [s]
SHIFT_TAIL_S = 0.5




def fuel_cut_entries(time_s: np.ndarray, flags: np.ndarray) -> list[tuple[float, float]]:
    """[(entry time, duration)] of the FLAG_FUEL_CUT runs (a run still active at the end counts to the end)."""
    on = (flags.astype(np.int64) & plant.FLAG_FUEL_CUT) != 0
    out, start = [], None
    for t, f in zip(time_s, on):
        if f and start is None:
            start = t
        elif not f and start is not None:
            out.append((float(start), float(t - start)))
            start = None
    if start is not None:
        out.append((float(start), float(time_s[-1] - start)))
    return out


def needed_throttle_deg(profile, t: float, gear: int, v_mps: float, omega_rad_s: float) -> float:
    """Map throttle for the torque that gives the trace acceleration (previewed) in ``gear`` at ``v_mps``."""
    drv, vp, veh = profile.driver, profile.vp, profile.vehicle
    _, a_ff = drv.reference(t)
    n, eta, r = vp.total_ratio(gear), vp.total_efficiency(gear), vp.tire_radius_m
    m_eq = veh.equivalent_mass_kg + vp.engine_inertia_kg_m2 * n * n / (r * r * eta)
    f_req = m_eq * a_ff + veh.road_load_n(v_mps)
    t_req = f_req * r / (eta * n) if f_req >= 0.0 else f_req * r * eta / n
    return profile.map.throttle_for(t_req, omega_rad_s)


def fresh_torque_map():
    """The driver's map built from the current plant (same grid as the shipped one), not written anywhere."""
    import tempfile
    import yaml
    from afr_bench.lab.make_torque_map import build
    from drive_cycle_node.core.torque_map import load_torque_map
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as fh:
        yaml.safe_dump(build(), fh, default_flow_style=None, sort_keys=False)
    try:
        return load_torque_map(fh.name)
    finally:
        Path(fh.name).unlink()


def experiment_strategy(cycle: str):
    """The gear strategy ``afr-bench experiments`` runs ``cycle`` with (None: not an experiment cycle, the
    cycle's default applies)."""
    from afr_bench.experiments.specs import EXPERIMENTS
    for e in EXPERIMENTS.values():
        for t in e.tests:
            if t.scenario == cycle and t.drive.get("gear_strategy"):
                return t.drive["gear_strategy"]
    return None


def measure(cycle: str, gear_strategy=None, params=None, torque_map=None) -> dict:
    """Figures for ``cycle``; ``gear_strategy`` None = the experiments' strategy for it (else its default)."""
    params = params or plant.load_engine_params()
    gear_strategy = gear_strategy or experiment_strategy(cycle)
    p = make_scenario(cycle, gear_strategy=gear_strategy, engine_inertia_kg_m2=params.crankshaft.i_eff_kg_m2,
                      torque_map=torque_map)
    shifts = []          # dicts: start, end, max_thr, max_need
    cur = {"w": None, "tail_end": None, "n_shifts": 0}

    def hook(k, sensors, o, fuel):
        t = float(o[L.O_TIME])
        thr = float(p._last_cmd.throttle_deg)
        w = cur["w"]
        if p.stats.n_shifts != cur["n_shifts"]:          # a shift started at this step
            cur["n_shifts"] = p.stats.n_shifts
            if w is not None:
                shifts.append(w)
            w = cur["w"] = {"start": t, "end": None, "gear": p.gear, "max_thr": thr, "t_max": t, "need": 0.0}
            cur["tail_end"] = None
        if w is None:
            return
        if thr > w["max_thr"]:
            w["max_thr"], w["t_max"] = thr, t
        if p.gear >= 1:
            w["need"] = max(w["need"], needed_throttle_deg(p, t, p.gear, p.vehicle.speed_mps,
                                                           float(o[L.O_OMEGA])))
        if p.state == LOCKED and cur["tail_end"] is None:
            cur["tail_end"] = t + SHIFT_TAIL_S
        if cur["tail_end"] is not None and t >= cur["tail_end"]:
            w["end"] = t
            shifts.append(w)
            cur["w"] = None

    sim = plant.EngineSim(params, speed_rpm=850.0, throttle_deg=8.58)
    t0 = time.perf_counter()
    ctrl = StoichController()
    res = run_closed_loop(params, p, ctrl, control_dt_s=0.01, sim=sim, on_step=hook)
    if cur["w"] is not None:
        shifts.append(cur["w"])
    wall = time.perf_counter() - t0
    fc = fuel_cut_entries(res.time_s, res.outputs[:, L.O_FLAGS])
    s = p.summary()
    worst = max(shifts, key=lambda w: w["max_thr"], default=None)
    excess = max(shifts, key=lambda w: w["max_thr"] - w["need"], default=None)
    return {"cycle": cycle, "strategy": s["gear_strategy"], "fuel_cut": fc, "ecu": ctrl.status(),
            "fuel_cut_short": [e for e in fc if e[1] < 1.0],
            "outside_s": s["band_violation_time_s"], "max_err_kmh": s["max_speed_error_kmh"],
            "intervals": s["violation_intervals_s"], "shifts": shifts, "worst_shift": worst,
            "worst_excess": excess, "residual": s["energy_residual_rel"], "wall_s": wall,
            "throttle_deg": res.throttle_deg, "time_s": res.time_s}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", default="ece15,nedc,ftp75", help="comma-separated cycle names")
    ap.add_argument("--gear-strategy", default=None,
                    help="force one gear strategy for all cycles (default: each cycle's experiment strategy - "
                         "nedc->nedc, ftp75->ftp75, japan_10_15mode->japan_10_15mode - else the cycle's own "
                         "default, e.g. ece15->regulation)")
    ap.add_argument("--detail", action="store_true", help="list fuel-cut entries, shifts and band intervals")
    ap.add_argument("--fresh-map", action="store_true",
                    help="driver's torque map from the current plant (in memory) instead of torque_map.yaml")
    a = ap.parse_args(argv)
    params = plant.load_engine_params()
    tmap = fresh_torque_map() if a.fresh_map else None
    print(f"{'cycle':8s} {'strategy':18s} {'fc entries':>10s} {'<1 s':>5s} {'outside':>8s} {'max err':>8s} "
          f"{'shifts':>6s} {'max shift thr':>14s} {'need there':>10s} {'max excess':>10s} {'audit':>7s} {'wall':>6s}")
    for c in filter(None, a.cycles.split(",")):
        r = measure(c.strip(), a.gear_strategy, params, tmap)
        w, x = r["worst_shift"], r["worst_excess"]
        wthr = f"{w['max_thr']:.1f} @{w['t_max']:.1f}" if w else "-"
        print(f"{c:8s} {r['strategy']:18s} {len(r['fuel_cut']):10d} {len(r['fuel_cut_short']):5d} "
              f"{r['outside_s']:7.2f}s {r['max_err_kmh']:7.2f} {len(r['shifts']):6d} {wthr:>14s} "
              f"{(w['need'] if w else math.nan):10.1f} "
              f"{(x['max_thr'] - x['need'] if x else math.nan):10.1f} {100 * r['residual']:6.2f}% "
              f"{r['wall_s']:5.0f}s", flush=True)
        e = r["ecu"]
        print(f"  ECU base functions: {e.fuel_cut_entries} overrun cut entries, {e.fuel_cut_time_s:.2f} s cut, "
              f"{e.rev_limit_steps} rev-limiter steps", flush=True)
        if a.detail:
            print("  fuel-cut entries (t, duration):",
                  ", ".join(f"{t:.2f}/{d:.2f}" for t, d in r["fuel_cut"]))
            print("  shifts (start, gear, max thr @t, need):",
                  ", ".join(f"{w['start']:.1f} g{w['gear']} {w['max_thr']:.1f}@{w['t_max']:.1f} {w['need']:.1f}"
                            for w in r["shifts"]))
            print("  outside the band:", r["intervals"])
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.exit(main())
