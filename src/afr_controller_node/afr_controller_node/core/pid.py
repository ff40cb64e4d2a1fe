"""Feedforward + PID AFR controller (thesis section 5.3, Figs 5.1, 5.3, 5.7; Eq 5.1).

Control law (per control step k, period dt_s):

    e[k]   = lambda_sensor[k] / lambda_d - 1                  relative lambda error [-]; > 0 lean -> add fuel
    d[k]   = a d[k-1] + (1 - a) (e[k] - e[k-1]) / dt           first-order filtered derivative, a = tau/(tau+dt)
    I[k]   = I[k-1] + Ki e[k] dt                               integral (clamped: anti-windup, below)
    u[k]   = clip(Kp e + I + Kd d, u_min, u_max)                relative fuel correction [-]
    fuel   = clip(ff[k] (1 + u[k]), fuel_min, fuel_max)       ff = speed-density base fuel (feedforward.py)
             (through the wall-wetting compensation when enabled: feedforward.WallFilmCompensator)

The correction is *relative to the feedforward* (a multiplicative trim, as production ECUs do): the static
loop gain from u to e is then -1 at every operating point, so one set of gains serves idle and full load.

Units of the gains: Kp [-], Ki [1/s], Kd [s] (per unit relative lambda error, in units of relative fuel).

Mapping of the thesis's gains (P = 35.75, I = 156.5, D = 1, section 5.3.3). The thesis's PID acts on the AFR
error (AFR units; its error range is +-0.35, section 5.5.3) and its output is added to the base fuel in the
simulation package's fuel unit, which the text does not state. The ratios are unit-free and carry over exactly:
integral time Ti = P/I = 0.228 s and derivative time Td = D/P = 0.028 s. For the overall gain we take the fuel
unit to be mg/s (the only reading under which the published gains settle a 1 % error in the 1.8 s target; with
g/s the loop gain would be ~1000x too large to be stable with the lambda-sensor delay), so

    Kp = P * AFR_s * lambda_d * 1e-6 / ff_ref,   Ki = I * AFR_s * lambda_d * 1e-6 / ff_ref,   Kd = D * ...

with ff_ref the base fuel at the step test's first operating point (50 deg, 130 Nm). ``thesis_gains_relative``
does this conversion; config/controllers.yaml records the numbers and the tuned gains.

Lambda sensor fault (non-finite or out-of-range reading, ``CleanSensors.lambda_fault``): there is no error to
act on, so the closed-loop trim is frozen: u, the integrator and the derivative filter are held, the feedforward
keeps running (fuel = ff (1 + u_held)), and the first valid error after the fault makes no derivative kick.

ECU base functions (ecu_functions.py): ``loop_inhibited`` (set by the wrapper after a fuel cut, while the sensor
still sees the cut's lean exhaust) takes the lambda-fault path without counting a fault; ``coast`` (a step whose
fuel the base functions cut) holds the trim the same way and lets the wall-film estimate see zero fuel, so the
fuel on resume is ff (1 + u_before_the_cut) (bumpless).

Anti-windup: when the output saturates (u limits or injector limits) the integrator is clamped to the value that
holds the output exactly at the limit (back-calculation with infinite tracking gain). ``track`` uses the same
back-calculation with the *applied* command, which is what makes a later take-over bumpless.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .base import CleanSensors, Diagnostics, SensorLike, check_dt, clean_sensors, param
from .feedforward import Feedforward, FeedforwardParams, WallFilmCompensator
from afr_hil_common.params import check_range

THESIS_P = 35.75
THESIS_I = 156.5
THESIS_D = 1.0
THESIS_FUEL_UNIT_KG_S = 1e-6  # assumed mg/s, see module docstring


def thesis_gains_relative(ff_ref_kg_s: float, afr_stoich: float = 14.7, desired_lambda: float = 1.0,
                          p: float = THESIS_P, i: float = THESIS_I, d: float = THESIS_D,
                          fuel_unit_kg_s: float = THESIS_FUEL_UNIT_KG_S) -> tuple[float, float, float]:
    """Convert thesis gains (AFR error in, fuel in ``fuel_unit_kg_s`` out) to (Kp [-], Ki [1/s], Kd [s]).

    thesis: delta_fuel = P * e_afr, with e_afr = AFR_s lambda_d e_rel; ours: delta_fuel = ff_ref * Kp * e_rel.
    """
    c = afr_stoich * desired_lambda * fuel_unit_kg_s / ff_ref_kg_s
    return p * c, i * c, d * c


@dataclass(frozen=True)
class PidParams:
    kp: float = param(1.679, "-")  # [-]   (tuned, config/controllers.yaml)
    ki_per_s: float = param(9.6381, "1/s")  # [1/s]
    kd_s: float = param(0.06904, "s")  # [s]
    derivative_tau_s: float = param(0.05, "s")  # derivative low-pass time constant [s] (5 control periods)
    u_min: float = param(-0.35, "-")  # correction limits [-]: the trim may remove 35 % / add 35 % of the base fuel
    u_max: float = param(0.35, "-")

    def __post_init__(self):
        check_range("kp", self.kp, 0.0, 100.0)
        check_range("ki_per_s", self.ki_per_s, 0.0, 1000.0)
        check_range("kd_s", self.kd_s, 0.0, 10.0)
        check_range("derivative_tau_s", self.derivative_tau_s, 0.0, 10.0)
        check_range("u_min", self.u_min, -1.0, 0.0)
        check_range("u_max", self.u_max, 0.0, 10.0)


class PidCore:
    """Discrete PID on a dimensionless error with filtered derivative, clamping anti-windup and tracking."""

    def __init__(self, derivative_tau_s: float, u_min: float, u_max: float):
        self.tau = derivative_tau_s
        self.u_min = u_min
        self.u_max = u_max
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self.e_prev: float | None = None
        self.d_filt = 0.0
        self.u = 0.0        # the correction last computed or applied [-] (held during a sensor fault)
        self.e_last = 0.0   # the last valid error [-] (e_prev is forgotten across a fault, this is not)

    def _derivative(self, e: float, dt: float) -> float:
        if self.e_prev is None:
            raw = 0.0  # no derivative kick on the first sample (or the first after a sensor fault)
        else:
            raw = (e - self.e_prev) / dt
        a = self.tau / (self.tau + dt)
        self.d_filt = a * self.d_filt + (1.0 - a) * raw
        self.e_prev = self.e_last = e
        return self.d_filt

    def hold(self) -> float:
        """A step without a valid error (sensor fault): integrator and derivative filter unchanged; returns the
        held correction. The error before the fault is no previous sample of the one after it."""
        self.e_prev = None
        return self.u

    def update(self, e: float, dt: float, kp: float, ki: float, kd: float) -> float:
        """One step; returns the (limited) correction u."""
        d = self._derivative(e, dt)
        p_term, d_term = kp * e, kd * d
        integral = self.integral + ki * e * dt
        u = p_term + integral + d_term
        if u > self.u_max or u < self.u_min:
            u = min(max(u, self.u_min), self.u_max)
            integral = u - p_term - d_term  # clamp: integrator holds the output at the limit
        self.integral = integral
        self.u = u
        return u

    def saturate_to(self, u_applied: float, e: float, kp: float, kd: float) -> None:
        """Back-calculate the integrator so that P + I + D equals ``u_applied`` (downstream limit or tracking)."""
        u = min(max(u_applied, self.u_min), self.u_max)
        self.integral = u - kp * e - kd * self.d_filt
        self.u = u

    def track(self, e: float, dt: float, u_applied: float, kp: float, kd: float) -> None:
        self._derivative(e, dt)
        self.saturate_to(u_applied, e, kp, kd)


@dataclass
class StepInfo:
    """What the last step/track computed (for status messages and logging)."""

    desired_lambda: float = 1.0
    air_estimate_kg_s: float = 0.0
    feedforward_kg_s: float = 0.0
    error: float = 0.0
    correction: float = 0.0
    fuel_kg_s: float = 0.0
    extra: dict = field(default_factory=dict)


class PidController:
    """Feedforward + PID (the reference controller, ``name = "pid"``)."""

    name = "pid"

    def __init__(self, pid: PidParams | None = None, feedforward: FeedforwardParams | None = None):
        self.params = pid or PidParams()
        self.ff = Feedforward(feedforward or FeedforwardParams())
        self.core = PidCore(self.params.derivative_tau_s, self.params.u_min, self.params.u_max)
        self.film = WallFilmCompensator(self.ff.params)
        self.diagnostics = Diagnostics()
        self.info = StepInfo()
        self.held_gains = (self.params.kp, self.params.ki_per_s, self.params.kd_s)   # of the last valid error
        self.loop_inhibited = False   # set by the ECU base functions: hold the trim, no fault counted

    # the fuzzy-PID overrides this to schedule the gains
    def gains(self, cs: CleanSensors, e: float, dt: float) -> tuple[float, float, float]:
        return self.params.kp, self.params.ki_per_s, self.params.kd_s

    def _gains(self, cs: CleanSensors, e: float, dt: float) -> tuple[float, float, float]:
        self.held_gains = self.gains(cs, e, dt)
        return self.held_gains

    def _hold(self) -> float:
        """Lambda fault: freeze the closed loop (the fuzzy-PID also holds its rate filter); the held trim."""
        return self.core.hold()

    def reset(self) -> None:
        self.core.reset()
        self.film.reset()
        self.diagnostics = Diagnostics()
        self.info = StepInfo()
        self.held_gains = (self.params.kp, self.params.ki_per_s, self.params.kd_s)
        self.loop_inhibited = False

    @staticmethod
    def _extra(cs: CleanSensors, inhibited: bool) -> dict:
        out = {"lambda_fault": True} if cs.lambda_fault else {}
        if inhibited:
            out["loop_inhibited"] = True
        return out

    def _prepare(self, sensors: SensorLike):
        cs = clean_sensors(sensors, self.diagnostics)
        lam_d, air, ff = self.ff.evaluate(cs)
        e = cs.lambda_sensor / lam_d - 1.0
        return cs, lam_d, air, ff, e

    def step(self, sensors: SensorLike, dt_s: float) -> float:
        dt = check_dt(dt_s)
        cs, lam_d, air, ff, e = self._prepare(sensors)
        fault = cs.lambda_fault or self.loop_inhibited
        if fault:
            u, e = self._hold(), self.core.e_last   # no error to act on: trim held, feedforward runs
        else:
            kp, ki, kd = self._gains(cs, e, dt)
            u = self.core.update(e, dt, kp, ki, kd)
        f_cyl = ff * (1.0 + u)  # fuel wanted in the cylinders
        if self.film.enabled:
            # injector command with wall-wetting compensation (a fuel cut at a tip-out is the compensation
            # working, not a saturation of the PID, so it does not touch the integrator)
            fuel = self.film.command(f_cyl, dt, self.ff.limit)
        else:
            fuel = self.ff.limit(f_cyl)
            if not fault and ff > 1e-9 and fuel != f_cyl:  # injector limit: no integrator wind-up against it
                self.core.saturate_to(fuel / ff - 1.0, e, kp, kd)
        self.info = StepInfo(lam_d, air, ff, e, u, fuel, self._extra(cs, self.loop_inhibited))
        return fuel

    def coast(self, sensors: SensorLike, dt_s: float) -> None:
        """The ECU base functions cut the fuel this step: trim, integrator and gains held (as on a lambda fault,
        no fault counted), the wall-film estimate sees zero injected fuel."""
        dt = check_dt(dt_s)
        cs, lam_d, air, ff, _ = self._prepare(sensors)
        u = self._hold()
        self.film.observe(0.0, dt)
        extra = self._extra(cs, False)
        extra["fuel_cut"] = True
        self.info = StepInfo(lam_d, air, ff, self.core.e_last, u, 0.0, extra)

    def track(self, sensors: SensorLike, applied_fuel_kg_s: float, dt_s: float) -> None:
        dt = check_dt(dt_s)
        cs, lam_d, air, ff, e = self._prepare(sensors)
        applied = float(applied_fuel_kg_s)
        if not math.isfinite(applied):
            self.diagnostics.note("applied_fuel_kg_s")
            applied = ff
        f_cyl = self.film.implied_cylinder_fuel(applied, dt)
        self.film.observe(applied, dt)
        u_applied = f_cyl / ff - 1.0 if ff > 1e-9 else 0.0
        if cs.lambda_fault or self.loop_inhibited:
            # still follow the applied trim (bumpless), but against the last valid error: none from a fake one
            self._hold()
            e = self.core.e_last
            kp, _, kd = self.held_gains
            self.core.saturate_to(u_applied, e, kp, kd)
        else:
            kp, ki, kd = self._gains(cs, e, dt)
            self.core.track(e, dt, u_applied, kp, kd)
        self.info = StepInfo(lam_d, air, ff, e, u_applied, applied, self._extra(cs, self.loop_inhibited))
