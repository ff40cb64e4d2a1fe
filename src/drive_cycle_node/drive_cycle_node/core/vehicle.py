"""Longitudinal vehicle and driveline (thesis section 4.4.1, Eqs 4.1-4.5, table 4.2).

Resistance (Eqs 4.1-4.3): aerodynamic drag F_a = rho V^2 C_D A / 2, rolling resistance F_r = f_r m g for
V > 0 (0 at standstill, Eq 4.2), inertia F_x = m_eq dV/dt.

Driveline: everything downstream of the clutch (gearbox output shaft, final drive, wheels, body) is the
"vehicle side", lumped at the wheel into one inertia

    J_v = m r^2 + n_w I_w + I_out N_f^2                                           [kg m^2]

(I_out, table 4.2's output-shaft inertia = I_t of Eq 4.5, rotates at N_f x wheel speed). The gear and
final-drive efficiencies are lumped, eta = eta_gear * eta_fd, and always dissipate: when the engine drives
(power flows to the wheels) the wheel torque is eta N T_clutch; on overrun (the wheels drive the engine)
it is N T_clutch / eta.

With the clutch locked in gear n (N = N_gear N_f) the engine and the vehicle are one mechanical system
(Eqs 4.4-4.5 solved for the clutch torque). Reflected to the crankshaft:

    driving:  T_load = T_res,w / (eta N),   I_extra = J_v / (eta N^2)
    overrun:  T_load = eta T_res,w / N,     I_extra = eta J_v / N^2

with T_res,w = r (F_a + F_r + F_brake). The plant integrates (I_eff + I_extra) dw/dt = T_brake - T_load
and the vehicle speed follows kinematically, V = w r / N. With the clutch open or slipping the vehicle
integrates its own speed under the clutch torque it receives.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .params import VehicleParams


@dataclass(frozen=True)
class Reflected:
    """Vehicle-side load seen at the crankshaft in one gear (clutch locked)."""

    load_torque_nm: float
    extra_inertia_kg_m2: float
    efficiency: float      # efficiency actually applied (eta driving, 1/eta overrun)
    driving: bool


class VehicleModel:
    """Vehicle-side state (speed, distance) and the physics around it. Deterministic; SI units."""

    def __init__(self, params: VehicleParams, speed_mps: float = 0.0):
        self.p = params
        if not math.isfinite(speed_mps) or speed_mps < 0.0:
            raise ValueError(f"speed_mps: must be finite and >= 0, got {speed_mps}")
        self.speed_mps = float(speed_mps)
        self.distance_m = 0.0

    # --- forces -------------------------------------------------------------------------------
    def aero_force_n(self, v_mps: float) -> float:
        """Eq 4.1 [N]; signed so that it always opposes motion."""
        p = self.p
        return 0.5 * p.air_density_kg_m3 * p.drag_coefficient * p.frontal_area_m2 * v_mps * abs(v_mps)

    def rolling_force_n(self, v_mps: float) -> float:
        """Eq 4.2 [N]: f_r m g while rolling forward, 0 at standstill."""
        p = self.p
        return p.rolling_coefficient * p.mass_kg * p.gravity_m_s2 if v_mps > 1e-6 else 0.0

    def road_load_n(self, v_mps: float) -> float:
        """Aerodynamic + rolling resistance [N] on level road."""
        return self.aero_force_n(v_mps) + self.rolling_force_n(v_mps)

    @property
    def wheel_side_inertia_kg_m2(self) -> float:
        """J_v at the wheel [kg m^2]: body mass, wheels, output shaft."""
        p = self.p
        return (p.mass_kg * p.tire_radius_m ** 2 + p.n_wheels * p.wheel_inertia_kg_m2
                + p.output_shaft_inertia_kg_m2 * p.final_drive_ratio ** 2)

    @property
    def equivalent_mass_kg(self) -> float:
        """J_v / r^2 [kg] (mass plus rotating inertias of the vehicle side)."""
        return self.wheel_side_inertia_kg_m2 / self.p.tire_radius_m ** 2

    # --- kinematics ---------------------------------------------------------------------------
    def engine_speed_for(self, v_mps: float, gear: int) -> float:
        """Engine (= clutch input) speed [rad/s] locked in ``gear`` at ``v_mps``."""
        return v_mps / self.p.tire_radius_m * self.p.total_ratio(gear)

    def speed_for_engine(self, omega_rad_s: float, gear: int) -> float:
        """Vehicle speed [m/s] locked in ``gear`` at engine speed ``omega_rad_s``."""
        return omega_rad_s * self.p.tire_radius_m / self.p.total_ratio(gear)

    # --- coupling -----------------------------------------------------------------------------
    def reflect(self, gear: int, v_mps: float, brake_force_n: float, driving: bool) -> Reflected:
        """Crankshaft load torque [N m] and extra inertia [kg m^2] with the clutch locked in ``gear``."""
        p = self.p
        n = p.total_ratio(gear)
        eta = p.total_efficiency(gear)
        t_res_w = p.tire_radius_m * (self.road_load_n(v_mps) + max(brake_force_n, 0.0))
        j = self.wheel_side_inertia_kg_m2
        if driving:
            return Reflected(t_res_w / (eta * n), j / (eta * n * n), eta, True)
        return Reflected(eta * t_res_w / n, eta * j / (n * n), 1.0 / eta, False)

    def wheel_torque_from_clutch(self, clutch_torque_nm: float, gear: int) -> float:
        """Torque at the wheels [N m] for a clutch torque (efficiency in the direction of power flow)."""
        n = self.p.total_ratio(gear)
        eta = self.p.total_efficiency(gear)
        return eta * n * clutch_torque_nm if clutch_torque_nm >= 0.0 else n * clutch_torque_nm / eta

    # --- free integration (clutch open or slipping) ---------------------------------------------
    def advance_free(self, dt_s: float, wheel_torque_nm: float, brake_force_n: float,
                     n_sub: int = 10) -> tuple[float, float, float]:
        """Integrate the vehicle alone for ``dt_s`` under a driving wheel torque and the service brake.

        Semi-implicit Euler in ``n_sub`` sub-steps; the brake and rolling resistance cannot reverse the
        vehicle (it stops and stays at 0 while the net drive is below them, static friction).
        Returns (road work [J], brake work [J], distance [m]) over the step.
        """
        if dt_s <= 0.0:
            raise ValueError(f"dt_s: must be > 0, got {dt_s}")
        h = dt_s / n_sub
        m_eq = self.equivalent_mass_kg
        r = self.p.tire_radius_m
        f_drive = wheel_torque_nm / r
        fb = max(brake_force_n, 0.0)
        w_road = w_brake = ds_total = 0.0
        v = self.speed_mps
        f_roll = self.p.rolling_coefficient * self.p.mass_kg * self.p.gravity_m_s2
        for _ in range(n_sub):
            if v <= 1e-9 and f_drive <= f_roll + fb:
                v = 0.0          # held by static friction / the brake
                continue
            # forces held over the sub-step (rolling also while moving off); with a constant net force
            # the trapezoidal distance makes the sub-step exactly energy-consistent: dKE = F_net ds
            f_res = self.aero_force_n(v) + f_roll
            v_new = v + (f_drive - f_res - fb) / m_eq * h
            if v_new < 0.0:
                v_new = 0.0
            ds = 0.5 * (v + v_new) * h
            w_road += f_res * ds
            w_brake += fb * ds
            ds_total += ds
            v = v_new
        self.speed_mps = v
        self.distance_m += ds_total
        return w_road, w_brake, ds_total

    def set_locked_speed(self, omega_rad_s: float, gear: int) -> float:
        """Set (and return) the vehicle speed [m/s] from the engine speed with the clutch locked
        (kinematic coupling, V = w r / N); the caller accounts the distance."""
        v = max(self.speed_for_engine(omega_rad_s, gear), 0.0)
        self.speed_mps = v
        return v

    def kinetic_energy_j(self, v_mps: float | None = None) -> float:
        """Vehicle-side kinetic energy 1/2 J_v (v/r)^2 [J]."""
        v = self.speed_mps if v_mps is None else v_mps
        return 0.5 * self.equivalent_mass_kg * v * v
