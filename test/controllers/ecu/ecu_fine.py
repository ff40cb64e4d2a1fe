"""The lab harness's closed loop (afr_bench.lab.harness.run_closed_loop) recorded at every *physics* step.

The harness keeps one output row per control step (the last physics step of it); the in-cylinder lambda varies
inside a 10 ms step, so the true peak |mu| needs every physics step. Same schedule, same wire conversions, the
same held inputs over the control step (the plant's film and sensor lag are exact for held inputs, so ten
one-step calls equal one ten-step call).
"""
from __future__ import annotations

import numpy as np

from afr_bench.lab.harness import engine_inputs, plant_outputs, through_wire
from afr_hil_common.units import g_s_to_kg_s, kg_s_to_g_s
from engine_plant_node.core import EngineSim, load_engine_params, sensors_from_outputs
from engine_plant_node.core import layout as L


def run_fine(controller, profile, duration_s: float, initial: dict, control_dt_s: float = 0.01, fuel_scale=1.0):
    """Returns (time_s, lambda_cyl, row_k, port air [kg/s], cylinder fuel [kg/s]) per physics step; ``row_k`` is
    the control step it belongs to; ``fuel_scale`` multiplies the command between controller and plant (an
    injector error)."""
    params = load_engine_params()
    sim = EngineSim(params, **initial)
    n_phys = sim.steps_for(control_dt_s)
    k_steps = int(round(duration_s / control_dt_s))
    t, lam, ks, air, fcyl = [], [], [], [], []
    o = sim.outputs
    for k in range(k_steps):
        sensors = through_wire(sensors_from_outputs(o, params))
        cmd = profile.command(k, float(o[L.O_TIME]), sensors, plant_outputs(o))
        f = g_s_to_kg_s(kg_s_to_g_s(float(controller.step(sensors, control_dt_s))))
        inp = engine_inputs(cmd, f * fuel_scale)
        for _ in range(n_phys):
            o = sim.advance_inputs(inp, 1)
            t.append(float(o[L.O_TIME])); lam.append(float(o[L.O_LAMCYL])); ks.append(k)
            air.append(float(o[L.O_MDOT_PORT])); fcyl.append(float(o[L.O_MDOT_CYL]))
    return np.array(t), np.array(lam), np.array(ks), np.array(air), np.array(fcyl)
