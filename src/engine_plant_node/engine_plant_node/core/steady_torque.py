"""Algebraic steady-state operating points (no time integration): what a dyno reads once everything settled."""
from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from . import layout as L
from .manifold import RAD_S_TO_RPM, air_charge_kg, port_flow_kg_s
from .steady import manifold_equilibrium_pa
from .torque import afr_influence, friction_torque_nm, ideal_torque_nm, spark_influence


def steady_brake_torque_nm(P: np.ndarray, speed_rpm: float, throttle_deg: float, lam: float = 1.0) -> float:
    """Brake torque at MBT with settled manifold, film and delays [N m] (Eqs 3.31-3.40 at equilibrium)."""
    omega = speed_rpm / RAD_S_TO_RPM
    p = manifold_equilibrium_pa(P, omega, throttle_deg)
    m_g = air_charge_kg(p, speed_rpm, P) * 1e3
    n = speed_rpm * 1e-3
    return (ideal_torque_nm(n, m_g, P) * spark_influence(0.0, P) * afr_influence(lam, P)
            - friction_torque_nm(n, m_g, P))


def steady_point(P: np.ndarray, speed_rpm: float, throttle_deg: float) -> dict:
    """Manifold pressure [Pa], port air flow [kg/s], air charge [kg] and brake torque [N m] at a settled point."""
    omega = speed_rpm / RAD_S_TO_RPM
    p = manifold_equilibrium_pa(P, omega, throttle_deg)
    return {"p_man_pa": p, "mdot_air_kg_s": port_flow_kg_s(p, omega, P),
            "m_air_cyl_kg": air_charge_kg(p, speed_rpm, P),
            "torque_brake_nm": steady_brake_torque_nm(P, speed_rpm, throttle_deg)}


def steady_speed_rpm(P: np.ndarray, throttle_deg: float, load_nm: float = 0.0, lo_rpm: float = 400.0,
                     hi_rpm: float = 6000.0) -> float:
    """Speed where brake torque equals ``load_nm`` at this throttle on the stable (falling-torque) branch [rpm].

    The torque peak is located on a 50 rpm grid, then the crossing above it is solved (brentq). Returns hi_rpm when the
    engine out-pulls the load everywhere; raises ValueError when the load exceeds the torque at every speed.
    """
    f = lambda n: steady_brake_torque_nm(P, n, throttle_deg) - load_nm  # noqa: E731
    grid = np.arange(lo_rpm, hi_rpm + 1.0, 50.0)
    vals = np.array([f(n) for n in grid])
    i = int(np.argmax(vals))
    if vals[i] < 0.0:
        raise ValueError(f"initial_load_nm: {load_nm} N m exceeds the steady torque at {throttle_deg} deg "
                         f"({load_nm + vals[i]:.1f} N m at best)")
    if vals[-1] >= 0.0:
        return hi_rpm
    return brentq(f, float(grid[i]), float(grid[-1]), xtol=1e-6)


def no_load_speed_rpm(P: np.ndarray, throttle_deg: float, lo_rpm: float = 400.0, hi_rpm: float = 6000.0) -> float:
    """Speed where brake torque is zero at this throttle (unloaded steady state)."""
    return steady_speed_rpm(P, throttle_deg, 0.0, lo_rpm, hi_rpm)


def max_vol_eff(P: np.ndarray) -> float:
    """Largest eta_vol over speed at ambient manifold pressure (must stay <= 1)."""
    p = P[L.P_P_AMB]
    from .manifold import normalised_air_charge_pa
    return max(normalised_air_charge_pa(p, n, P) / p for n in np.linspace(500.0, 7000.0, 131))


__all__ = ["steady_brake_torque_nm", "steady_point", "steady_speed_rpm", "no_load_speed_rpm", "max_vol_eff"]
