"""The ecu controller's parts without the plant: observer, film inverse, delay-compensated trim, long-term trims,
coast/resume, faults and parameters. Each test states the closed form or hand computation it checks."""
from __future__ import annotations

import dataclasses
import json
import math

import pytest

from ctrl_helpers import FakeSensors, with_

from afr_controller_node.core.ecu import EcuCalibration, EcuController, EcuParams, load_ecu_params
from afr_controller_node.core.ecu.air import ManifoldObserver
from afr_controller_node.core.ecu.film import FilmInverse
from afr_controller_node.core.feedforward import FeedforwardParams

DT = 0.01
FF = FeedforwardParams()
LAM_D = FF.desired_afr / FF.afr_stoich
RPM = 2000.0
OMEGA = RPM * math.pi / 30.0
T_K = 300.0


def flat_cal(ve=0.8, x=0.0, tau=0.3, **kw) -> EcuCalibration:
    """A calibration with constant maps (a(p) = K p exactly linear)."""
    return EcuCalibration(ve_map=((ve, ve), (ve, ve)), film_fraction_map=((x, x), (x, x)),
                          film_tau_map_s=((tau, tau), (tau, tau)), **kw)


def speed_density(cal: EcuCalibration, p_pa: float, ve=0.8) -> float:
    return ve * cal.displacement_m3 / (4 * math.pi * cal.gas_constant_j_kg_k * T_K) * p_pa * OMEGA


def sensors(p_pa: float, maf: float, lam: float = LAM_D, t: float = 0.0) -> FakeSensors:
    return FakeSensors(omega_rad_s=OMEGA, p_man_pa=p_pa, t_man_k=T_K, maf_kg_s=maf, lambda_sensor=lam, time_s=t)


# ---- observer (Eqs 3.13-3.14) ----
def test_observer_in_steady_state_predicts_the_speed_density_air_and_no_pressure_change():
    cal = flat_cal()
    obs = ManifoldObserver(cal, 1.0, p_amb_pa=1.0e5)
    p = 5.0e4
    a = speed_density(cal, p)                       # Eq 3.14 by hand
    obs.correct(p)
    a_pred, a_now = obs.predict(RPM, OMEGA, T_K, a, 0.0, DT, DT)   # MAF = port air: dp/dt = 0
    assert a_now == pytest.approx(a, rel=1e-12)
    assert a_pred == pytest.approx(a, rel=1e-9)
    assert obs.p_pred_pa == pytest.approx(p, rel=1e-9)


def test_observer_after_a_maf_step_follows_the_closed_form_of_the_manifold_equation():
    cal = flat_cal()
    obs = ManifoldObserver(cal, 1.0, p_amb_pa=0.0)    # MAF held over the prediction
    p0 = 4.0e4
    k = speed_density(cal, 1.0)                      # a = k p [kg/(s Pa)]
    maf = 1.5 * k * p0                               # MAF steps 50 % above the port air
    # dp/dt = RT/V (maf - k p): p_ss = maf / k, tau = V / (R T k)
    p_ss = maf / k
    tau = cal.manifold_volume_m3 / (cal.gas_constant_j_kg_k * T_K * k)
    mean_p = p_ss + (p0 - p_ss) * tau / DT * (1 - math.exp(-DT / tau))
    obs.correct(p0)
    a_pred, _ = obs.predict(RPM, OMEGA, T_K, maf, 0.0, DT, DT)
    assert a_pred == pytest.approx(k * mean_p, rel=1e-9)
    assert obs.p_pred_pa == pytest.approx(p_ss + (p0 - p_ss) * math.exp(-DT / tau), rel=1e-9)
    assert k * p0 < a_pred < maf                     # the air rises towards the MAF within the step


# ---- film inverse (Eqs 3.22-3.23) ----
def test_film_inverse_cancels_the_true_film_exactly_over_a_tip_in():
    """Maps X(p), tau(p) that vary with load; the test simulates the true X-tau film with the same values (exact
    ZOH step, as the plant's fuel_film.film_step) fed with the controller's commands: the cylinder receives the
    fuel the controller wanted (air estimate x (1 + trim) / (lambda_d AFR_s)) to rounding, step by step."""
    cal = dataclasses.replace(flat_cal(), film_fraction_map=((0.3, 0.7), (0.3, 0.7)),
                              film_tau_map_s=((0.15, 0.5), (0.15, 0.5)))
    c = EcuController(EcuParams(), cal, FF)
    film = None
    ps = [3.0e4] * 20 + [3.0e4 + 2.0e3 * i for i in range(1, 31)] + [9.0e4] * 50    # a 0.3 s tip-in ramp
    for i, p in enumerate(ps):
        u = c.step(sensors(p, speed_density(cal, p, cal.ve(RPM, p))), DT)
        x, tau = cal.film_fraction(RPM, p), cal.film_tau_s(RPM, p)
        a = math.exp(-DT / tau)
        if film is None:
            film = x * tau * u                       # the steady film the controller assumes at start
        new = film * a + x * u * tau * (1 - a)
        f_cyl = u - (new - film) / DT
        film = new
        wanted = c.info.air_estimate_kg_s * (1 + c.info.correction) / (LAM_D * cal.afr_stoich)
        assert f_cyl == pytest.approx(wanted, rel=1e-10), f"step {i}"
    assert c.film.m_kg == pytest.approx(film, rel=1e-10)


