"""API shape: pure step, vectorised batch, input validation, YAML validation, calibration reproducibility."""
import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from engine_plant_node.core import (EngineBatch, EngineInputs, EngineSim, initial_state, params_from_dict, step)
from engine_plant_node.core import layout as L


def test_step_is_pure_and_matches_sim(params):
    """step() leaves its input state untouched, and 50 pure steps equal 50 EngineSim steps bit for bit."""
    s0 = initial_state(params, speed_rpm=1500.0, throttle_deg=15.0)
    x_before = s0.x.copy()
    inp = EngineInputs(throttle_deg=25.0, fuel_inj_kg_s=1.2e-3, load_torque_nm=40.0)
    s = s0
    for _ in range(50):
        s, out = step(s, inp, params.dt_s, params)
    assert np.array_equal(s0.x, x_before)
    sim = EngineSim(params, state=s0)
    for _ in range(50):
        o2 = sim.advance(inp)
    assert np.array_equal(sim.x, s.x)
    assert out == o2


def test_batch_equals_single_runs(params):
    """N = 16 engines with different throttles, loads and modes in one batch give the same numbers as 16 single
    runs (required: 1e-9 relative; achieved: identical)."""
    rng = np.random.default_rng(1)
    n = 16
    starts = [initial_state(params, speed_rpm=float(rng.uniform(900, 4000)), throttle_deg=float(rng.uniform(5, 60)))
              for _ in range(n)]
    inputs = [EngineInputs(throttle_deg=float(rng.uniform(0, 90)), fuel_inj_kg_s=float(rng.uniform(0, 6e-3)),
                           load_mode=["torque", "speed", "vehicle"][i % 3], load_torque_nm=float(rng.uniform(0, 150)),
                           speed_setpoint_rad_s=float(rng.uniform(100, 400)),
                           extra_inertia_kg_m2=float(rng.uniform(0, 5)), clutch_closed=bool(i % 2))
              for i in range(n)]
    batch = EngineBatch(params, starts)
    U = np.stack([u.to_vector() for u in inputs])
    for _ in range(30):
        O = batch.advance(U, 10).copy()
    for i in range(n):
        sim = EngineSim(params, state=starts[i])
        for _ in range(30):
            sim.advance(inputs[i], 0.01)
        np.testing.assert_allclose(sim.x, batch.X[i], rtol=1e-9, atol=0)
        np.testing.assert_allclose(sim.outputs, O[i], rtol=1e-9, atol=0)


