"""Special operation (Fig 4.22, 6.5.1): idle-speed floor, engine-protection overspeed cut, stall.

Each is a latch or governor state in the engine state and a flag in the outputs, never an exception. The overrun
fuel cut and the rev limiter are ECU decisions (afr_controller_node.core.ecu_functions), not the engine's; the
plant only reports a zero fuel command (FLAG_FUEL_CUT). The idle governor stands for the ECU's idle-air valve
(an actuator the AFR bench does not expose) and is switched off with ``special.idle_governor_enabled``.
"""
from numba import njit


@njit(cache=True)
def idle_governor(gov_int, speed_rpm, idle_rpm, kp, ki, stalled, dt_s):
    """Idle-speed floor: PI on the speed deficit below the floor, returning (new integrator, trim opening 0..1).

    Clamping anti-windup; the integrator bleeds off only through negative error, so above the floor the trim
    returns to zero. Inactive while stalled.
    """
    if stalled:
        return 0.0, 0.0
    e = idle_rpm - speed_rpm
    gi = min(max(gov_int + ki * e * dt_s, 0.0), 1.0)
    return gi, min(max(kp * e + gi, 0.0), 1.0)


@njit(cache=True)
def iac_feedforward(plate_area_m2, idle_plate_area_m2, iac_area_m2):
    """IAC 'dashpot' opening that replaces the plate area missing below the idle throttle position (0..1).

    With it, closing the throttle below the idle position (8.58 deg, 6.5.1) keeps the idle air instead of
    starving the engine; the PI trim above only has to cover load.
    """
    if iac_area_m2 <= 0.0:
        return 0.0
    return min(max((idle_plate_area_m2 - plate_area_m2) / iac_area_m2, 0.0), 1.0)


@njit(cache=True)
def overspeed_latch(active, speed_rpm, limit_rpm, hyst_rpm):
    """Engine-protection cut (bench overspeed trip): fuel off at limit_rpm, back hyst_rpm below it."""
    if active:
        return 0.0 if speed_rpm < limit_rpm - hyst_rpm else 1.0
    return 1.0 if speed_rpm >= limit_rpm else 0.0


@njit(cache=True)
def stall_latch(stalled, speed_rpm, stall_rpm, restart_rpm):
    """Stall below stall_rpm (no combustion); a motored engine fires again above restart_rpm."""
    if stalled:
        return 0.0 if speed_rpm > restart_rpm else 1.0
    return 1.0 if speed_rpm < stall_rpm else 0.0
