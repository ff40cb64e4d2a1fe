"""Special operation (Fig 4.22): rev limiter, stall, overrun fuel cut, idle floor -- flags, not exceptions."""
import numpy as np

from engine_plant_node.core import (FLAG_FUEL_CUT, FLAG_IDLE_FLOOR, FLAG_REV_LIMIT, FLAG_STALL, EngineInputs,
                                    EngineSim)

from .helpers import stoich_fuel


def test_rev_limiter_holds_speed_under_limit(params):
    """WOT, no load, stoichiometric fuel for 10 s: speed never exceeds the rev limit (plus the overshoot the
    590 deg torque delay allows: < 1 %), and the limiter flag is seen."""
    sim = EngineSim(params, speed_rpm=3000.0, throttle_deg=90.0)
    peak, flagged = 0.0, False
    for _ in range(1000):
        o = sim.advance(EngineInputs(throttle_deg=90.0, fuel_inj_kg_s=stoich_fuel(sim)), 0.01)
        peak = max(peak, o.speed_rpm)
        flagged |= bool(o.flags & FLAG_REV_LIMIT)
    lim = params.special.rev_limit_rpm
    assert flagged
    assert peak < lim * 1.01
    assert o.speed_rpm > lim - 3 * params.special.rev_limit_hyst_rpm   # it sits at the limiter, not far below


def test_large_load_at_small_throttle_stalls_not_negative(params):
    """150 N m at 10 deg is beyond what the engine (and the idle governor) can hold: it stalls, the flag is set,
    speed ends at 0, never negative, and nothing raises."""
    sim = EngineSim(params, speed_rpm=1500.0, throttle_deg=10.0)
    speeds, flags = [], 0
    for _ in range(500):
        o = sim.advance(EngineInputs(throttle_deg=10.0, fuel_inj_kg_s=stoich_fuel(sim), load_torque_nm=150.0), 0.01)
        speeds.append(o.speed_rpm)
        flags |= o.flags
    assert flags & FLAG_STALL
    assert min(speeds) >= 0.0
    assert speeds[-1] == 0.0
    assert o.torque_indicated_nm == 0.0


def test_overrun_fuel_cut(params):
    """Closed throttle above the cut-in speed cuts the injected fuel (flag set, injected fuel 0 although commanded),
    and fuel returns once the speed falls under the reinstatement speed."""
    sim = EngineSim(params, speed_rpm=3000.0, throttle_deg=30.0)
    cmd = 2e-3
    seen_cut = seen_return = False
    for _ in range(600):
        o = sim.advance(EngineInputs(throttle_deg=0.0, fuel_inj_kg_s=cmd), 0.01)
        if o.flags & FLAG_FUEL_CUT:
            seen_cut = True
            assert o.mdot_fuel_inj_kg_s == 0.0
        elif seen_cut:
            seen_return = True
            assert o.mdot_fuel_inj_kg_s == cmd
            assert o.speed_rpm < params.special.fuel_cut_off_rpm + 50.0
            break
    assert seen_cut and seen_return


def test_closed_throttle_returns_to_idle_without_stalling(params):
    """Throttle snapped shut at 2500 rpm, no load: overrun fuel cut, then the IAC dashpot and the idle-floor
    governor catch the engine (the floor flag is seen while it dips under the floor) and it settles at the
    850 rpm idle (+- 30 rpm) instead of stalling."""
    sim = EngineSim(params, speed_rpm=2500.0, throttle_deg=30.0)
    flags = 0
    for _ in range(1500):
        o = sim.advance(EngineInputs(throttle_deg=0.0, fuel_inj_kg_s=stoich_fuel(sim)), 0.01)
        flags |= o.flags
    assert flags & FLAG_FUEL_CUT and flags & FLAG_IDLE_FLOOR
    assert not flags & FLAG_STALL
    assert abs(o.speed_rpm - 850.0) < 30.0


def test_idle_floor_holds_a_small_load(params):
    """10 N m applied at the 8.58 deg idle: the floor governor keeps the engine running with its mean speed
    within 50 rpm of the floor."""
    sim = EngineSim(params, speed_rpm=850.0, throttle_deg=8.58)
    speeds = []
    for _ in range(2000):
        o = sim.advance(EngineInputs(throttle_deg=8.58, fuel_inj_kg_s=stoich_fuel(sim), load_torque_nm=10.0), 0.01)
        speeds.append(o.speed_rpm)
    assert not o.flags & FLAG_STALL
    assert abs(np.mean(speeds[-500:]) - params.special.idle_floor_rpm) < 50.0