def test_zero_injection_bound_is_the_film_evaporation():
    f = FilmInverse()
    f.set_point(0.6, 0.3, DT)
    f.init_steady(2e-3)
    a = math.exp(-DT / 0.3)
    assert f.zero_injection_fuel_kg_s() == pytest.approx(0.6 * 0.3 * 2e-3 * (1 - a) / DT, rel=1e-12)
    assert f.command(0.1e-3) < 0.0                  # less than the evaporation: would need a negative injector


# ---- delay-compensated short-term trim ----
class DelayedPlant:
    """True lambda = air_scale x ECU air / (cylinder fuel x AFR_s) (no film), seen by the sensor through the
    Eq 3.49 dead time at RPM (in whole control steps here: 720 deg / (6 x 2000 rpm) = 60 ms = 6 steps) and a
    0.1 s first-order lag (exact ZOH)."""

    def __init__(self, air_kg_s: float, air_scale: float, fuel_scale: float = 1.0):
        self.air = air_kg_s * air_scale
        self.fuel_scale = fuel_scale
        self.hist = [LAM_D] * 6
        self.lag = LAM_D
        self.a = math.exp(-DT / 0.1)

    def advance(self, u: float) -> float:
        lam = self.air / (u * self.fuel_scale * FF.afr_stoich)
        self.hist.append(lam)
        self.lag = self.lag * self.a + self.hist.pop(0) * (1 - self.a)
        return min(max(self.lag, 0.8), 1.3)


def run_toy(c, plant, p, steps, lam0=LAM_D):
    lam_s, trims, lam_true = lam0, [], []
    a = speed_density(c.cal, p, c.cal.ve(RPM, p))
    for k in range(steps):
        u = c.step(sensors(p, a, lam_s, k * DT), DT)
        lam_s = plant.advance(u)
        trims.append(c.info.correction)
        lam_true.append(plant.hist[-1])
    return trims, lam_true


def test_trim_converges_to_a_known_air_error_without_overshoot():
    cal = flat_cal(sensor_tau_s=0.1, sensor_transport_deg=720.0)
    c = EcuController(EcuParams(lt_tau_s=1e4), cal, FF)          # long-term learning ~off: the fast loop alone
    p = 6.0e4
    plant = DelayedPlant(speed_density(cal, p), air_scale=1.10)  # the engine breathes 10 % more than the map
    trims, lam = run_toy(c, plant, p, 300)
    assert trims[-1] == pytest.approx(0.10, abs=1e-4)            # trim = the air error
    assert abs(lam[-1] / LAM_D - 1) < 1e-4                       # lambda back on target
    assert max(trims) < 0.10 + 1e-4                              # no delay in the loop: no overshoot
    # 1 mean delay (60 ms + 0.1 s) after the sensor starts seeing the error the trim has passed ~1/3 of it
    assert trims[int(0.06 / DT) + 16] > 0.03


def test_injector_error_is_learned_as_its_inverse():
    cal = flat_cal()
    c = EcuController(EcuParams(), cal, FF)
    p = 6.0e4
    plant = DelayedPlant(speed_density(cal, p), air_scale=1.0, fuel_scale=1.10)   # injectors 10 % rich
    trims, lam = run_toy(c, plant, p, 400)
    assert trims[-1] == pytest.approx(1 / 1.10 - 1, abs=1e-4)
    assert abs(lam[-1] / LAM_D - 1) < 1e-4


# ---- long-term trims: learning, persistence ----
def test_long_term_trims_learn_the_error_and_survive_a_save_load_round_trip(tmp_path):
    cal = flat_cal()
    par = EcuParams(lt_tau_s=0.5)
    c = EcuController(par, cal, FF)
    p = 6.0e4
    run_toy(c, DelayedPlant(speed_density(cal, p), air_scale=1.08), p, 800)
    c_lt = c.lt.value(RPM, p)
    assert c_lt == pytest.approx(0.08, abs=1e-3) and abs(c.c_st) < 1e-3   # the cell holds it, short-term ~0
    path = c.save_trims(tmp_path / "trims.json")
    fresh = EcuController(dataclasses.replace(par, trims_path=str(path)), cal, FF)   # loads at construction
    assert fresh.lt.cells == c.lt.cells
    fresh.step(sensors(p, speed_density(cal, p)), DT)
    assert fresh.info.correction == pytest.approx(c_lt, abs=1e-12)        # the first command already trimmed
    c.reset()
    assert c.lt.value(RPM, p) == pytest.approx(c_lt)                      # NVM: reset keeps the learned trims


