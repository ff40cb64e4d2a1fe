"""In-process closed loop with exactly the lockstep schedule of the distributed bench.

Step k: the input profile and the controller see the outputs/sensors of step k (k = 0: the settled start) and
return commands applied over [t_k, t_k + control_dt_s). Sensors and fuel pass through the same unit conversions
as the ROS messages (``wire``), so this run is the bit-exact reference for lockstep tests, and it is what the
tune and train commands simulate (``afr_bench.lab``: a lab tool, it imports the plant and drive-cycle cores).

The profile reads the outputs through the plant-independent view ``drive_cycle_node.core.commands.PlantOutputs``
(built here from the raw row, as drive_cycle_node builds it from EngineState); ``on_step`` and the result keep
the raw rows (``engine_plant_node.core.layout.O_*``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from afr_hil_common.sensors import Sensors, sensors_from_wire, sensors_to_wire
from afr_hil_common.units import g_s_to_kg_s, kg_s_to_g_s, rpm_to_rad_s
from drive_cycle_node.core.commands import PlantOutputs
from engine_plant_node.core import EngineInputs, EngineParams, EngineSim, sensors_from_outputs
from engine_plant_node.core import layout as L


def through_wire(s: Sensors) -> Sensors:
    """Sensors as a controller on the other end of a topic receives them."""
    return sensors_from_wire(sensors_to_wire(s), s.time_s)


def plant_outputs(o: np.ndarray) -> PlantOutputs:
    """The profile's view of a raw plant output row (same values, no unit conversion)."""
    return PlantOutputs(omega_rad_s=float(o[L.O_OMEGA]), torque_brake_nm=float(o[L.O_TBRAKE]),
                        time_s=float(o[L.O_TIME]), flags=int(o[L.O_FLAGS]))


def engine_inputs(cmd, fuel_kg_s: float, spark_advance_deg: float | None = None) -> EngineInputs:
    """Plant inputs from an input command (drive_cycle_node.core.commands.InputCommand or alike) and fuel."""
    return EngineInputs(throttle_deg=cmd.throttle_deg, fuel_inj_kg_s=fuel_kg_s, load_mode=cmd.load_mode,
                        load_torque_nm=cmd.load_torque_nm,
                        speed_setpoint_rad_s=rpm_to_rad_s(cmd.speed_setpoint_rpm),
                        extra_inertia_kg_m2=cmd.extra_inertia_kg_m2, clutch_closed=bool(cmd.clutch_closed),
                        spark_advance_deg=spark_advance_deg)


@dataclass
class ClosedLoopResult:
    """Per control step k = 0..K: ``outputs[k]`` (raw output rows, see layout.O_*) is the state the commands of
    step k were computed from; ``throttle_deg[k]``, ``fuel_kg_s[k]`` ... are those commands (last row: none, nan)."""
    time_s: np.ndarray
    outputs: np.ndarray
    throttle_deg: np.ndarray
    load_torque_nm: np.ndarray
    fuel_kg_s: np.ndarray
    lambda_sensor: np.ndarray

    def column(self, index: int) -> np.ndarray:
        return self.outputs[:, index]

    @property
    def lambda_cyl(self) -> np.ndarray:
        return self.outputs[:, L.O_LAMCYL]

    @property
    def speed_rpm(self) -> np.ndarray:
        return self.outputs[:, L.O_OMEGA] * 30.0 / np.pi


def run_closed_loop(params: EngineParams, profile, controller, control_dt_s: float = 0.01,
                    duration_s: float | None = None, sim: EngineSim | None = None,
                    initial: dict | None = None, spark_advance_deg: float | None = None,
                    on_step=None, faults=None) -> ClosedLoopResult:
    """Run plant + profile + controller for ``duration_s`` (default: the profile's duration).

    ``controller.step(sensors, dt_s) -> fuel [kg/s]``; ``profile.command(k, time_s, sensors, outputs)`` with
    ``outputs`` a ``PlantOutputs``; ``on_step(k, sensors, outputs_row, fuel_kg_s)`` (raw row) is called each step
    (e.g. progress bars or a live swap).

    ``faults`` (``engine_plant_node.core.faults.FaultSchedule`` or alike, default none): each step it is advanced
    to the step's time, transforms the sensors before the wire (as the plant node would publish them) and gives
    the actuator faults (injector clog, air leak) for the kernel's fault inputs. None = the plain path.
    """
    dur = profile.duration_s if duration_s is None else duration_s
    if sim is None:
        sim = EngineSim(params, **(initial or {}))
    n_phys = sim.steps_for(control_dt_s)
    k_steps = int(round(dur / control_dt_s))
    outs = np.full((k_steps + 1, L.N_OUTPUT), np.nan)
    thr = np.full(k_steps + 1, np.nan)
    load = np.full(k_steps + 1, np.nan)
    fuel = np.full(k_steps + 1, np.nan)
    o = sim.outputs
    for k in range(k_steps + 1):
        outs[k] = o
        if faults is None:
            sensors = through_wire(sensors_from_outputs(o, params))
        else:
            faults.update(float(o[L.O_TIME]))
            sensors = through_wire(faults.apply_sensors(sensors_from_outputs(o, params), control_dt_s))
        if k == k_steps:
            break
        cmd = profile.command(k, float(o[L.O_TIME]), sensors, plant_outputs(o))
        f = g_s_to_kg_s(kg_s_to_g_s(float(controller.step(sensors, control_dt_s))))
        if on_step is not None:
            on_step(k, sensors, o, f)
        thr[k], load[k], fuel[k] = cmd.throttle_deg, cmd.load_torque_nm, f
        if faults is None:
            o = sim.advance_inputs(engine_inputs(cmd, f, spark_advance_deg), n_phys)
        else:
            u = engine_inputs(cmd, f, spark_advance_deg).to_vector()
            u[L.U_INJ_CLOG], u[L.U_AIR_LEAK] = faults.actuators()
            o = sim.advance_vector(u, n_phys)
    return ClosedLoopResult(time_s=outs[:, L.O_TIME].copy(), outputs=outs, throttle_deg=thr,
                            load_torque_nm=load, fuel_kg_s=fuel, lambda_sensor=outs[:, L.O_LAMSENS].copy())
