"""Intake manifold filling/emptying (Eq 3.13) and speed-density port flow (Eqs 3.14-3.16)."""
import math

from numba import njit

from .layout import (P_N_CYL, P_R_AIR, P_S_M0, P_T_MAN, P_V_D, P_V_MAN, P_VE_CH, P_VE_CL, P_VE_MIN, P_VE_PK,
                     P_VE_PK_RPM, P_Y_M0)

RAD_S_TO_RPM = 30.0 / math.pi


@njit(cache=True)
def ve_speed_factor(speed_rpm, P):
    """Gas-dynamic speed factor phi(N) of volumetric efficiency [-].

    Eqs 3.19-3.20 are quasi-static (no speed term); intake tuning and valve timing (IVC 53 deg ABDC: backflow at
    low speed, ram charging near the tuned speed) are represented by an asymmetric parabola around the tuned
    speed, floored at ve_factor_min.
    """
    dn = (speed_rpm - P[P_VE_PK_RPM]) * 1e-3
    c = P[P_VE_CL] if dn < 0.0 else P[P_VE_CH]
    return max(P[P_VE_PK] - c * dn * dn, P[P_VE_MIN])


@njit(cache=True)
def normalised_air_charge_pa(p_man_pa, speed_rpm, P):
    """eta_vol * p_man [Pa] = phi(N) (s_m p_man - y_m), Eqs 3.15-3.16; never negative."""
    return max(ve_speed_factor(speed_rpm, P) * (P[P_S_M0] * p_man_pa - P[P_Y_M0]), 0.0)


@njit(cache=True)
def air_charge_kg(p_man_pa, speed_rpm, P):
    """Air mass per cylinder per cycle [kg] = eta_vol p_man (V_d / n_cyl) / (R T_m)."""
    return normalised_air_charge_pa(p_man_pa, speed_rpm, P) * P[P_V_D] / (P[P_N_CYL] * P[P_R_AIR] * P[P_T_MAN])


@njit(cache=True)
def port_flow_kg_s(p_man_pa, omega_rad_s, P):
    """Speed-density port air flow, Eq 3.14 [kg/s]: V_D eta_vol p_man N / (120 R T_m)."""
    n_rpm = omega_rad_s * RAD_S_TO_RPM
    return P[P_V_D] * normalised_air_charge_pa(p_man_pa, n_rpm, P) * n_rpm / (120.0 * P[P_R_AIR] * P[P_T_MAN])


@njit(cache=True)
def manifold_dpdt_pa_s(mdot_in_kg_s, mdot_out_kg_s, P):
    """Isothermal manifold pressure derivative, Eq 3.13 [Pa/s]."""
    return P[P_R_AIR] * P[P_T_MAN] / P[P_V_MAN] * (mdot_in_kg_s - mdot_out_kg_s)
