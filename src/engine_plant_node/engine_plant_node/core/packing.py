"""The packed float64 parameter vector the numba kernels read (``P[P_CD]`` etc., see :mod:`.layout`).

The dataclasses of :mod:`.params` are where names, units and validation live; this module only flattens them
(SI units, crank-angle delays in deg, speeds in rpm except the integrator ceiling in rad/s).
"""
from __future__ import annotations

import math

import numpy as np

N_TC_MAX = 16     # most knots of the throttle characteristic TC(theta) (Eq 3.6) the packed vector holds

# Index names are module constants so the kernels read P[P_CD] etc.
_PACK_ORDER = [
    "p_amb", "t_amb", "r_air", "kappa",
    "cd", "bore", "shaft", "theta0", "theta_max", "byp_flow", "byp_t", "byp_p", "pr_lin",
    "v_man", "t_man", "v_d", "n_cyl", "s_m0", "y_m0", "ve_pk_rpm", "ve_pk", "ve_cl", "ve_ch", "ve_min",
    "kappa_f", "tau_f", "afr_s", "fuel_max",
    "ti1", "ti2", "ti3", "ti4", "ti5", "is1", "is2", "is3", "m1", "m2", "m3", "m4", "m5",
    "ma1", "ma2", "ma3", "i1", "i2", "i3", "fp1", "fp2", "fp3", "fp4", "fp5", "lam_burn_min", "lam_burn_max",
    "d_mbt", "d_sa", "d_af", "d_fp", "d_lam", "tau_sens", "d_min_rpm",
    "i_eff", "w_max", "dyno_tau",
    "lam_min", "lam_max",
    "idle_rpm", "idle_thr", "gov_kp", "gov_ki", "gov_flow", "gov_on", "protect_rpm", "protect_hyst",
    # two freed slots (overrun cut and rev limiter moved to the ECU): the indices after them must not move,
    # because numba's cache bakes them into kernels of other modules and only re-compiles on their own edits
    "free_0", "free_1",
    "stall_rpm", "restart_rpm",
    "t_lim", "j_lim",
    # derived invariants, filled by engine.packed() (kept out of the per-step kernel)
    "pr_crit", "psi_ch", "idle_area", "iac_area",
    # throttle characteristic TC(theta), Eq 3.6: knot count, full-open plate area A(theta_max) [m^2], knots
    # (angle [deg], TC [-], PCHIP slope dTC/dtheta [1/deg]); filled by pack()
    "tc_n", "a_max",
    *[f"tc_x{j}" for j in range(N_TC_MAX)], *[f"tc_y{j}" for j in range(N_TC_MAX)],
    *[f"tc_d{j}" for j in range(N_TC_MAX)],
]
PIDX = {n: i for i, n in enumerate(_PACK_ORDER)}
N_PARAMS = len(_PACK_ORDER)


def vol_eff_constants(m, amb) -> tuple[float, float]:
    """s_m [-] and y_m [Pa] of Eq 3.16 from the quasi-static cycle analysis (Eqs 3.19-3.20, B.7-B.12).

    ``m``: ManifoldParams, ``amb``: AmbientParams. With P_ic = P_i, P_io = P_e and constant-pressure induction,
    B.7 gives eta_vol = 1/(1+dT/T_i) * [ (r + (k-1)(r-1)) / (k (r-1)) - P_e / (k (r-1) P_i) ] - overlap,
    hence s_m = (r + (k-1)(r-1)) / (k (r-1) (1+dT/T_i)) and y_m = (P_e/(k (r-1)) + overlap) / (1+dT/T_i).
    """
    r, k = m.compression_ratio, amb.kappa
    heat = 1.0 / (1.0 + m.delta_t_intake_k / m.t_man_k)
    s_m = heat * (r + (k - 1.0) * (r - 1.0)) / (k * (r - 1.0))
    y_m = heat * (m.p_exh_pa / (k * (r - 1.0)) + m.overlap_term_pa)
    return s_m, y_m


def tc_slopes(knots_deg, values) -> np.ndarray:
    """Knot slopes [1/deg] of the monotone PCHIP interpolant (Fritsch-Carlson, as scipy's PchipInterpolator)."""
    from scipy.interpolate import PchipInterpolator
    return np.asarray(PchipInterpolator(np.asarray(knots_deg, float), np.asarray(values, float)).derivative()(
        np.asarray(knots_deg, float)), dtype=float)


