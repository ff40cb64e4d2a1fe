"""ECU base functions around any AFR controller: overrun fuel cut-off and the rev limiter.

These are decisions of the engine controller, not of the engine (with a real ECU on a bridge the plant cannot cut
fuel by itself), so they live here, in front of every controller kind (``make_controller`` wraps each one). The
plant only reports what it burned (FLAG_FUEL_CUT = it ran on a zero fuel command) and keeps a hard
engine-protection overspeed cut far above this limiter (docs/PLANT.md).

Overrun fuel cut (thesis Fig 4.22 case 5, "fuel supply ... according to the standard in modern fuel injection
control systems"), one decision per control step from the cleaned sensors:

    FUELLED --(throttle <= closed_throttle_deg and speed > cut_entry_rpm)--> ARMING (timer from 0)
    ARMING  --(condition lost: throttle opened or speed <= entry)--> FUELLED
    ARMING  --(timer >= cut_entry_delay_s)--> CUT                    entry exactly the delay after the first
                                                                     closed sample; fuel 0 from that step
    CUT     --(throttle > closed + throttle_hyst_deg or speed < cut_exit_rpm)--> RESUME (timer from 0)
    RESUME  --(timer >= resume_hold_s)--> FUELLED                    closed loop held (``loop_inhibited``)

The exit speed lies below the entry speed (hysteresis). During RESUME the lambda sensor still sees the lean
exhaust of the cut (transport delay Eq 3.49 + sensor lag), so the closed-loop trim is held and the controller runs
on its feedforward, optionally enriched by ``resume_enrichment`` (catalyst oxygen purge; 0 for the thesis
controllers). A new cut can only arm after RESUME has ended.

Rev limiter: fuel 0 from ``rev_limit_rpm`` until the speed is ``rev_limit_hyst_rpm`` below it; the closed loop is
held for ``resume_hold_s`` after it releases (the same lean exhaust).

Optional controller members (``AfrController`` protocol, core/base.py): ``coast(sensors, dt_s)`` is called
instead of ``step`` while the fuel is cut (hold the closed-loop state, note that zero fuel was injected: film
estimates decay, integrators hold); ``loop_inhibited`` (bool) is set before every step/track: True = run open
loop on the feedforward with the trim held, as on a lambda fault but not counted as a sensor fault.

On-board diagnosis (diagnosis.py) runs after every fuel decision on the raw sensors: the common lambda monitors for
every kind, the air and trim monitors for the ``ecu``. Its active codes select the degraded modes: a lambda code
holds the inner's closed loop (``loop_inhibited``; the ecu's trims go back to a snapshot from before the fault),
a MAF/MAP code sets the ecu's ``air_mode`` -- when ``diagnosis.degraded_modes`` is on (config/diagnosis.yaml; off
by default: report only). ``ctrl.diagnosis.active_codes()`` / ``.events`` are what a node publishes. With no code
active, or the degraded modes off, nothing changes the fuel (bit-exact with the diagnosis off).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from afr_hil_common.params import check_range

from functools import lru_cache

from afr_hil_common.lambda_sensor_model import LambdaSensorModel

from .base import CleanSensors, SensorLike, check_dt, clean_sensors, param
from .diagnosis import Diagnosis, DiagnosisParams, load_diagnosis_params

FUELLED, ARMING, CUT, RESUME = "fuelled", "arming", "cut", "resume"
_EPS_S = 1e-9           # timers compare against accumulated dt: absorb the float rounding of n * dt
RAD_S_TO_RPM = 30.0 / math.pi


@dataclass(frozen=True)
class EcuFunctionsParams:
    """YAML section ``ecu_functions`` of config/controllers.yaml (speeds in rpm, throttle in deg, times in s)."""

    fuel_cut_enabled: bool = param(True, "-")
    closed_throttle_deg: float = param(1.0, "deg")      # overrun only at or below this throttle [deg]
    throttle_hyst_deg: float = param(0.5, "deg")        # a cut ends above closed + hyst [deg]
    cut_entry_rpm: float = param(1500.0, "rpm")         # arming only above [rpm]
    cut_entry_delay_s: float = param(0.2, "s")          # closed throttle held this long before the cut [s]
    cut_exit_rpm: float = param(1200.0, "rpm")          # fuel re-instated below (< entry: hysteresis) [rpm]
    resume_hold_s: float = param(0.5, "s")              # closed loop held after a cut ends [s]
    resume_enrichment: float = param(0.0, "-")          # relative extra fuel during the hold [-]
    rev_limiter_enabled: bool = param(True, "-")
    rev_limit_rpm: float = param(6500.0, "rpm")         # fuel cut at [rpm]
    rev_limit_hyst_rpm: float = param(200.0, "rpm")     # fuel back at limit - hyst [rpm]

    def __post_init__(self):
        check_range("closed_throttle_deg", self.closed_throttle_deg, 0.0, 20.0)
        check_range("throttle_hyst_deg", self.throttle_hyst_deg, 0.0, 10.0)
        check_range("cut_entry_rpm", self.cut_entry_rpm, 800.0, 8000.0)
        check_range("cut_entry_delay_s", self.cut_entry_delay_s, 0.0, 10.0)
        check_range("cut_exit_rpm", self.cut_exit_rpm, 500.0, self.cut_entry_rpm)
        check_range("resume_hold_s", self.resume_hold_s, 0.0, 10.0)
        check_range("resume_enrichment", self.resume_enrichment, 0.0, 0.5)
        check_range("rev_limit_rpm", self.rev_limit_rpm, 2000.0, 12000.0)
        check_range("rev_limit_hyst_rpm", self.rev_limit_hyst_rpm, 0.0, 2000.0)


class OverrunFuelCut:
    """The overrun state machine (module docstring); ``update`` returns True when this step's fuel is cut."""

    def __init__(self, p: EcuFunctionsParams):
        self.p = p
        self.reset()

    def reset(self) -> None:
        self.state = FUELLED
        self.timer_s = 0.0
        self.entries = 0        # FUELLED/ARMING -> CUT transitions
        self.cut_steps = 0
        self.cut_time_s = 0.0

    def update(self, throttle_deg: float, speed_rpm: float, dt_s: float) -> bool:
        p = self.p
        if not p.fuel_cut_enabled:
            self.state = FUELLED
            return False
        closed = throttle_deg <= p.closed_throttle_deg
        if self.state == FUELLED and closed and speed_rpm > p.cut_entry_rpm:
            self.state, self.timer_s = ARMING, 0.0
        elif self.state == ARMING:
            if closed and speed_rpm > p.cut_entry_rpm:
                self.timer_s += dt_s
            else:
                self.state = FUELLED
        elif self.state == CUT:
            if throttle_deg > p.closed_throttle_deg + p.throttle_hyst_deg or speed_rpm < p.cut_exit_rpm:
                self.state, self.timer_s = RESUME, 0.0
        elif self.state == RESUME:
            self.timer_s += dt_s
        # timers that have run out act in the same step (a zero delay/hold means no such step at all)
        if self.state == ARMING and self.timer_s >= p.cut_entry_delay_s - _EPS_S:
            self.state = CUT
            self.entries += 1
        if self.state == RESUME and self.timer_s >= p.resume_hold_s - _EPS_S:
            self.state = FUELLED
        if self.state == CUT:
            self.cut_steps += 1
            self.cut_time_s += dt_s
            return True
        return False


