"""Closed loop around the real plant core for the drive-cycle tests.

Uses ``engine_plant_node.core.harness.run_closed_loop`` (the lockstep reference: command for step k from
the outputs of step k, applied for [k, k+1)) with a stoichiometric feed-forward controller (fuel = MAF /
14.7, what the stoich_injector_node does); falls back to an equivalent local loop if the harness is absent.
"""
from __future__ import annotations

import math

import pytest

plant = pytest.importorskip("engine_plant_node.core")


class StoichController:
    name = "stoich_ff"

    def reset(self):
        pass

    def step(self, sensors, dt_s):
        return max(sensors.maf_kg_s, 0.0) / 14.7

    def track(self, sensors, applied_fuel_kg_s, dt_s):
        pass


def to_engine_inputs(cmd, fuel_kg_s):
    return plant.EngineInputs(throttle_deg=cmd.throttle_deg, fuel_inj_kg_s=fuel_kg_s, load_mode=cmd.load_mode,
                              load_torque_nm=cmd.load_torque_nm,
                              speed_setpoint_rad_s=cmd.speed_setpoint_rpm * math.pi / 30.0,
                              extra_inertia_kg_m2=cmd.extra_inertia_kg_m2, clutch_closed=cmd.clutch_closed)


def run_plant(profile, params=None, control_dt_s=0.01, duration_s=None, speed_rpm=850.0, on_step=None):
    """Run ``profile`` closed loop; ``on_step(k, time_s, flags, cmd)`` sees the plant flags of step k and
    the command the profile gave for it."""
    params = params or plant.load_engine_params()
    try:
        from engine_plant_node.core.harness import run_closed_loop
        from engine_plant_node.core import layout as L
    except ImportError:
        run_closed_loop = None
    if run_closed_loop is not None:
        def hook(k, sensors, o, fuel):
            if on_step is not None:
                on_step(k, float(o[L.O_TIME]), int(o[L.O_FLAGS]), profile._last_cmd)
        sim = plant.EngineSim(params, speed_rpm=speed_rpm, throttle_deg=8.58)
        return run_closed_loop(params, profile, StoichController(), control_dt_s=control_dt_s,
                               duration_s=duration_s, sim=sim, on_step=hook)
    sim = plant.EngineSim(params, speed_rpm=speed_rpm)
    duration = profile.duration_s if duration_s is None else duration_s
    n = int(round(duration / control_dt_s))
    out = sim.last
    for k in range(n):
        s = sim.sensors()
        cmd = profile.command(k, k * control_dt_s, s, out)
        if on_step is not None:
            on_step(k, k * control_dt_s, 0 if out is None else out.flags, cmd)
        out = sim.advance(to_engine_inputs(cmd, StoichController().step(s, control_dt_s)), control_dt_s)
    return out
