"""Mass balances of the manifold and the fuel film."""
import math

import numpy as np
import pytest

from engine_plant_node.core import EngineInputs, EngineSim
from engine_plant_node.core import layout as L

from .helpers import stoich_fuel


def test_manifold_air_mass_balance(params):
    """Throttle step 10 -> 40 -> 15 deg under 60 N m: integral(throttle flow - port flow) dt equals the change of
    manifold air mass p V / (R T) within 0.1 %."""
    sim = EngineSim(params, speed_rpm=1500.0, throttle_deg=10.0)
    x0 = sim.x.copy()
    for thr, n in ((10.0, 50), (40.0, 150), (15.0, 200)):
        for _ in range(n):
            sim.advance(EngineInputs(throttle_deg=thr, fuel_inj_kg_s=stoich_fuel(sim), load_torque_nm=60.0), 0.01)
    x = sim.x
    vrt = params.manifold.v_man_m3 / (params.ambient.r_air_j_kg_k * params.manifold.t_man_k)
    dm = (x[L.S_PMAN] - x0[L.S_PMAN]) * vrt
    net = (x[L.S_INT_TH] - x0[L.S_INT_TH]) - (x[L.S_INT_PORT] - x0[L.S_INT_PORT])
    assert abs(dm) > 1e-4  # the manifold really filled (40 deg, then 15 deg ends higher than 10 deg)
    assert net == pytest.approx(dm, rel=1e-3)


def test_fuel_film_step_response(params):
    """Injected-fuel step at constant speed and air: cylinder fuel jumps by (1 - kappa) of the step at once and
    approaches the step with time constant tau; in steady state cylinder fuel equals injected fuel."""
    kappa, tau = params.fuel.kappa_film, params.fuel.tau_film_s
    sim = EngineSim(params, speed_rpm=2000.0, throttle_deg=20.0)
    w = 2000.0 * math.pi / 30.0
    f0 = stoich_fuel(sim)
    def inp(f):
        return EngineInputs(throttle_deg=20.0, fuel_inj_kg_s=f, load_mode="speed", speed_setpoint_rad_s=w)
    for _ in range(300):
        o = sim.advance(inp(f0), 0.01)
    assert o.mdot_fuel_cyl_kg_s == pytest.approx(f0, rel=1e-6)   # steady: cylinder fuel = injected fuel
    df = 0.2 * f0
    t, cyl = [], []
    for k in range(1500):                                        # 1 ms resolution
        o = sim.advance(inp(f0 + df))
        t.append((k + 1) * sim.dt_s)
        cyl.append(o.mdot_fuel_cyl_kg_s)
    t, cyl = np.array(t), np.array(cyl)
    expected = f0 + df * (1.0 - kappa * np.exp(-t / tau))       # closed form of Eqs 3.22-3.23
    assert (cyl[0] - f0) / df == pytest.approx(1.0 - kappa, abs=0.01)
    assert np.max(np.abs(cyl - expected)) / df < 0.01
    assert cyl[-1] == pytest.approx(f0 + df, rel=1e-3)


def test_fuel_mass_conserved(params):
    """Injected fuel = cylinder fuel + film growth, to rounding, over a throttle transient."""
    sim = EngineSim(params, speed_rpm=1500.0, throttle_deg=10.0)
    x0 = sim.x.copy()
    for thr in (10.0, 50.0, 12.0):
        for _ in range(100):
            sim.advance(EngineInputs(throttle_deg=thr, fuel_inj_kg_s=stoich_fuel(sim) * 1.1, load_torque_nm=40.0),
                        0.01)
    x = sim.x
    inj = x[L.S_INT_INJ] - x0[L.S_INT_INJ]
    cyl = x[L.S_INT_CYL] - x0[L.S_INT_CYL]
    film = x[L.S_FILM] - x0[L.S_FILM]
    assert inj == pytest.approx(cyl + film, rel=1e-9)