@pytest.mark.parametrize("content, match", [
    ("{not json", "not valid JSON"),
    ('{"format": "other"}', "not a long-term trim file"),
    (None, "map_axis_pa"),
    ("bad-cell", r"trims\[1\]\[2\]"),
])
def test_a_malformed_or_mismatching_trim_file_is_a_clear_error(tmp_path, content, match):
    c = EcuController(EcuParams(), flat_cal(), FF)
    path = c.save_trims(tmp_path / "t.json")
    doc = json.loads(path.read_text())
    if content is None:
        doc["map_axis_pa"] = doc["map_axis_pa"][:-1]
        path.write_text(json.dumps(doc))
    elif content == "bad-cell":
        doc["trims"][1][2] = 0.9                     # beyond lt_limit
        path.write_text(json.dumps(doc))
    else:
        path.write_text(content)
    before = [r[:] for r in c.lt.cells]
    with pytest.raises(ValueError, match=match):
        c.load_trims(path)
    assert c.lt.cells == before
    with pytest.raises(ValueError, match="cannot read"):
        c.load_trims(tmp_path / "missing.json")


# ---- coast (fuel cut) and resume ----
def test_coast_empties_the_film_estimate_and_the_resume_rewets_it():
    cal = flat_cal(x=0.6, tau=0.3)
    c = EcuController(EcuParams(), cal, FF)
    p = 5.0e4
    a = speed_density(cal, p)
    for _ in range(50):
        u_steady = c.step(sensors(p, a), DT)
    m0, trim0 = c.film.m_kg, c.info.correction
    n = 30
    for _ in range(n):
        c.coast(sensors(p, a, lam=1.25), DT)        # a lean reading during the cut must not move the trims
    dec = math.exp(-DT / 0.3)
    assert c.film.m_kg == pytest.approx(m0 * dec ** n, rel=1e-12)    # evaporation only: m a^n
    assert c.c_st == trim0
    u = c.step(sensors(p, a), DT)
    f_cyl = c.film.cylinder_fuel(u)                  # not what advance used: recompute from the pre-step film
    # the resume command = (F - m e) / (1 - c) with the emptied film: more than the steady command
    x_tau_e = 0.6 * 0.3 * (1 - dec) / DT
    m_before = m0 * dec ** n
    wanted = c.info.air_estimate_kg_s * (1 + c.info.correction) / (LAM_D * cal.afr_stoich)
    assert u == pytest.approx((wanted - m_before * (1 - dec) / DT) / (1 - x_tau_e), rel=1e-10)
    assert u > 1.3 * u_steady
    assert f_cyl > 0.0


def test_loop_inhibited_holds_the_trims_and_is_no_fault():
    cal = flat_cal()
    c = EcuController(EcuParams(), cal, FF)
    p = 5.0e4
    a = speed_density(cal, p)
    for _ in range(20):
        c.step(sensors(p, a), DT)
    c.loop_inhibited = True
    for _ in range(50):
        c.step(sensors(p, a, lam=1.2), DT)
    assert c.info.correction == 0.0 and not c.diagnostics.faults
    c.loop_inhibited = False
    for _ in range(50):
        c.step(sensors(p, a, lam=1.2), DT)
    assert c.info.correction > 0.05                  # a lean reading is acted on again


def test_bad_sensor_input_gives_a_finite_command_and_holds_the_trims():
    cal = flat_cal()
    c = EcuController(EcuParams(), cal, FF)
    p = 5.0e4
    a = speed_density(cal, p)
    c.step(sensors(p, a), DT)
    for lam in (float("nan"), float("inf"), 2.5, 0.5):
        u = c.step(sensors(p, a, lam=lam), DT)
        assert math.isfinite(u) and c.info.correction == 0.0
    assert c.diagnostics.faults["lambda_sensor"] == 4
    u = c.step(with_(sensors(p, a), p_man_pa=float("nan"), maf_kg_s=float("inf"), omega_rad_s=float("nan")), DT)
    assert math.isfinite(u) and FF.fuel_min_kg_s <= u <= FF.fuel_max_kg_s
    c.track(sensors(p, a), float("nan"), DT)
    assert c.diagnostics.clamped["applied_fuel_kg_s"] == 1


# ---- parameters ----
def test_shipped_parameters_equal_the_dataclass_defaults_and_bad_values_name_their_key():
    assert load_ecu_params() == EcuParams()
    with pytest.raises(ValueError, match="ecu.st_limit"):
        load_ecu_params(overrides={"st_limit": 2.0})
    with pytest.raises(ValueError, match="lt_map_axis_pa"):
        EcuParams(lt_map_axis_pa=(5e4, 4e4))
