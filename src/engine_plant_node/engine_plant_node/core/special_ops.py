"""Special operation (Fig 4.22, 6.5.1): idle-speed floor, overrun fuel cut, rev limiter, stall.

Each is a latch or governor state in the engine state and a flag in the outputs, never an exception.
"""
from numba import njit


@njit(cache=True)
def idle_governor(gov_int, speed_rpm, idle_rpm, kp, ki, stalled, dt_s):
    """Idle-air governor: opens the IAC valve (0..1) when speed falls below the idle floor.

    PI with clamping anti-windup; inactive while stalled. Returns (new integrator, opening).
    """
    if stalled:
        return 0.0, 0.0
    e = idle_rpm - speed_rpm
    u_p = kp * e
    gi = gov_int
    if e > 0.0 or gi > 0.0:
        gi = gi + ki * e * dt_s
    gi = min(max(gi, 0.0), 1.0)
    return gi, min(max(u_p + gi, 0.0), 1.0)


@njit(cache=True)
def fuel_cut_latch(active, throttle_deg, speed_rpm, thr_deg, on_rpm, off_rpm):
    """Overrun fuel cut: closed throttle above on_rpm cuts fuel; it returns below off_rpm or on throttle."""
    if active:
        return 0.0 if (speed_rpm < off_rpm or throttle_deg > thr_deg) else 1.0
    return 1.0 if (throttle_deg <= thr_deg and speed_rpm > on_rpm) else 0.0


@njit(cache=True)
def rev_limit_latch(active, speed_rpm, limit_rpm, hyst_rpm):
    """Rev limiter: fuel cut at the limit, restored hyst_rpm below it."""
    if active:
        return 0.0 if speed_rpm < limit_rpm - hyst_rpm else 1.0
    return 1.0 if speed_rpm >= limit_rpm else 0.0


@njit(cache=True)
def stall_latch(stalled, speed_rpm, stall_rpm, restart_rpm):
    """Stall below stall_rpm (no combustion); a motored engine fires again above restart_rpm."""
    if stalled:
        return 0.0 if speed_rpm > restart_rpm else 1.0
    return 1.0 if speed_rpm < stall_rpm else 0.0
