"""Ideal torque source standing in for the plant in plant-free tests.

Brake torque = steady map torque at (throttle, speed) through a first-order lag (manifold filling,
tau = 0.1 s), plus an idle governor (PI on speed below the idle floor, like the plant's idle air bypass).
Integrates (I_e + I_extra) dw/dt = T_b - T_load with 1 ms steps; modes as the plant contract.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

from drive_cycle_node.core.torque_map import analytic_map


class IdealEngine:
    def __init__(self, inertia_kg_m2=0.15, tau_s=0.1, idle_rad_s=850 * math.pi / 30, dt_s=1e-3,
                 omega_rad_s=850 * math.pi / 30, torque_map=None):
        self.map = torque_map or analytic_map()
        self.i_e, self.tau, self.idle, self.dt = inertia_kg_m2, tau_s, idle_rad_s, dt_s
        self.omega = omega_rad_s
        self.t_lag = 0.0
        self.gov_i = 0.0
        self.time_s = 0.0
        self.t_b = 0.0

    def outputs(self):
        return SimpleNamespace(omega_rad_s=self.omega, torque_brake_nm=self.t_b, time_s=self.time_s)

    def advance(self, cmd, duration_s):
        n = int(round(duration_s / self.dt))
        for _ in range(n):
            t_map = self.map.torque(cmd.throttle_deg, self.omega)
            self.t_lag += (t_map - self.t_lag) * self.dt / self.tau
            deficit = self.idle - self.omega
            self.gov_i = max(0.0, self.gov_i + 2.0 * deficit * self.dt) if deficit > -20 else 0.0
            gov = max(0.0, 1.5 * deficit + self.gov_i) if deficit > -20 else 0.0
            self.t_b = self.t_lag + gov
            if cmd.load_mode == "speed":
                self.omega = cmd.speed_setpoint_rpm * math.pi / 30
            else:
                j = self.i_e
                load = cmd.load_torque_nm
                if cmd.load_mode == "vehicle":
                    if cmd.clutch_closed:
                        j += cmd.extra_inertia_kg_m2
                    else:
                        load = 0.0
                self.omega = max(self.omega + (self.t_b - load) / j * self.dt, 0.0)
            self.time_s += self.dt
        return self.outputs()


def run_lockstep(profile, engine, control_dt_s=0.01, duration_s=None, trace=None):
    """Lockstep schedule of the bench: command for step k from the outputs at t_k, applied [t_k, t_k+1)."""
    duration = profile.duration_s if duration_s is None else duration_s
    n = int(round(duration / control_dt_s))
    out = engine.outputs()
    for k in range(n + 1):
        t = k * control_dt_s
        cmd = profile.command(k, t, None, out)
        if trace is not None:
            trace.append((t, out, cmd))
        if k < n:
            out = engine.advance(cmd, control_dt_s)
    return out
