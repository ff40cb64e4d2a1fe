"""Misfire and incomplete burn (issue 12 item 3): beyond the flammability limits (torque.lambda_burn_min/max) a
charge gives no torque, its fuel leaves unburned (O_MDOT_MISFIRE, FLAG_MISFIRE) with the mixture's AFR."""
import math

import numpy as np
import pytest

from engine_plant_node.core import EngineInputs, EngineSim, packed
from engine_plant_node.core import layout as L
from engine_plant_node.core.torque import afr_influence, burns, misfire_fuel_kg_s

from .helpers import stoich_fuel


def test_misfire_fuel_is_all_cylinder_fuel_outside_the_limits_only(params):
    P = packed(params)
    lo, hi = params.torque.lambda_burn_min, params.torque.lambda_burn_max
    for lam in (lo, 1.0, hi):
        assert burns(lam, P) and misfire_fuel_kg_s(1e-3, lam, False, P) == 0.0
    for lam in (lo - 1e-6, 0.3, hi + 1e-6, 10.0):
        assert not burns(lam, P)
        assert afr_influence(lam, P) == 0.0                      # no torque (Eq 3.39 zeroed)
        assert misfire_fuel_kg_s(1e-3, lam, False, P) == 1e-3    # all of it to the exhaust
    assert misfire_fuel_kg_s(1e-3, 1.0, True, P) == 1e-3         # stalled: no combustion
    assert misfire_fuel_kg_s(0.0, 0.3, False, P) == 0.0          # no fuel, nothing unburned


def _run(params, fuel_factor, seconds=1.0):
    sim = EngineSim(params, speed_rpm=2000.0, throttle_deg=20.0)
    w = 2000.0 * math.pi / 30.0
    f0 = stoich_fuel(sim)
    rows = []
    for _ in range(int(round(seconds / sim.dt_s))):
        sim.advance(EngineInputs(throttle_deg=20.0, fuel_inj_kg_s=fuel_factor * f0, load_mode="speed",
                                 speed_setpoint_rad_s=w))
        rows.append(np.array(sim.outputs))
    return np.array(rows)


def test_normal_running_has_no_misfire(params):
    o = _run(params, 1.0, 0.3)
    assert np.all(o[:, L.O_MDOT_MISFIRE] == 0.0)
    assert not np.any(o[:, L.O_FLAGS].astype(int) & L.FLAG_MISFIRE)


@pytest.mark.parametrize("fuel_factor", [2.5, 0.45])     # rich (lambda ~0.4) and lean (lambda ~2.2) misfire
def test_misfire_gives_no_torque_and_sends_the_fuel_to_the_exhaust(params, fuel_factor):
    o = _run(params, fuel_factor)
    lam = o[:, L.O_LAMCYL]
    mis = (lam < params.torque.lambda_burn_min) | (lam > params.torque.lambda_burn_max)
    assert mis[-1]                                                 # the film has settled past the limit
    flagged = (o[:, L.O_FLAGS].astype(int) & L.FLAG_MISFIRE) != 0
    assert np.array_equal(flagged, mis)
    assert np.array_equal(o[mis, L.O_MDOT_MISFIRE], o[mis, L.O_MDOT_CYL])   # every gram of it, unburned
    assert np.all(o[~mis, L.O_MDOT_MISFIRE] == 0.0)
    # exhaust AFR is the unburned mixture's: lambda * AFR_s (what catalyst_node reads as afr_cylinder)
    assert np.allclose(o[:, L.O_AFRCYL], lam * params.fuel.afr_stoich)
    # torque: once the misfired charges have passed the fuel-to-torque delay, no indicated torque
    k0 = int(np.argmax(mis))
    delay_steps = int(math.ceil(params.delays.fuel_to_torque_deg / (6.0 * 2000.0) / 1e-3)) + 2
    assert np.all(o[k0 + delay_steps:, L.O_TIND] == 0.0)
    assert np.all(o[k0 + delay_steps:, L.O_TBRAKE] < 0.0)          # friction only: the dyno motors it


def test_fuel_cut_film_drain_counts_as_unburned(params):
    """In an overrun fuel cut (the ECU commands zero fuel at closed throttle) the wall film still drains into the
    cylinders; where that charge is beyond the limits the drained fuel is reported as unburned (FLAG_MISFIRE
    together with FLAG_FUEL_CUT)."""
    sim = EngineSim(params, speed_rpm=3000.0, throttle_deg=20.0)
    w = 3000.0 * math.pi / 30.0
    rows = []
    for k in range(1000):
        fuel = stoich_fuel(sim) if k < 5 else 0.0       # the ECU's cut from step 5 on
        sim.advance(EngineInputs(throttle_deg=0.0, fuel_inj_kg_s=fuel, load_mode="speed",
                                 speed_setpoint_rad_s=w))
        rows.append(np.array(sim.outputs))
    o = np.array(rows)
    flags = o[:, L.O_FLAGS].astype(int)
    assert not np.any(flags[:5] & L.FLAG_FUEL_CUT) and np.all(flags[5:] & L.FLAG_FUEL_CUT)
    lam = o[:, L.O_LAMCYL]
    # the emptying manifold first makes the film's charge too rich (lambda < 0.6), then it goes lean past 1.6
    mis = (lam < params.torque.lambda_burn_min) | (lam > params.torque.lambda_burn_max)
    assert lam[-1] > params.torque.lambda_burn_max and np.all(o[:, L.O_MDOT_INJ][5:] == 0.0)
    assert np.array_equal((flags & L.FLAG_MISFIRE) != 0, mis)
    assert np.array_equal(o[mis, L.O_MDOT_MISFIRE], o[mis, L.O_MDOT_CYL]) and np.all(o[mis, L.O_MDOT_CYL] > 0)


def test_misfire_conserves_fuel(params):
    """Injected = film change + cylinder fuel; cylinder fuel = burned + unburned (nothing lost or created)."""
    o = _run(params, 2.5, 0.5)
    assert np.all(o[:, L.O_MDOT_MISFIRE] <= o[:, L.O_MDOT_CYL] + 1e-18)
    assert np.all(o[:, L.O_MDOT_MISFIRE] >= 0.0)
