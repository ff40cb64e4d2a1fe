"""Driver model: turns the speed trace into throttle, service brake and clutch torque.

Speed loop (all modes): a previewing PI on vehicle speed with the trace acceleration as feed-forward gives
the demanded acceleration a_cmd = a_trace(t + t_p) + Kp e + Ki int(e), e = v_trace(t + t_p) - v, and the
demanded tractive force F_req = m_eq a_cmd + F_road(v) (Eqs 4.1-4.3 solved for the drive force).

Pedals:
* clutch locked: the engine brake torque that delivers F_req through the driveline (Eqs 4.4-4.5) is
  turned into throttle with the driver's steady-state torque map; below the closed-throttle torque the
  throttle closes (the plant cuts fuel on overrun) and the service brake supplies the rest;
* clutch open (idle, "Kn" periods, gear change): throttle at idle, brake only;
* clutch slipping (launch, re-engagement): the clutch torque is set by the driver (launch: the torque that
  gives F_req; re-engagement: proportional to the slip) and the throttle holds the engine speed target
  (launch speed, or the input-shaft speed = rev matching).

The integral is frozen while the actuator that would act on the error is saturated (anti-windup).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from .cycles import DriveCycle
from .params import DriverParams, VehicleParams
from .torque_map import EngineTorqueMap
from .vehicle import VehicleModel

#: engine speed loop gain for slip phases [1/s] (throttle acts through the manifold, ~0.1-0.2 s lag)
ENGINE_SPEED_GAIN_1_S = 25.0
#: re-engagement clutch torque per unit slip [N m / (rad/s)] (slip time constant ~ I_e / c ~ 0.2 s)
ENGAGE_GAIN_NM_S = 0.8


@dataclass(frozen=True)
class Pedals:
    throttle_deg: float
    brake_force_n: float
    clutch_torque_nm: float = 0.0     # only meaningful while slipping
    saturated_high: bool = False      # could not deliver more drive
    saturated_low: bool = False       # could not deliver more retardation


class Driver:
    """PI speed follower with previews; stateful (integral), deterministic."""

    def __init__(self, cycle: DriveCycle, vehicle: VehicleModel, vparams: VehicleParams,
                 dparams: DriverParams, torque_map: EngineTorqueMap, throttle_max_deg: float = 90.0):
        self.cycle = cycle
        self.vehicle = vehicle
        self.vp = vparams
        self.dp = dparams
        self.map = torque_map
        self.throttle_max_deg = throttle_max_deg
        self.integral_m = 0.0

    def reset(self) -> None:
        self.integral_m = 0.0

    # --- speed loop ---------------------------------------------------------------------------
    def reference(self, time_s: float) -> tuple[float, float]:
        """(previewed target speed [m/s], target acceleration [m/s^2])."""
        tp = time_s + self.dp.preview_s
        return self.cycle.speed_at(tp), self.cycle.acceleration_at(tp)

    def demanded_accel(self, time_s: float, v_mps: float) -> tuple[float, float]:
        """(a_cmd [m/s^2], speed error [m/s]) from the previewing PI."""
        v_ref, a_ff = self.reference(time_s)
        e = v_ref - v_mps
        return a_ff + self.dp.kp_1_s * e + self.dp.ki_1_s2 * self.integral_m, e

    def integrate(self, error_mps: float, dt_s: float, pedals: Pedals) -> None:
        """Update the integral after the pedals are known (conditional integration)."""
        if (error_mps > 0.0 and pedals.saturated_high) or (error_mps < 0.0 and pedals.saturated_low):
            return
        self.integral_m += error_mps * dt_s
        # keep the integral a trim, not a state that can drive the vehicle on its own
        lim = 2.0 / max(self.dp.ki_1_s2, 1e-9)
        self.integral_m = min(max(self.integral_m, -lim), lim)

    # --- pedal laws ---------------------------------------------------------------------------
    def locked(self, a_cmd: float, v_mps: float, gear: int, omega_rad_s: float,
               closed_torque_nm: Optional[float] = None) -> Pedals:
        """Throttle and brake with the clutch locked in ``gear``. ``closed_torque_nm``: the engine braking
        torque felt at closed throttle on the previous step (measured), used instead of the map's
        closed-throttle torque so that the brake does not lean on the integral (which would over-brake
        once the clutch opens)."""
        vp, veh = self.vp, self.vehicle
        n, eta, r = vp.total_ratio(gear), vp.total_efficiency(gear), vp.tire_radius_m
        # engine inertia accelerates with the vehicle: include it in the demanded force
        m_eq = veh.equivalent_mass_kg + vp.engine_inertia_kg_m2 * n * n / (r * r * eta)
        f_req = m_eq * a_cmd + veh.road_load_n(v_mps)
        t_req = f_req * r / (eta * n) if f_req >= 0.0 else f_req * r * eta / n
        t_min, t_max = self.map.torque_range(omega_rad_s)
        if closed_torque_nm is not None:
            t_min = closed_torque_nm
        if t_req >= t_min:
            thr = min(self.map.throttle_for(t_req, omega_rad_s), self.throttle_max_deg)
            return Pedals(thr, 0.0, saturated_high=t_req >= t_max)
        # overrun beyond engine braking: close the throttle and brake the rest at the wheels
        brake = (t_min - t_req) * n / (r * eta)
        return Pedals(float(self.map.throttles_deg[0]), brake)

    def open(self, a_cmd: float, v_mps: float) -> Pedals:
        """Clutch open: idle throttle, service brake only."""
        veh = self.vehicle
        f_req = veh.equivalent_mass_kg * a_cmd + veh.road_load_n(v_mps)
        if f_req >= 0.0:
            return Pedals(self.dp.idle_throttle_deg, 0.0, saturated_high=True)
        if v_mps <= 1e-6:
            return Pedals(self.dp.idle_throttle_deg, 0.0, saturated_low=True)
        return Pedals(self.dp.idle_throttle_deg, -f_req)

    def _engine_speed_throttle(self, torque_out_nm: float, omega_target: float, omega_rad_s: float) -> float:
        t_b = torque_out_nm + self.vp.engine_inertia_kg_m2 * ENGINE_SPEED_GAIN_1_S * (omega_target - omega_rad_s)
        return min(self.map.throttle_for(t_b, omega_rad_s), self.throttle_max_deg)

    def launch(self, a_cmd: float, v_mps: float, gear: int, omega_rad_s: float) -> Pedals:
        """Slipping clutch at launch (or when the engine would lug): clutch torque from the speed loop,
        throttle holds the launch engine speed (or the input-shaft speed if higher)."""
        vp, veh = self.vp, self.vehicle
        n, eta, r = vp.total_ratio(gear), vp.total_efficiency(gear), vp.tire_radius_m
        f_req = veh.equivalent_mass_kg * a_cmd + veh.road_load_n(v_mps)
        t_cl = min(max(f_req * r / (eta * n), 0.0), self.dp.clutch_max_torque_nm)
        # a driver eases the clutch when the engine bogs down: full torque only near the launch speed
        w_lo = 0.8 * vp.idle_speed_rad_s
        t_cl *= min(max((omega_rad_s - w_lo) / max(self.dp.launch_speed_rad_s - w_lo, 1.0), 0.0), 1.0)
        omega_in = veh.engine_speed_for(v_mps, gear)
        omega_t = max(self.dp.launch_speed_rad_s, omega_in + 2.0 * self.dp.lock_slip_rad_s)
        thr = self._engine_speed_throttle(t_cl, omega_t, omega_rad_s)
        brake = 0.0
        if f_req < 0.0 and v_mps > 1e-6:
            brake = -f_req
        return Pedals(thr, brake, clutch_torque_nm=t_cl,
                      saturated_high=t_cl >= self.dp.clutch_max_torque_nm, saturated_low=v_mps <= 1e-6)

    def engage(self, v_mps: float, gear: int, omega_rad_s: float) -> Pedals:
        """Re-engagement after a gear change: clutch torque proportional to the slip, throttle matches
        the engine to the input shaft."""
        omega_in = self.vehicle.engine_speed_for(v_mps, gear)
        slip = omega_rad_s - omega_in
        cap = self.dp.engage_torque_nm
        t_cl = min(max(ENGAGE_GAIN_NM_S * slip, -cap), cap)
        thr = self._engine_speed_throttle(t_cl, omega_in, omega_rad_s)
        return Pedals(thr, 0.0, clutch_torque_nm=t_cl, saturated_high=True, saturated_low=True)