class RevLimiter:
    """Fuel cut at ``rev_limit_rpm``, restored ``rev_limit_hyst_rpm`` below it; counts the cut steps."""

    def __init__(self, p: EcuFunctionsParams):
        self.p = p
        self.reset()

    def reset(self) -> None:
        self.active = False
        self.steps = 0

    def update(self, speed_rpm: float) -> bool:
        p = self.p
        if not p.rev_limiter_enabled:
            self.active = False
        elif self.active:
            self.active = speed_rpm >= p.rev_limit_rpm - p.rev_limit_hyst_rpm
        else:
            self.active = speed_rpm >= p.rev_limit_rpm
        self.steps += self.active
        return self.active


@dataclass(frozen=True)
class EcuStatus:
    state: str                # overrun machine state (FUELLED ... RESUME)
    fuel_cut_entries: int
    fuel_cut_steps: int
    fuel_cut_time_s: float
    rev_limit_steps: int
    loop_inhibited: bool


@lru_cache(maxsize=1)
def _shipped_diagnosis_params() -> DiagnosisParams:
    return load_diagnosis_params()


def make_diagnosis(inner, params: DiagnosisParams | None = None) -> Diagnosis:
    """The diagnosis that fits ``inner``: full (air model, trim deviation) for the ecu, common otherwise."""
    p = params or _shipped_diagnosis_params()
    cal = getattr(inner, "cal", None)
    if cal is not None and hasattr(inner, "observer"):
        sensor = LambdaSensorModel(transport_deg=cal.sensor_transport_deg, tau_s=cal.sensor_tau_s)
        return Diagnosis(p, inner.ffp, sensor, air_model=(inner.observer.port_air_kg_s, cal.manifold_volume_m3,
                                                          cal.gas_constant_j_kg_k), full=True)
    ip = getattr(inner, "params", None)
    limits = None
    if hasattr(ip, "u_min"):
        limits = (ip.u_min, ip.u_max)
    elif hasattr(ip, "output_min"):
        limits = (ip.output_min, ip.output_max)
    ff = getattr(inner, "ff", None)
    return Diagnosis(p, ff.params if ff is not None else None, trim_limits=limits)


def _trim_of(inner) -> float | None:
    """The inner's closed-loop trim [-] (ecu: short + long term; pid: u; nn: the network ratio)."""
    if hasattr(inner, "observer"):
        return inner.info.correction
    core = getattr(inner, "core", None)
    if core is not None and hasattr(core, "u"):
        return core.u
    return getattr(inner, "y_held", None)