def pack(p) -> np.ndarray:
    """Flatten EngineParams ``p`` into the float64 vector the numba kernels read (derived slots left 0)."""
    from .throttle import throttle_area_m2   # lazy: throttle -> layout -> packing
    s_m0, y_m0 = vol_eff_constants(p.manifold, p.ambient)
    t, mf, fu, tq, d, c, sp = p.throttle, p.manifold, p.fuel, p.torque, p.delays, p.crankshaft, p.special
    rpm = 2.0 * math.pi / 60.0
    vals = dict(
        p_amb=p.ambient.p_amb_pa, t_amb=p.ambient.t_amb_k, r_air=p.ambient.r_air_j_kg_k, kappa=p.ambient.kappa,
        cd=t.cd, bore=t.bore_m, shaft=t.shaft_m, theta0=t.theta0_deg, theta_max=t.theta_max_deg,
        byp_flow=t.bypass_flow_kg_s, byp_t=t.bypass_t_cal_k, byp_p=t.bypass_p_cal_pa, pr_lin=t.pr_linear,
        v_man=mf.v_man_m3, t_man=mf.t_man_k, v_d=mf.v_d_m3, n_cyl=float(mf.n_cyl), s_m0=s_m0, y_m0=y_m0,
        ve_pk_rpm=mf.ve_peak_speed_rpm, ve_pk=mf.ve_peak_factor, ve_cl=mf.ve_curv_low_per_krpm2,
        ve_ch=mf.ve_curv_high_per_krpm2, ve_min=mf.ve_factor_min,
        kappa_f=fu.kappa_film, tau_f=fu.tau_film_s, afr_s=fu.afr_stoich, fuel_max=fu.fuel_max_kg_s,
        lam_burn_min=tq.lambda_burn_min, lam_burn_max=tq.lambda_burn_max,
        d_mbt=d.intake_to_torque_deg, d_sa=d.spark_to_torque_deg, d_af=d.fuel_to_torque_deg,
        d_fp=d.friction_delay_deg, d_lam=d.lambda_total_deg, tau_sens=d.sensor_tau_s,
        d_min_rpm=d.delay_min_speed_rpm,
        i_eff=c.i_eff_kg_m2, w_max=c.speed_max_rpm * rpm, dyno_tau=c.dyno_speed_tau_s,
        lam_min=p.sensor.lambda_min, lam_max=p.sensor.lambda_max,
        gov_on=1.0 if sp.idle_governor_enabled else 0.0, idle_rpm=sp.idle_floor_rpm, idle_thr=sp.idle_throttle_deg,
        gov_kp=sp.idle_gov_kp_per_rpm, gov_ki=sp.idle_gov_ki_per_rpm_s, gov_flow=sp.idle_gov_max_flow_kg_s,
        protect_rpm=sp.protection_rpm, protect_hyst=sp.protection_hyst_rpm,
        stall_rpm=sp.stall_rpm, restart_rpm=sp.restart_rpm,
        t_lim=p.load_torque_limit_nm, j_lim=p.extra_inertia_limit_kg_m2,
    )
    vals["tc_n"] = float(len(t.tc_knots_deg))
    vals["a_max"] = throttle_area_m2(t.theta_max_deg, t.bore_m, t.shaft_m, t.theta0_deg)
    for j, (x, y, d) in enumerate(zip(t.tc_knots_deg, t.tc_values, tc_slopes(t.tc_knots_deg, t.tc_values))):
        vals[f"tc_x{j}"], vals[f"tc_y{j}"], vals[f"tc_d{j}"] = x, y, d
    for prefix, coeffs in (("ti", tq.ti), ("is", tq.is_), ("m", tq.m), ("ma", tq.ma), ("i", tq.i), ("fp", tq.fp)):
        for j, v in enumerate(coeffs):
            vals[f"{prefix}{j + 1}"] = v
    out = np.zeros(N_PARAMS, dtype=np.float64)
    for n, i in PIDX.items():
        if n in vals:
            out[i] = float(vals[n])
    return out
