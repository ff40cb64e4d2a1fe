"""The controller interface shared by every AFR controller (docs/ARCHITECTURE.md, "Controller interface").

A controller sees only ECU-level signals (``afr_hil_common.sensors.Sensors``: omega_rad_s, p_man_pa, t_man_k,
maf_kg_s, throttle_deg, lambda_sensor, time_s) and returns the injected fuel mass flow [kg/s], all cylinders.
``track`` is called instead of ``step`` while another controller drives the injector, so that a later take-over
is bumpless (the tracking controller aligns its internal state with the command actually applied).

Bad sensor input never produces NaN: non-finite or out-of-range readings are clamped to plausible values and
counted in ``diagnostics`` (the brief's "clamp with diagnostic, never NaN, never a crash"). The lambda reading is
the exception: a substitute would be a fake error for the closed loop (with lambda_d != 1 a "neutral" 1.0 winds
the integrator to its limit), so a non-finite or out-of-range one is a *sensor fault* (``lambda_fault``,
``Diagnostics.faults``): the controllers hold their closed-loop trim and run on the feedforward.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable


class SensorLike(Protocol):
    """Structural type of ``afr_hil_common.sensors.Sensors`` (any record with these fields will do)."""

    omega_rad_s: float
    p_man_pa: float
    t_man_k: float
    maf_kg_s: float
    throttle_deg: float
    lambda_sensor: float
    time_s: float


@runtime_checkable
class AfrController(Protocol):
    """The required members. Optional ones, used by the ECU base functions (ecu_functions.py) when present:
    ``coast(sensors, dt_s)`` -- the base functions cut the fuel this step: hold your closed-loop state and note
    that zero fuel was injected (film estimates decay, integrators hold); ``loop_inhibited: bool`` -- set before
    each step/track: True = run open loop on the feedforward with the closed-loop trim held (the lambda-fault
    path, not counted as a sensor fault)."""

    name: str

    def reset(self) -> None: ...

    def step(self, sensors: SensorLike, dt_s: float) -> float: ...

    def track(self, sensors: SensorLike, applied_fuel_kg_s: float, dt_s: float) -> None: ...


# Plausibility limits used for clamping (a 4G64 on the bench: idle 850 rpm .. red line ~6500 rpm).
OMEGA_MIN_RAD_S = 0.0
OMEGA_MAX_RAD_S = 7000.0 * math.pi / 30.0
P_MAN_MIN_PA = 1.0e3
P_MAN_MAX_PA = 2.5e5
T_MAN_MIN_K = 220.0
T_MAN_MAX_K = 420.0
LAMBDA_MIN = 0.8   # the sensor saturates at 0.8..1.3 (thesis 6.4.2 limiter, EcuSensors.msg): beyond is a fault
LAMBDA_MAX = 1.3
THROTTLE_MIN_DEG = 0.0
THROTTLE_MAX_DEG = 90.0
MAF_MAX_KG_S = 0.3


@dataclass(frozen=True)
class CleanSensors:
    """Sensor values after plausibility clamping (same fields and units as ``Sensors``)."""

    omega_rad_s: float
    p_man_pa: float
    t_man_k: float
    maf_kg_s: float
    throttle_deg: float
    lambda_sensor: float
    time_s: float
    # the lambda reading was non-finite or outside LAMBDA_MIN..LAMBDA_MAX: lambda_sensor is then only a finite
    # placeholder, never to be used as feedback
    lambda_fault: bool = False


@dataclass
class Diagnostics:
    """Counts of clamped inputs and of sensor faults per field (reset by ``reset``)."""

    clamped: dict = field(default_factory=dict)   # readings not used as given (lambda faults included)
    faults: dict = field(default_factory=dict)    # readings that froze the closed loop (lambda_sensor)

    def note(self, name: str) -> None:
        self.clamped[name] = self.clamped.get(name, 0) + 1

    def fault(self, name: str) -> None:
        self.faults[name] = self.faults.get(name, 0) + 1


def _clamp(name: str, value, lo: float, hi: float, fallback: float, diag: Diagnostics | None) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not math.isfinite(v):
        if diag is not None:
            diag.note(name)
        return fallback
    if v < lo or v > hi:
        if diag is not None:
            diag.note(name)
        return min(max(v, lo), hi)
    return v


def _lambda_fault(value) -> bool:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return True
    return not LAMBDA_MIN <= v <= LAMBDA_MAX    # also NaN


def clean_sensors(s: SensorLike, diag: Diagnostics | None = None) -> CleanSensors:
    """Clamp every reading to its plausible range; NaN falls back to a neutral value (noted in ``diag``). A bad
    lambda reading is flagged ``lambda_fault`` (and counted in ``diag.faults``) instead of being trusted."""
    lambda_fault = _lambda_fault(s.lambda_sensor)
    if lambda_fault and diag is not None:
        diag.fault("lambda_sensor")
    return CleanSensors(
        omega_rad_s=_clamp("omega_rad_s", s.omega_rad_s, OMEGA_MIN_RAD_S, OMEGA_MAX_RAD_S, 850 * math.pi / 30, diag),
        p_man_pa=_clamp("p_man_pa", s.p_man_pa, P_MAN_MIN_PA, P_MAN_MAX_PA, 4.0e4, diag),
        t_man_k=_clamp("t_man_k", s.t_man_k, T_MAN_MIN_K, T_MAN_MAX_K, 298.0, diag),
        maf_kg_s=_clamp("maf_kg_s", s.maf_kg_s, 0.0, MAF_MAX_KG_S, 0.0, diag),
        throttle_deg=_clamp("throttle_deg", s.throttle_deg, THROTTLE_MIN_DEG, THROTTLE_MAX_DEG, 0.0, diag),
        # finite placeholder only: a faulty reading is flagged, the controllers do not feed it back
        lambda_sensor=_clamp("lambda_sensor", s.lambda_sensor, LAMBDA_MIN, LAMBDA_MAX, 1.0, diag),
        time_s=_clamp("time_s", s.time_s, -1e12, 1e12, 0.0, diag),
        lambda_fault=lambda_fault,
    )


def param(default, unit: str):
    """A parameter-dataclass field with its YAML unit: the loader rejects a leaf stating another unit."""
    return field(default=default, metadata={"unit": unit})


def check_dt(dt_s: float) -> float:
    """Validate the control period [s]: finite and positive, else ValueError (a programming error)."""
    v = float(dt_s)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"dt_s: must be finite and > 0, got {dt_s!r}")
    return v


def finite_or(value: float, fallback: float) -> float:
    v = float(value)
    return v if math.isfinite(v) else fallback