class EcuBaseFunctions:
    """Wraps an ``AfrController`` (``inner``) and is one: the base functions decide, the inner fuels.

    Unknown attributes are the inner's (``ctrl.info``, ``ctrl.params``, ``ctrl.ff`` ... keep working).
    """

    def __init__(self, inner, params: EcuFunctionsParams | None = None, diagnosis: DiagnosisParams | None = None):
        self.inner = inner
        self.ecu_params = params or EcuFunctionsParams()
        self.overrun = OverrunFuelCut(self.ecu_params)
        self.rev = RevLimiter(self.ecu_params)
        self.diagnosis = make_diagnosis(inner, diagnosis)
        self._rev_hold_s = 0.0        # closed-loop hold left after the rev limiter released [s]
        self._inhibit(False)

    @property
    def name(self) -> str:
        return self.inner.name

    def __getattr__(self, attr):
        inner = self.__dict__.get("inner")
        if inner is None:           # during construction / unpickling: no recursion
            raise AttributeError(attr)
        return getattr(inner, attr)

    def reset(self) -> None:
        self.inner.reset()
        self.overrun.reset()
        self.rev.reset()
        self.diagnosis.reset()
        self._rev_hold_s = 0.0
        self._inhibit(False)

    def _inhibit(self, on: bool) -> None:
        self.loop_inhibited = on        # the base functions' own hold (status)
        self.inner.loop_inhibited = on or self._lambda_degraded()

    def _lambda_degraded(self) -> bool:
        d = self.diagnosis
        return d.p.degraded_modes and d.lambda_degraded

    def _diagnose(self, sensors: SensorLike, cs: CleanSensors, fuel: float, cut: bool, dt: float) -> None:
        """Run the monitors on this step and switch the degraded modes for the next one."""
        d = self.diagnosis
        was_degraded = self._lambda_degraded()
        extra = getattr(getattr(self.inner, "info", None), "extra", None) or {}
        d.observe(sensors, cs, fuel, dt, fuelled=not (cut or self.loop_inhibited),
                  air_now_kg_s=extra.get("air_now_kg_s"), trim=_trim_of(self.inner))
        if not d.p.degraded_modes:      # report only: the codes change nothing in the fuelling
            return
        if d.lambda_degraded and not was_degraded:
            onset = d.lambda_onset_s()
            restore = getattr(self.inner, "restore_trims", None)
            if restore is not None and onset is not None:
                restore(onset)
        if hasattr(self.inner, "air_mode"):
            self.inner.air_mode = d.air_mode
        self.inner.loop_inhibited = self.loop_inhibited or d.lambda_degraded

    def _decide(self, cs: CleanSensors, dt: float) -> bool:
        """Advance both machines one step; True = fuel cut. Sets the inner's loop hold for this step."""
        rpm = cs.omega_rad_s * RAD_S_TO_RPM
        was_limiting = self.rev.active
        overrun = self.overrun.update(cs.throttle_deg, rpm, dt)
        limit = self.rev.update(rpm)
        if limit:
            self._rev_hold_s = 0.0
        elif was_limiting:
            self._rev_hold_s = self.ecu_params.resume_hold_s
        else:
            self._rev_hold_s = max(self._rev_hold_s - dt, 0.0)
        cut = overrun or limit
        self._inhibit(not cut and (self.overrun.state == RESUME or self._rev_hold_s > _EPS_S))
        return cut

    def _coast(self, sensors: SensorLike, dt: float) -> bool:
        """Tell the inner that zero fuel is injected this step; False if it has no ``coast``."""
        coast = getattr(self.inner, "coast", None)
        if coast is None:
            return False
        coast(sensors, dt)
        return True

    def step(self, sensors: SensorLike, dt_s: float) -> float:
        """Injected fuel [kg/s]: 0 while cut, else the inner's (enriched during the post-overrun hold)."""
        dt = check_dt(dt_s)
        cs = clean_sensors(sensors)
        if self._decide(cs, dt):
            self._coast(sensors, dt)
            self._diagnose(sensors, cs, 0.0, True, dt)
            return 0.0
        fuel = self.inner.step(sensors, dt)
        if self.overrun.state == RESUME and self.ecu_params.resume_enrichment > 0.0:
            fuel *= 1.0 + self.ecu_params.resume_enrichment
            ff = getattr(self.inner, "ff", None)
            if ff is not None:
                fuel = ff.limit(fuel)
        self._diagnose(sensors, cs, fuel, False, dt)
        return fuel

    def track(self, sensors: SensorLike, applied_fuel_kg_s: float, dt_s: float) -> None:
        """Standby: the machines run as if active (a later take-over is aligned); a zero applied command is a
        coast for the inner (no integrator wind-up against a cut it did not decide), else the inner tracks."""
        dt = check_dt(dt_s)
        cs = clean_sensors(sensors)
        cut = self._decide(cs, dt)
        if not (applied_fuel_kg_s == 0.0 and self._coast(sensors, dt)):
            self.inner.track(sensors, applied_fuel_kg_s, dt)
        self._diagnose(sensors, cs, applied_fuel_kg_s, cut or applied_fuel_kg_s == 0.0, dt)

    def status(self) -> EcuStatus:
        o = self.overrun
        return EcuStatus(o.state, o.entries, o.cut_steps, o.cut_time_s, self.rev.steps, self.loop_inhibited)
