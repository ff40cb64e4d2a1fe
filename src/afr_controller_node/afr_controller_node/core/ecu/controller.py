"""The ``ecu`` controller: a production-style AFR controller on sensor-level inputs only (ROS-free).

Per control step k (period dt), from MAP, MAF, speed, IAT and the lambda sensor:

1. air:   manifold observer (air.py, Eqs 3.13-3.14) -> mean port air a_pred over the step the fuel will meet;
2. fuel wanted in the cylinders   F = a_pred (1 + c) (1 + h) / (lambda_d AFR_s)      (Eq 6.6 with trims)
          c = c_lt(N, p) + c_st (long-term cell trim + short-term trim), h = take-over offset (decays);
3. transient fuel: u = exact inverse of the X-tau film with X, tau from the calibration maps (film.py),
          clamped to the injector range; the film estimate advances with the command applied;
4. closed loop (lambda_model.py): the model lambda of the step just burnt (a posteriori air from the MAP at both
          ends, modelled cylinder fuel of the applied command) goes into the ECU's delayed sensor model; the ratio
          measured / model is the fuel-path error, and the short-term trim follows it with a time constant
          scheduled on the sensor delay (speed) and load -- no dead time inside this loop;
5. adaptation (trims.py): the long-term speed x MAP trims absorb the short-term trim slowly; bounded; saved and
          loaded as a JSON file.

Trims hold (no learning) on a lambda fault, while the sensor or the model is outside the sensor's range
(saturated, fuel cut, misfire), while ``loop_inhibited`` is set by the ECU base functions after a fuel-cut resume,
and during ``coast`` (the base functions cut the fuel: the film estimate empties with zero injection, so the
resume re-wets it). ``track`` follows another controller's command (film and sensor model advance with it, the
trims keep learning); at take-over the ratio applied / own cylinder fuel is kept as an offset that decays with
``handover_tau_s`` (bumpless). Long-term trims survive ``reset`` (they are the ECU's non-volatile memory).

Degraded modes (set by the diagnosis through the ECU base functions): ``air_mode`` "map_only" (MAF fault: speed
density alone), "maf_only" (MAP fault: the observer runs on the MAF, its pressure replaces the MAP everywhere);
``restore_trims(time_s)`` puts back the trims of a snapshot taken before ``time_s`` (the trims learnt from a
faulty lambda reading before the fault was confirmed are discarded; snapshots every ``SNAPSHOT_S``).
"""
from __future__ import annotations

import math

from ..base import Diagnostics, SensorLike, check_dt, clean_sensors
from ..feedforward import DesiredAfrSelector, FeedforwardParams
from ..pid import StepInfo
from .air import ManifoldObserver
from .calibration import EcuCalibration
from .film import FilmInverse
from .lambda_model import LAMBDA_CAP, LambdaModel
from .params import EcuParams
from .trims import LongTermTrims

RPM_PER_RAD_S = 30.0 / math.pi
SNAPSHOT_S = 0.25     # trim snapshot period [s] (restore_trims)
SNAPSHOTS_KEPT = 24   # 6 s of history
SAT_MARGIN = 1e-6      # a reading this close to the sensor's range ends is saturated
FUEL_EPS_KG_S = 1e-9


