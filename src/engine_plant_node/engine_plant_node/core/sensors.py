"""The ECU's view of the engine: sensor-level signals only (what a controller may use)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import layout as L


@dataclass(frozen=True)
class Sensors:
    """Crank speed, MAP, IAT, MAF, throttle position and the (delayed, saturated) exhaust lambda sensor."""
    omega_rad_s: float       # crank sensor [rad/s]
    p_man_pa: float          # MAP sensor [Pa]
    t_man_k: float           # intake air temperature sensor [K]
    maf_kg_s: float          # air-flow meter upstream of the throttle [kg/s]
    throttle_deg: float      # throttle position sensor [deg]
    lambda_sensor: float     # exhaust lambda sensor [-]
    time_s: float            # time stamp [s]

    @property
    def speed_rpm(self) -> float:
        return self.omega_rad_s * 30.0 / math.pi

    @classmethod
    def from_outputs(cls, o: np.ndarray, params) -> "Sensors":
        return cls(omega_rad_s=float(o[L.O_OMEGA]), p_man_pa=float(o[L.O_PMAN]), t_man_k=params.manifold.t_man_k,
                   maf_kg_s=float(o[L.O_MDOT_TH]), throttle_deg=float(o[L.O_THROTTLE]),
                   lambda_sensor=float(o[L.O_LAMSENS]), time_s=float(o[L.O_TIME]))

    def validate(self) -> None:
        """Raise ValueError naming the first non-finite field (a bridge may deliver garbage)."""
        for name in ("omega_rad_s", "p_man_pa", "t_man_k", "maf_kg_s", "throttle_deg", "lambda_sensor", "time_s"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{name}: must be finite, got {v!r}")


def speed_density_fuel_kg_s(s: Sensors, displacement_m3: float, vol_eff: float, afr: float,
                            r_air_j_kg_k: float = 287.0) -> float:
    """ECU-style open-loop fuel from MAP and speed: V_d eta p N / (120 R T) / AFR [kg/s] (Eq 3.14 form)."""
    air = displacement_m3 * vol_eff * s.p_man_pa * s.speed_rpm / (120.0 * r_air_j_kg_k * s.t_man_k)
    return max(air, 0.0) / afr
