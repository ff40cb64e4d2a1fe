"""The throttle pulse test of the ecu goals: constant speed, throttle low <-> high, an edge every 10 s.

mu = lambda_cyl / lambda_d - 1 (in-cylinder lambda, the harness's per-step sample); per edge: the largest |mu| over
[edge + 1 s, edge + 5 s] (goal <= 1 %) and over the whole 10 s after the edge (peak, goal <= 5 %).
"""
from __future__ import annotations

import numpy as np

from drive_cycle_node.core.profiles import BreakpointProfile

LEVELS = {1000.0: (8.8, 40.0), 2000.0: (12.0, 50.0), 3000.0: (15.0, 60.0)}   # rpm: (low, high) throttle [deg]
EDGE_EVERY_S = 10.0
RAMP_S = 0.001


def pulse_profile(speed_rpm: float, duration_s: float = 60.0, low=None, high=None) -> BreakpointProfile:
    lo, hi = LEVELS[speed_rpm] if low is None else (low, high)
    times, thr = [0.0], [lo]
    level = lo
    t = EDGE_EVERY_S
    while t < duration_s - 1e-9:
        nxt = hi if level == lo else lo
        times += [t, t + RAMP_S]
        thr += [level, nxt]
        level = nxt
        t += EDGE_EVERY_S
    return BreakpointProfile(f"pulse_{int(speed_rpm)}", tuple(times), tuple(thr), "speed", float(speed_rpm),
                             float(duration_s), "throttle pulses at constant speed")


def initial(speed_rpm: float) -> dict:
    return {"speed_rpm": speed_rpm, "throttle_deg": LEVELS[speed_rpm][0]}


def edge_metrics(time_s: np.ndarray, lambda_cyl: np.ndarray, lambda_d: float, duration_s: float):
    """[(edge time, max |mu| in [edge+1, edge+5], peak |mu| in [edge, edge+10))] for every edge."""
    mu = np.abs(lambda_cyl / lambda_d - 1.0)
    out = []
    t = EDGE_EVERY_S
    while t < duration_s - 1e-9:
        win = (time_s >= t + 1.0) & (time_s <= t + 5.0)
        seg = (time_s >= t) & (time_s < t + EDGE_EVERY_S)
        out.append((t, float(np.max(mu[win])) if win.any() else float("nan"),
                    float(np.max(mu[seg])) if seg.any() else float("nan")))
        t += EDGE_EVERY_S
    return out
