"""Excitation tests on the bench and the sensor record they leave (what the ECU and the test-cell operator see).

The bench is the in-process lab harness (``afr_bench.lab.harness.run_closed_loop``, bit-exact with the
distributed lockstep run). The dyno holds the speed (speed mode); a step profile sets the throttle; the
"controller" is the calibrator's injector, a fuel schedule: ``track`` (fuel = MAF / AFR_s, lambda ~ 1 while the
manifold settles) or ``hold`` (fuel frozen at the last tracked value times a step factor: open loop at
constant air). It records every sensor sample it is given and its own command; nothing else leaves a test.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drive_cycle_node.core.commands import InputCommand

from . import AFR_STOICH

TRACK, HOLD = 0, 1


@dataclass(frozen=True)
class SensorRecord:
    """Per control step k: the sensors at t_k (SI) and the fuel command applied over [t_k, t_k + dt_s)."""
    dt_s: float
    time_s: np.ndarray
    speed_rpm: np.ndarray
    p_man_pa: np.ndarray
    t_man_k: np.ndarray
    maf_kg_s: np.ndarray
    throttle_deg: np.ndarray
    lambda_sensor: np.ndarray
    fuel_kg_s: np.ndarray

    def __len__(self) -> int:
        return len(self.time_s)

    def window(self, k0: int, k1: int) -> "SensorRecord":
        """Samples k0..k1-1."""
        return SensorRecord(self.dt_s, *(getattr(self, f)[k0:k1] for f in _FIELDS))


_FIELDS = ("time_s", "speed_rpm", "p_man_pa", "t_man_k", "maf_kg_s", "throttle_deg", "lambda_sensor", "fuel_kg_s")


@dataclass(frozen=True)
class Segment:
    """One held throttle of a test: ``steps`` control steps; fuel ``mode`` (TRACK/HOLD) times ``factor``."""
    throttle_deg: float
    steps: int
    mode: int = TRACK
    factor: float = 1.0


class StepsProfile:
    """Dyno speed mode at ``speed_rpm``; the throttle of segment i over its steps (indexed by k: exact steps)."""

    def __init__(self, speed_rpm: float, segments: list[Segment]):
        self.speed_rpm = float(speed_rpm)
        self._throttle = np.repeat([s.throttle_deg for s in segments], [s.steps for s in segments])
        self.duration_s = None   # set by run_test (needs dt)

    def command(self, k: int, time_s: float, sensors=None, outputs=None) -> InputCommand:
        th = float(self._throttle[min(k, len(self._throttle) - 1)])
        return InputCommand(throttle_deg=th, load_mode="speed", speed_setpoint_rpm=self.speed_rpm)


class ExcitationInjector:
    """The calibrator's injector: fuel schedule per step, records the sensors and its own commands."""
    name = "calibration_excitation"

    def __init__(self, segments: list[Segment], afr_stoich: float = AFR_STOICH):
        self._mode = np.repeat([s.mode for s in segments], [s.steps for s in segments])
        self._factor = np.repeat([s.factor for s in segments], [s.steps for s in segments])
        self.afr_stoich = afr_stoich
        self.base_kg_s = 0.0
        self.k = 0
        self.rows: list[tuple] = []

    def reset(self) -> None:
        self.k, self.base_kg_s, self.rows = 0, 0.0, []

    def step(self, sensors, dt_s: float) -> float:
        i = min(self.k, len(self._mode) - 1)
        if self._mode[i] == TRACK:
            maf = sensors.maf_kg_s
            self.base_kg_s = max(maf, 0.0) / self.afr_stoich if math.isfinite(maf) else self.base_kg_s
        fuel = self.base_kg_s * float(self._factor[i])
        self.rows.append((sensors.time_s, sensors.speed_rpm, sensors.p_man_pa, sensors.t_man_k, sensors.maf_kg_s,
                          sensors.throttle_deg, sensors.lambda_sensor, fuel))
        self.k += 1
        return fuel

    def track(self, sensors, applied_fuel_kg_s: float, dt_s: float) -> None:
        pass

    def record(self, dt_s: float) -> SensorRecord:
        cols = np.array(self.rows, dtype=float).reshape(-1, len(_FIELDS)).T
        return SensorRecord(dt_s, *cols)


def run_test(params, speed_rpm: float, segments: list[Segment], control_dt_s: float = 0.01) -> SensorRecord:
    """Run one speed-mode test on the in-process bench; returns what the ECU saw (``params`` runs the plant only:
    the record holds sensor-level signals and the injector's commands)."""
    from afr_bench.lab.harness import run_closed_loop

    profile = StepsProfile(speed_rpm, segments)
    n = sum(s.steps for s in segments)
    profile.duration_s = n * control_dt_s
    inj = ExcitationInjector(segments)
    run_closed_loop(params, profile, inj, control_dt_s=control_dt_s, duration_s=n * control_dt_s,
                    initial={"speed_rpm": float(speed_rpm), "throttle_deg": segments[0].throttle_deg})
    return inj.record(control_dt_s)


def segment_starts(segments: list[Segment]) -> np.ndarray:
    """First step index of each segment (and the total as the last entry)."""
    return np.concatenate([[0], np.cumsum([s.steps for s in segments])]).astype(int)
