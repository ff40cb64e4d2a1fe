"""Special operation (Fig 4.22): engine-protection limit, stall, idle floor -- flags, not exceptions.

The overrun fuel cut and the rev limiter are the ECU's (afr_controller_node.core.ecu_functions,
test/controllers/test_ecu_functions.py): the plant burns every fuel command it gets and only reports a zero
command as FLAG_FUEL_CUT; it keeps a hard protection cut far above the ECU's limiter.
"""
import math

import numpy as np

from engine_plant_node.core import (FLAG_FUEL_CUT, FLAG_IDLE_FLOOR, FLAG_REV_LIMIT, FLAG_STALL, EngineInputs,
                                    EngineSim, with_changes)

from .helpers import stoich_fuel


def test_protection_limit_cuts_and_flags(params):
    """WOT, no load, stoichiometric fuel for 10 s (no ECU limiter in front): the plant's protection cut holds the
    speed under its limit (plus the overshoot the 590 deg torque delay allows: < 1 %), every flagged step injects
    nothing although fuel is commanded, and the engine sits at the limit band, not far below it."""
    sim = EngineSim(params, speed_rpm=3000.0, throttle_deg=90.0)
    lim, hyst = params.special.protection_rpm, params.special.protection_hyst_rpm
    assert lim < params.crankshaft.speed_max_rpm
    peak, flagged = 0.0, 0
    for _ in range(1000):
        cmd = stoich_fuel(sim)
        o = sim.advance(EngineInputs(throttle_deg=90.0, fuel_inj_kg_s=cmd), 0.01)
        peak = max(peak, o.speed_rpm)
        if o.flags & FLAG_REV_LIMIT:
            flagged += 1
            assert cmd > 0.0 and o.mdot_fuel_inj_kg_s == 0.0
            assert not o.flags & FLAG_FUEL_CUT            # a protection cut is not an ECU (zero-command) cut
    assert flagged > 0
    assert peak < lim * 1.01
    assert o.speed_rpm > lim - 3 * hyst


def test_fuel_at_closed_throttle_and_high_speed_is_burned(params):
    """Closed throttle at 3000 rpm (speed mode): the old plant-side overrun cut is gone, so every step injects
    exactly the commanded fuel and FLAG_FUEL_CUT never appears; a zero command on the running engine is flagged
    FLAG_FUEL_CUT (the ECU cut) with zero injected fuel, and fuel returns with the command."""
    w = 3000.0 * math.pi / 30.0
    sim = EngineSim(params, speed_rpm=3000.0, throttle_deg=30.0)
    cmd = 2e-3
    for _ in range(300):
        o = sim.advance(EngineInputs(throttle_deg=0.0, fuel_inj_kg_s=cmd, load_mode="speed",
                                     speed_setpoint_rad_s=w), 0.01)
        assert o.mdot_fuel_inj_kg_s == cmd
        assert not o.flags & FLAG_FUEL_CUT
    for _ in range(50):
        o = sim.advance(EngineInputs(throttle_deg=0.0, fuel_inj_kg_s=0.0, load_mode="speed",
                                     speed_setpoint_rad_s=w), 0.01)
        assert o.flags & FLAG_FUEL_CUT and o.mdot_fuel_inj_kg_s == 0.0
    o = sim.advance(EngineInputs(throttle_deg=0.0, fuel_inj_kg_s=cmd, load_mode="speed", speed_setpoint_rad_s=w),
                    0.01)
    assert o.mdot_fuel_inj_kg_s == cmd and not o.flags & FLAG_FUEL_CUT


def test_stalled_engine_with_zero_fuel_is_not_a_fuel_cut(params):
    """FLAG_FUEL_CUT means a *running* engine on a zero command: a stalled engine (no load can turn it) with no
    fuel is flagged FLAG_STALL only."""
    sim = EngineSim(params, speed_rpm=300.0, throttle_deg=8.58)
    for _ in range(200):
        o = sim.advance(EngineInputs(throttle_deg=8.58, fuel_inj_kg_s=0.0, load_torque_nm=50.0), 0.01)
    assert o.flags & FLAG_STALL and not o.flags & FLAG_FUEL_CUT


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


def test_closed_throttle_returns_to_idle_without_stalling(params):
    """Throttle snapped shut at 2500 rpm, no load, stoichiometric fuel throughout (no ECU cut): the IAC dashpot
    and the idle-floor governor catch the engine (the floor flag is seen while it dips under the floor) and it
    settles at the 850 rpm idle (+- 30 rpm) instead of stalling; the plant itself never cuts the fuel."""
    sim = EngineSim(params, speed_rpm=2500.0, throttle_deg=30.0)
    flags = 0
    for _ in range(1500):
        o = sim.advance(EngineInputs(throttle_deg=0.0, fuel_inj_kg_s=stoich_fuel(sim)), 0.01)
        flags |= o.flags
    assert flags & FLAG_IDLE_FLOOR
    assert not flags & (FLAG_FUEL_CUT | FLAG_STALL)
    assert abs(o.speed_rpm - 850.0) < 30.0


def test_idle_governor_off_leaves_the_idle_air_to_the_ecu(params):
    """``special.idle_governor_enabled: false`` (a real ECU owns the idle-air valve): with the throttle shut the
    only air is the calibrated bypass, so the same snap-shut as above stalls the engine, the floor flag never
    appears, and the air drawn at the end is the bypass flow alone (the governor's version idles on ~50x more)."""
    q = with_changes(params, special={"idle_governor_enabled": False})
    sims = {}
    for name, p in (("on", params), ("off", q)):
        sim = EngineSim(p, speed_rpm=2500.0, throttle_deg=30.0)
        flags = 0
        for _ in range(1500):
            o = sim.advance(EngineInputs(throttle_deg=0.0, fuel_inj_kg_s=stoich_fuel(sim)), 0.01)
            flags |= o.flags
        sims[name] = (o, flags)
    off, off_flags = sims["off"]
    assert off_flags & FLAG_STALL and not off_flags & FLAG_IDLE_FLOOR
    assert off.speed_rpm == 0.0
    assert 0.0 < off.mdot_throttle_kg_s < params.throttle.bypass_flow_kg_s * 1.01
    assert sims["on"][0].mdot_throttle_kg_s > 20.0 * off.mdot_throttle_kg_s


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
