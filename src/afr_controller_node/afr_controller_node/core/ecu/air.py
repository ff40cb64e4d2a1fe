"""Air charge for the cylinder event the fuel will meet: a manifold observer on the ECU's own model.

Models (calibration.py docstring; thesis Eqs 3.13-3.14), SI units, plain floats (this runs every step):

    port air   a(p) = ve(N, p) V_d / (4 pi R T) p omega                         (Eq 3.14, omega in rad/s)
    manifold   dp/dt = R T / V_man (MAF - a(p))                                (Eq 3.13, isothermal)

Prediction over the coming step: throttle and speed held; a(p) linearised at the observer's pressure p0,
a(p) ~ a0 + s (p - p0) (s = da/dp from the map), and the held-throttle MAF(p) ~ m0 + m' (p - p0) (throttle_flow.py:
the orifice flow falls as the manifold fills). Eq 3.13 is then linear with the closed-form solution

    p(t) = p_ss + (p0 - p_ss) exp(-t / tau_m),  tau_m = V_man / (R T (s - m')),  p_ss = p0 + (m0 - a0) / (s - m')

and the mean port air over [d, d + h] = a0 + s (mean p - p0) in closed form (exact for a speed-density air that is
affine in p, as Eq 3.16's ve*p = s_m p - y_m is). The observer state is corrected towards the measured MAP with a
Luenberger gain (1 = the MAP sensor is trusted outright).

Degraded modes (diagnosis.py): on a MAF fault ``predict`` gets ``maf_kg_s=None`` and assumes the manifold in
balance (MAF = port air: speed density alone); on a MAP fault ``correct`` is skipped (``coast_pressure``) and the
observer integrates Eq 3.13 from the MAF alone.
"""
from __future__ import annotations

import math

from .calibration import EcuCalibration
from .throttle_flow import relative_slope_per_pa

DP_PA = 100.0   # finite-difference step of da/dp [Pa] (well inside a MAP breakpoint interval)


class ManifoldObserver:
    """Speed-density port air and its prediction over the next step (see the module docstring)."""

    def __init__(self, cal: EcuCalibration, map_correction_gain: float = 1.0, p_amb_pa: float = 0.0):
        self.cal = cal
        self.gain = float(map_correction_gain)
        self.p_amb_pa = float(p_amb_pa)      # 0 = MAF held constant over the prediction
        self.k_vol = cal.displacement_m3 / (4.0 * math.pi * cal.gas_constant_j_kg_k)   # V_d / (4 pi R) [m^3 kg K/J]
        self.reset()

    def reset(self) -> None:
        self.p_hat_pa: float | None = None    # observer pressure [Pa]
        self.p_pred_pa: float | None = None   # its prediction for the next sample [Pa]

    def port_air_kg_s(self, speed_rpm: float, omega_rad_s: float, p_pa: float, t_k: float) -> float:
        """Eq 3.14 with the ECU's ve map [kg/s]; never negative."""
        return max(self.cal.ve(speed_rpm, p_pa) * self.k_vol / t_k * p_pa * omega_rad_s, 0.0)

    def correct(self, p_meas_pa: float) -> float:
        """Observer update with the measured MAP; returns the corrected pressure [Pa]."""
        if self.p_pred_pa is None:
            self.p_hat_pa = p_meas_pa
        else:
            self.p_hat_pa = self.p_pred_pa + self.gain * (p_meas_pa - self.p_pred_pa)
        return self.p_hat_pa

    def coast_pressure(self, fallback_pa: float) -> float:
        """MAP fault: the observer's own prediction is the pressure (no correction) [Pa]."""
        self.p_hat_pa = self.p_pred_pa if self.p_pred_pa is not None else (
            self.p_hat_pa if self.p_hat_pa is not None else fallback_pa)
        return self.p_hat_pa

    def predict(self, speed_rpm: float, omega_rad_s: float, t_k: float, maf_kg_s: float | None, delay_s: float,
                window_s: float, dt_s: float) -> tuple[float, float]:
        """(mean port air over [delay, delay + window] [kg/s], port air now [kg/s]); advances the observer's
        prediction to t + dt_s. Call ``correct`` first."""
        p0 = self.p_hat_pa
        a0 = self.port_air_kg_s(speed_rpm, omega_rad_s, p0, t_k)
        if maf_kg_s is None:        # MAF fault: the manifold assumed in balance
            maf_kg_s = a0
        s = (self.port_air_kg_s(speed_rpm, omega_rad_s, p0 + DP_PA, t_k) - a0) / DP_PA   # da/dp [kg/(s Pa)]
        c_fill = self.cal.gas_constant_j_kg_k * t_k / self.cal.manifold_volume_m3        # R T / V [Pa/kg]
        m_slope = maf_kg_s * relative_slope_per_pa(p0, self.p_amb_pa) if self.p_amb_pa > 0.0 else 0.0
        rate = c_fill * (s - m_slope)                                                     # 1 / tau_m [1/s]
        drive = c_fill * (maf_kg_s - a0)                                                  # dp/dt at p0 [Pa/s]
        if rate * max(dt_s, delay_s + window_s) < 1e-9:   # no air pump (speed ~ 0): the manifold integrates
            self.p_pred_pa = p0 + drive * dt_s
            return max(a0 + s * drive * (delay_s + 0.5 * window_s), 0.0), a0
        gap = drive / rate                                                                # p_ss - p0 [Pa]
        self.p_pred_pa = p0 + gap * (1.0 - math.exp(-rate * dt_s))
        if window_s > 0.0:
            # mean of (1 - exp(-rate t)) over [d, d + h]
            frac = 1.0 - math.exp(-rate * delay_s) * (1.0 - math.exp(-rate * window_s)) / (rate * window_s)
        else:
            frac = 1.0 - math.exp(-rate * delay_s)
        return max(a0 + s * gap * frac, 0.0), a0
