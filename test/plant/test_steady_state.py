"""Steady operating points of the calibrated 4G64 against the thesis's figures."""
import math

import numpy as np

from engine_plant_node.core import EngineInputs, EngineSim

from .helpers import run_speed_mode, stoich_fuel

SPEEDS = [1000, 1500, 2000, 2500, 3000, 3500, 4000, 4500, 5000, 5500]


def test_full_load_torque_curve_peaks_near_2500(params):
    """WOT, constant-speed dyno, stoichiometric fuel, MBT: peak brake torque 195-215 N m at 2000-3000 rpm
    (thesis: 204.9 N m simulated at 2500 rpm, 210 N m test bed, maker 201 N m at 2500)."""
    torques = []
    for n in SPEEDS:
        _, o = run_speed_mode(params, n, 90.0, seconds=2.0)
        assert abs(o.lambda_cyl - 1.0) < 1e-3
        torques.append(o.torque_brake_nm)
    i = int(np.argmax(torques))
    assert 195.0 <= torques[i] <= 215.0, torques
    assert 2000 <= SPEEDS[i] <= 3000, (SPEEDS[i], torques)
    # the curve falls off on both sides of the peak (a real peak, not the lowest speed)
    assert torques[0] < torques[i] - 10.0 and torques[-1] < torques[i] - 10.0


def test_full_load_manifold_pressure(params):
    """WOT manifold pressure >= 90 kPa at every speed and never above ambient."""
    for n in (1000, 3000, 5500):
        sim, o = run_speed_mode(params, n, 90.0, seconds=1.0)
        assert 90e3 <= o.p_man_pa <= params.ambient.p_amb_pa


def test_idle_settles_at_850_rpm(params):
    """Throttle 8.58 deg, no load, stoichiometric fuel: speed settles at 850 +- 50 rpm (6.5.1), MAP 20-45 kPa,
    starting well above idle (1500 rpm) so the settling is the model's, not the initial condition's."""
    sim = EngineSim(params, speed_rpm=1500.0, throttle_deg=8.58)
    p_max = 0.0
    for _ in range(1500):
        o = sim.advance(EngineInputs(throttle_deg=8.58, fuel_inj_kg_s=stoich_fuel(sim)), 0.01)
        p_max = max(p_max, o.p_man_pa)
    assert abs(o.speed_rpm - 850.0) <= 50.0
    assert 20e3 <= o.p_man_pa <= 45e3
    assert p_max <= params.ambient.p_amb_pa
    # settled: the last second moves less than 2 rpm
    speeds = []
    for _ in range(100):
        speeds.append(sim.advance(EngineInputs(throttle_deg=8.58, fuel_inj_kg_s=stoich_fuel(sim)), 0.01).speed_rpm)
    assert max(speeds) - min(speeds) < 2.0


def test_power_gap_is_reported_not_hidden(params):
    """Power at 5000 rpm stays below the maker's 99 kW (the appendix-F polynomials with eta_vol <= 1 cannot
    reach it); the fidelity report states the gap. Success: power is positive and between 50 and 99 kW."""
    _, o = run_speed_mode(params, 5000, 90.0, seconds=1.0)
    p_kw = o.torque_brake_nm * 5000 * math.pi / 30e3
    assert 50.0 < p_kw < 99.0


def test_settled_start_at_an_operating_point_stays_there(params):
    """steady_speed_rpm(50 deg, 130 N m) is a real equilibrium: started there with stoichiometric fuel under
    130 N m, the engine moves less than 20 rpm in 3 s (the start of the 5.3.3 step test)."""
    from engine_plant_node.core import packed
    from engine_plant_node.core.steady_torque import steady_brake_torque_nm, steady_speed_rpm
    P = packed(params)
    n0 = steady_speed_rpm(P, 50.0, 130.0)
    assert abs(steady_brake_torque_nm(P, n0, 50.0) - 130.0) < 0.01
    sim = EngineSim(params, speed_rpm=n0, throttle_deg=50.0)
    for _ in range(300):
        o = sim.advance(EngineInputs(throttle_deg=50.0, fuel_inj_kg_s=stoich_fuel(sim), load_torque_nm=130.0), 0.01)
    assert abs(o.speed_rpm - n0) < 20.0