@pytest.mark.parametrize("field", ["throttle_deg", "fuel_inj_kg_s", "load_torque_nm", "speed_setpoint_rad_s",
                                   "extra_inertia_kg_m2", "spark_advance_deg"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_raises_naming_it(field, bad):
    kw = dict(throttle_deg=10.0, fuel_inj_kg_s=1e-3)
    kw[field] = bad
    with pytest.raises(ValueError, match=field):
        EngineInputs(**kw)


def test_batch_rejects_non_finite_column(params):
    batch = EngineBatch(params, [initial_state(params)])
    U = EngineInputs(throttle_deg=10.0, fuel_inj_kg_s=1e-3).to_vector()[None, :]
    U[0, L.U_LOAD] = math.nan
    with pytest.raises(ValueError, match="load_torque_nm"):
        batch.advance(U)


finite = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12)


@settings(max_examples=150, deadline=None)
@given(thr=finite, fuel=finite, mode=st.sampled_from([0.0, 1.0, 2.0, 3.0, -1.0, 0.5, 1e12]), load=finite,
       wsp=finite, jx=finite, clutch=st.sampled_from([0.0, 1.0, 7.0]), spark=finite,
       mbt=st.sampled_from([0.0, 1.0]), start=st.sampled_from([0.0, 850.0, 6400.0]))
def test_any_finite_input_keeps_outputs_finite_and_bounded(params, thr, fuel, mode, load, wsp, jx, clutch, spark,
                                                           mbt, start):
    """For any finite inputs, in or out of range: outputs finite, speed in [0, mechanical max], manifold pressure in
    [1 kPa, ambient], flows and film non-negative, sensor inside its 0.8-1.3 range."""
    sim = EngineSim(params, speed_rpm=start, throttle_deg=10.0)
    u = np.array([thr, fuel, mode, load, wsp, jx, clutch, spark, mbt, 0.0, 0.0])   # no injector clog, no air leak
    o = sim.advance_vector(u, 200)
    assert np.isfinite(o).all()
    assert 0.0 <= o[L.O_OMEGA] <= params.crankshaft.speed_max_rpm * math.pi / 30.0 + 1e-9
    assert 1e3 <= o[L.O_PMAN] <= params.ambient.p_amb_pa
    assert o[L.O_MDOT_TH] >= 0.0 and o[L.O_MDOT_PORT] >= 0.0 and o[L.O_FILM] >= 0.0 and o[L.O_MDOT_INJ] >= 0.0
    assert params.sensor.lambda_min <= o[L.O_LAMSENS] <= params.sensor.lambda_max
    assert 0.1 <= o[L.O_LAMCYL] <= 10.0


def _yaml_doc():
    from importlib import resources
    return yaml.safe_load(resources.files("engine_plant_node").joinpath("config/4g64.yaml").read_text())


@pytest.mark.parametrize("section,key,value", [
    ("fuel", "tau_film_s", -0.3), ("crankshaft", "i_eff_kg_m2", 0.0), ("throttle", "cd", 1.5),
    ("manifold", "n_cyl", 2.5), ("delays", "fuel_to_torque_deg", float("nan")), ("sensor", "lambda_max", "high"),
])
def test_invalid_yaml_value_names_the_field(section, key, value):
    doc = _yaml_doc()
    doc[section][key]["value"] = value
    with pytest.raises(ValueError, match=f"{section}.{key}"):
        params_from_dict(doc)


def test_missing_yaml_field_is_named():
    doc = _yaml_doc()
    del doc["torque"]["fp"]
    with pytest.raises(ValueError, match="torque.fp"):
        params_from_dict(doc)


def test_params_are_frozen(params):
    with pytest.raises(Exception):
        params.fuel.tau_film_s = 1.0


def test_calibration_reproduces_yaml(params):
    """`python -m engine_plant_node.calibrate` recomputes the calibrated YAML entries (to their stored digits)."""
    from engine_plant_node.calibrate import calibrate
    c = calibrate(params)
    assert c.throttle.shaft_m == pytest.approx(params.throttle.shaft_m, abs=5e-7)
    assert c.throttle.bypass_flow_kg_s == pytest.approx(params.throttle.bypass_flow_kg_s, rel=1e-3)
    assert c.manifold.ve_peak_factor == pytest.approx(params.manifold.ve_peak_factor, abs=1e-4)
    assert c.manifold.ve_peak_speed_rpm == pytest.approx(params.manifold.ve_peak_speed_rpm, abs=0.5)
    assert c.manifold.ve_curv_low_per_krpm2 == pytest.approx(params.manifold.ve_curv_low_per_krpm2, abs=1e-4)
    assert c.throttle.tc_knots_deg == params.throttle.tc_knots_deg
    assert c.throttle.tc_values == pytest.approx(params.throttle.tc_values, abs=2e-6)


def test_settled_start_outputs_are_consistent(params):
    """Before the first step the outputs describe the settled start: lambda 1 means AFR = AFR_s (not 0), and the
    fuel flows are the stoichiometric ones for the port air."""
    sim = EngineSim(params, speed_rpm=1500.0, throttle_deg=20.0)
    o = sim.outputs
    assert o[L.O_AFRCYL] == pytest.approx(params.fuel.afr_stoich)
    assert o[L.O_MDOT_CYL] == pytest.approx(o[L.O_MDOT_PORT] / params.fuel.afr_stoich)