class EcuController:
    """See the module docstring."""

    name = "ecu"

    def __init__(self, params: EcuParams | None = None, calibration: EcuCalibration | None = None,
                 feedforward: FeedforwardParams | None = None):
        self.params = params or EcuParams()
        self.cal = calibration or EcuCalibration()
        self.ffp = feedforward or FeedforwardParams()
        self.selector = DesiredAfrSelector(self.ffp)
        self.observer = ManifoldObserver(self.cal, self.params.map_correction_gain, self.params.ambient_pressure_pa)
        self.film = FilmInverse()
        self.lt = LongTermTrims(self.params.lt_speed_axis_rpm, self.params.lt_map_axis_pa, self.params.lt_limit)
        self.loop_inhibited = False
        self.air_mode = "normal"
        self._model: LambdaModel | None = None
        if self.params.trims_path:
            from pathlib import Path
            if Path(self.params.trims_path).is_file():
                self.lt.load(self.params.trims_path)
        self.reset()

    # ---- life cycle ----
    def reset(self) -> None:
        self.observer.reset()
        self.film.reset()
        if self._model is not None:
            self._model.reset()
        self.c_st = 0.0
        self.offset = 0.0
        self._prev = None            # (air at the start of the last step [kg/s], its modelled cylinder fuel [kg/s])
        self.diagnostics = Diagnostics()
        self.info = StepInfo()
        self.loop_inhibited = False
        self.air_mode = "normal"
        self._snapshots: list = []      # (time_s, c_st, long-term cells)

    def _snapshot(self, time_s: float) -> None:
        if not self._snapshots or time_s - self._snapshots[-1][0] >= SNAPSHOT_S - 1e-9:
            self._snapshots.append((time_s, self.c_st, [list(r) for r in self.lt.cells]))
            del self._snapshots[:-SNAPSHOTS_KEPT]

    def restore_trims(self, time_s: float) -> bool:
        """Short- and long-term trims of the newest snapshot taken at or before ``time_s``; False if none."""
        older = [s for s in self._snapshots if s[0] <= time_s]
        if not older:
            return False
        _, self.c_st, cells = older[-1]
        self.lt.cells = [list(r) for r in cells]
        return True

    def save_trims(self, path=None):
        """Write the long-term trims (default: ``params.trims_path``)."""
        target = path or self.params.trims_path
        if not target:
            raise ValueError("trims_path: no file given to save the long-term trims to")
        return self.lt.save(target)

    def load_trims(self, path=None) -> None:
        """Load long-term trims saved for the same axes (ValueError for a malformed or mismatching file)."""
        target = path or self.params.trims_path
        if not target:
            raise ValueError("trims_path: no file given to load the long-term trims from")
        self.lt.load(target)

    # ---- the control step ----
    def step(self, sensors: SensorLike, dt_s: float) -> float:
        return self._run(sensors, check_dt(dt_s), None, "step")

    def track(self, sensors: SensorLike, applied_fuel_kg_s: float, dt_s: float) -> None:
        applied = float(applied_fuel_kg_s) if isinstance(applied_fuel_kg_s, (int, float)) else float("nan")
        if not math.isfinite(applied):
            self.diagnostics.note("applied_fuel_kg_s")
            applied = None        # unknown: follow the own command
        self._run(sensors, check_dt(dt_s), applied, "track")

    def coast(self, sensors: SensorLike, dt_s: float) -> None:
        """The base functions cut the fuel this step: closed loop held, the film estimate empties."""
        self._run(sensors, check_dt(dt_s), 0.0, "coast")

    def _lambda_model(self, dt: float) -> LambdaModel:
        if self._model is None or abs(self._model.dt_s - dt) > 1e-12:
            self._model = LambdaModel(self.cal.sensor_transport_deg, self.cal.sensor_tau_s, dt)
        return self._model

    def _run(self, sensors: SensorLike, dt: float, applied: float | None, mode: str) -> float:
        p = self.params
        cs = clean_sensors(sensors, self.diagnostics)
        omega, p_meas, t_k = cs.omega_rad_s, cs.p_man_pa, cs.t_man_k
        n_rpm = omega * RPM_PER_RAD_S
        if self.air_mode == "maf_only":     # MAP fault: the observer's MAF-driven pressure stands in for it
            p_meas = self.observer.coast_pressure(p_meas)
        else:
            self._snapshot(cs.time_s)
        afr_s = self.cal.afr_stoich
        lam_d = self.selector.desired_lambda(cs)
        model = self._lambda_model(dt)
        air_now = self.observer.port_air_kg_s(n_rpm, omega, p_meas, t_k)

        # 4. close the step just burnt: model lambda -> sensor model -> short-term trim
        adapted = False
        ratio = float("nan")
        if self._prev is not None:
            a_start, f_model = self._prev
            a_post = 0.5 * (a_start + air_now)
            lam_m = a_post / (f_model * afr_s) if f_model * afr_s * LAMBDA_CAP > a_post else LAMBDA_CAP
            m_sens = model.push(lam_m, n_rpm)
            if mode != "coast" and not self.loop_inhibited:
                adapted, ratio = self._adapt(cs, m_sens, model, n_rpm, p_meas, dt)
        c_lt = self.lt.value(n_rpm, p_meas)
        c = min(max(c_lt + self.c_st, -p.total_limit), p.total_limit)

        # 1. air for the coming step
        if self.air_mode != "maf_only":
            self.observer.correct(p_meas)
        maf = None if self.air_mode == "map_only" else cs.maf_kg_s
        a_pred, _ = self.observer.predict(n_rpm, omega, t_k, maf, p.injection_delay_s, p.air_window_s, dt)
        # 2./3. cylinder fuel wanted and the film inverse
        f_own = a_pred * (1.0 + c) / (lam_d * afr_s)
        self.film.set_point(self.cal.film_fraction(n_rpm, p_meas), self.cal.film_tau_s(n_rpm, p_meas), dt)
        if not self.film.initialised:
            self.film.init_steady(f_own)
        if not model.primed:
            ok = not cs.lambda_fault
            model.prime(cs.lambda_sensor if ok else lam_d / (1.0 + c))
        lo, hi = self.ffp.fuel_min_kg_s, self.ffp.fuel_max_kg_s
        f_zero = self.film.zero_injection_fuel_kg_s()    # least cylinder fuel this step (injector closed)
        if mode == "step":
            if p.handover_tau_s > 0.0:
                self.offset *= math.exp(-dt / p.handover_tau_s)
            else:
                self.offset = 0.0
            f_cyl = f_own * (1.0 + self.offset)
            u = min(max(self.film.command(f_cyl), lo), hi)
        else:
            u = applied if applied is not None else min(max(self.film.command(f_own), lo), hi)
            if mode == "track":
                f_app = self.film.cylinder_fuel(u)   # bumpless: the cylinder fuel the other controller gives
                self.offset = f_app / f_own - 1.0 if f_own > FUEL_EPS_KG_S else 0.0
        f_model = self.film.advance(u)
        self._prev = (air_now, f_model)
        err = cs.lambda_sensor / lam_d - 1.0 if not cs.lambda_fault else 0.0
        extra = {"mode": mode, "c_st": self.c_st, "c_lt": c_lt, "model_sensor": model.sensor, "ratio": ratio,
                 "adapted": adapted, "film_kg": self.film.m_kg, "air_now_kg_s": air_now,
                 "zero_injection_fuel_kg_s": f_zero, "offset": self.offset}
        if cs.lambda_fault:
            extra["lambda_fault"] = True
        if self.loop_inhibited:
            extra["loop_inhibited"] = True
        self.info = StepInfo(lam_d, a_pred, a_pred / (lam_d * afr_s), err, c, u, extra)
        return u

    def _adapt(self, cs, m_sens: float, model: LambdaModel, n_rpm: float, p_pa: float,
               dt: float) -> tuple[bool, float]:
        """Short-term trim towards measured / model - 1, long-term trims absorb it; False when held."""
        p = self.params
        meas = cs.lambda_sensor
        if cs.lambda_fault or not (0.8 + SAT_MARGIN < meas < 1.3 - SAT_MARGIN):
            return False, float("nan")
        # the model lambda is uncorrected (lambda_d / (1 + c) when right): what the sensor should read is it
        # times the current estimate 1 + c; outside the sensor's range (fuel cut, misfire) nothing is learnt
        lo, hi = p.model_lambda_min, p.model_lambda_max
        c_lt = self.lt.value(n_rpm, p_pa)
        est = 1.0 + c_lt + self.c_st
        if not (lo < m_sens * est < hi and lo < model.delayed * est < hi):
            return False, float("nan")
        ratio = meas / m_sens
        tau = max(p.st_tau_min_s, p.st_tau_per_delay * model.mean_delay_s(n_rpm))
        if p_pa < p.st_low_load_pa:
            tau *= p.st_low_load_factor
        g = 1.0 - math.exp(-dt / tau)
        target = ratio - 1.0 - c_lt
        self.c_st = min(max(self.c_st + g * (target - self.c_st), -p.st_limit), p.st_limit)
        moved = self.lt.learn(n_rpm, p_pa, self.c_st * (1.0 - math.exp(-dt / p.lt_tau_s)))
        self.c_st = min(max(self.c_st - moved, -p.st_limit), p.st_limit)
        return True, ratio
