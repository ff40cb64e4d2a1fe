"""Per-step compute time of the controllers on one recorded sensor sequence (ecu goal: p99 < 1 ms per step).

Records the sensors of one in-process run (the 5.3.3 step test driven by the shipped pid, then a throttle pulse at
2000 rpm: steady and transient steps), then replays exactly that sequence through a fresh controller of each kind
(pid, fuzzy_pid, nn from controllers.yaml; ecu from config/ecu.yaml with the shipped calibration if it exists,
else the EcuCalibration() defaults) and times every ``step`` with time.perf_counter_ns (the last of ``--repeat`` replays, raw). Prints p50 / p99 / max
per kind and the ratio to the pid. Figures only, no assertions.

Usage: .venv/bin/python bench/ecu_step_bench.py [--repeat 3]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from afr_bench.lab import sim
from afr_controller_node.core import make_controller
from afr_controller_node.core.ecu import EcuCalibration, EcuController, load_calibration, load_ecu_params
from afr_bench.lab.tune import STEP_INITIAL
from drive_cycle_node.core.profiles import BreakpointProfile, step_test

DT = 0.01


def recorded_sensors() -> list:
    seq = sim.run(make_controller("pid"), step_test(), initial=STEP_INITIAL).sensors
    pulse = BreakpointProfile("pulse", (0.0, 5.0, 5.001, 10.0, 10.001), (12.0, 12.0, 50.0, 50.0, 12.0), "speed",
                              2000.0, 15.0)
    seq += sim.run(make_controller("pid"), pulse, initial={"speed_rpm": 2000.0, "throttle_deg": 12.0}).sensors
    return seq


def ecu():
    try:
        cal, what = load_calibration(), "shipped ecu_calibration.yaml"
    except (ValueError, FileNotFoundError, OSError):
        cal, what = EcuCalibration(), "EcuCalibration() defaults"
    return EcuController(load_ecu_params(), cal, None), what


def time_kind(make, seq, repeat: int) -> np.ndarray:
    best = None
    for _ in range(repeat):
        c = make()
        ts = np.empty(len(seq))
        for i, s in enumerate(seq):
            t0 = time.perf_counter_ns()
            c.step(s, DT)
            ts[i] = time.perf_counter_ns() - t0
        best = ts          # the last replay, raw (earlier ones warm caches and the allocator)
    return best * 1e-3   # [us]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    seq = recorded_sensors()
    print(f"{len(seq)} recorded steps (5.3.3 step test + 2000 rpm throttle pulse), timings of the last of {a.repeat} replays")
    rows = {}
    for kind in ("pid", "fuzzy_pid", "nn"):
        rows[kind] = time_kind(lambda k=kind: make_controller(k), seq, a.repeat)
    ecu_c, what = ecu()
    rows["ecu"] = time_kind(lambda: ecu()[0], seq, a.repeat)
    p50_pid = np.percentile(rows["pid"], 50)
    p99_pid = np.percentile(rows["pid"], 99)
    print(f"{'kind':10s} {'p50 [us]':>9s} {'p99 [us]':>9s} {'max [us]':>9s} {'p50/pid':>8s} {'p99/pid':>8s}")
    for kind, ts in rows.items():
        p50, p99 = np.percentile(ts, 50), np.percentile(ts, 99)
        print(f"{kind:10s} {p50:9.1f} {p99:9.1f} {ts.max():9.1f} {p50 / p50_pid:8.2f} {p99 / p99_pid:8.2f}")
    print(f"ecu calibration: {what}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
