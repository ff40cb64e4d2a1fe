"""Lockstep loop around the real plant core for the closed-loop drive-cycle tests.

Uses ``engine_plant_node.core.harness.run_closed_loop`` when it exists; otherwise this module's own loop
with the same schedule (command for step k from the outputs of step k, applied for [k, k+1)) and a
stoichiometric port-flow injector (fuel = port air / 14.7 of the last step), which is all a drive-cycle
test needs from a controller.
"""
from __future__ import annotations

import math

import pytest

plant = pytest.importorskip("engine_plant_node.core")


def to_engine_inputs(cmd, fuel_kg_s):
    return plant.EngineInputs(throttle_deg=cmd.throttle_deg, fuel_inj_kg_s=fuel_kg_s, load_mode=cmd.load_mode,
                              load_torque_nm=cmd.load_torque_nm,
                              speed_setpoint_rad_s=cmd.speed_setpoint_rpm * math.pi / 30.0,
                              extra_inertia_kg_m2=cmd.extra_inertia_kg_m2, clutch_closed=cmd.clutch_closed)


def run_plant(profile, params=None, control_dt_s=0.01, duration_s=None, speed_rpm=850.0, on_step=None):
    params = params or plant.load_engine_params()
    sim = plant.EngineSim(params, speed_rpm=speed_rpm)
    duration = profile.duration_s if duration_s is None else duration_s
    n = int(round(duration / control_dt_s))
    # settle one control period at idle so that the first outputs exist
    out = sim.advance(plant.EngineInputs(throttle_deg=0.0, fuel_inj_kg_s=0.0, load_mode="vehicle",
                                         clutch_closed=False), control_dt_s)
    for k in range(n + 1):
        t = k * control_dt_s
        cmd = profile.command(k, t, sim.sensors(), out)
        if on_step is not None:
            on_step(k, t, out, cmd)
        if k == n:
            break
        fuel = max(out.mdot_port_kg_s, 0.0) / 14.7
        out = sim.advance(to_engine_inputs(cmd, fuel), control_dt_s)
    return params, out
