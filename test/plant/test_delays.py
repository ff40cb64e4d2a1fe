"""Transport delays (Eqs 3.47-3.49): a fuel step reaches torque and the lambda sensor after crank-angle delays."""
import math

import numpy as np
import pytest

from engine_plant_node.core import EngineInputs, EngineSim

from .helpers import stoich_fuel


def _fuel_step_trace(params, speed_rpm, n_ms=200):
    sim = EngineSim(params, speed_rpm=speed_rpm, throttle_deg=20.0)
    w = speed_rpm * math.pi / 30.0
    mk = lambda f: EngineInputs(throttle_deg=20.0, fuel_inj_kg_s=f, load_mode="speed", speed_setpoint_rad_s=w)
    f0 = stoich_fuel(sim)
    for _ in range(200):
        o = sim.advance(mk(f0), 0.01)
    tq0, lam0 = o.torque_brake_nm, o.lambda_sensor
    tq, lam = [], []
    for _ in range(n_ms):
        o = sim.advance(mk(1.1 * f0))           # 1 ms steps; the step acts from t = 0
        tq.append(o.torque_brake_nm)
        lam.append(o.lambda_sensor)
    return sim.dt_s, tq0, lam0, np.array(tq), np.array(lam)


@pytest.mark.parametrize("speed_rpm", [1500.0, 4000.0])
def test_fuel_step_moves_torque_after_fuel_to_torque_delay(params, speed_rpm):
    """Torque stays put for 277 deg of crank (Eq 3.48: 277/(6 N) s) and moves right after it."""
    dt, tq0, _, tq, _ = _fuel_step_trace(params, speed_rpm)
    delay_s = params.delays.fuel_to_torque_deg / (6.0 * speed_rpm)
    t = (np.arange(len(tq)) + 1) * dt
    before = t < delay_s - dt
    after = t > delay_s + 2 * dt
    assert np.allclose(tq[before], tq0, rtol=0, atol=1e-9)
    assert np.all(tq[after][:5] > tq0 + 0.5)     # 10 % rich raises I_a/f by ~2 %: > 0.5 N m at this load


@pytest.mark.parametrize("speed_rpm", [1500.0, 4000.0])
def test_fuel_step_moves_sensor_after_eq_3_49_delay(params, speed_rpm):
    """The sensor reading is unchanged until (intake + combustion + exhaust) crank degrees have passed, then
    falls towards 1/1.1 with the sensor time constant."""
    dt, _, lam0, _, lam = _fuel_step_trace(params, speed_rpm, n_ms=1000)
    d = params.delays
    delay_s = d.lambda_total_deg / (6.0 * speed_rpm)
    t = (np.arange(len(lam)) + 1) * dt
    assert np.allclose(lam[t < delay_s - dt], lam0, atol=1e-12)
    assert lam[np.searchsorted(t, delay_s + 3 * dt)] < lam0 - 1e-4
    # closed form: in-cylinder lambda 1/(1 + 0.1 (1 - kappa exp(-t/tau_f))) (film, Eqs 3.22-3.23), delayed by
    # delay_s and passed through the first-order sensor lag; integrated here independently at 0.1 ms
    kap, tau_f, tau_s = params.fuel.kappa_film, params.fuel.tau_film_s, d.sensor_tau_s
    h = 1e-4
    tt = np.arange(0.0, t[-1] + h, h)
    lam_cyl = np.where(tt >= delay_s, 1.0 / (1.0 + 0.1 * (1.0 - kap * np.exp(-np.maximum(tt - delay_s, 0) / tau_f))),
                       1.0)
    y = np.empty_like(tt)
    y[0] = 1.0
    for i in range(1, len(tt)):
        y[i] = y[i - 1] + h / tau_s * (lam_cyl[i - 1] - y[i - 1])
    expected = np.interp(t, tt, y) * lam0
    step_size = lam0 * (1.0 - 1.0 / 1.1)
    assert np.max(np.abs(lam - expected)) < 0.02 * step_size
