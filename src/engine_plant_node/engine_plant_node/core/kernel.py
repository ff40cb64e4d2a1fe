"""One physics step of the 4G64 mean-value model, composed in signal-flow order (thesis Fig 2.7 / Fig 4.2):
throttle -> manifold -> port flow -> fuel film -> torque (delayed) -> crankshaft -> exhaust / lambda sensor.

Integration: explicit Euler for manifold pressure and crank speed, exact zero-order-hold solutions for the fuel
film and the sensor lag, at a fixed step (1 ms by default). All state is in the arrays passed in; no globals.
"""
import math

import numpy as np
from numba import njit

from .crankshaft import crank_step
from .delays import delay_steps, read_delayed
from .fuel_film import film_decay, film_step
from .lambda_sensor import cylinder_lambda, sensor_decay, sensor_lag, sensor_reading, sensor_transport_s
from .layout import (B_IAF, B_ISA, B_LAMBDA, B_TFP, B_TIDEAL, FLAG_CHOKED, FLAG_FUEL_CUT, FLAG_IDLE_FLOOR,
                     FLAG_INPUT_CLAMPED, FLAG_MISFIRE, FLAG_REV_LIMIT, FLAG_SENSOR_SATURATED, FLAG_STALL, O_AFRCYL, O_FILM,
                     O_FLAGS, O_FUEL_CMD, O_LAMCYL, O_LAMSENS, O_MAC, O_MDOT_CYL, O_MDOT_INJ, O_MDOT_MISFIRE, O_MDOT_PORT,
                     O_MDOT_TH, O_OMEGA, O_PMAN, O_SPARK, O_TBRAKE, O_TFRIC, O_THROTTLE, O_TIME, O_TIND, O_TLOAD,
                     P_AFR_S, P_D_AF, P_D_FP, P_D_LAM, P_D_MBT, P_D_MIN_RPM,
                     P_D_SA, P_DYNO_TAU, P_FUEL_MAX, P_GOV_FLOW, P_GOV_KI, P_GOV_KP, P_GOV_ON, P_I_EFF, P_IAC_AREA,
                     P_IDLE_AREA, P_IDLE_RPM, P_J_LIM, P_KAPPA, P_KAPPA_F, P_LAM_MAX, P_LAM_MIN, P_P_AMB, P_PR_CRIT,
                     P_PR_LIN, P_PROTECT_HYST, P_PROTECT_RPM, P_R_AIR, P_RESTART_RPM, P_STALL_RPM, P_T_LIM, P_TAU_F, P_TAU_SENS,
                     P_T_AMB, P_THETA_MAX, P_W_MAX, S_FILM, S_GOV, S_INT_CYL, S_INT_INJ, S_INT_PORT, S_INT_TH, S_LAMLAG,
                     S_OMEGA, S_PMAN, S_PROTECT, S_STALL, S_STEPS, S_TIME, S_WORK, U_CLUTCH, U_FUEL, U_JEXTRA, U_LOAD, U_MODE,
                     U_AIR_LEAK, U_INJ_CLOG, U_SPARK, U_SPARK_MBT, U_SPEED_SP, U_THROTTLE)
from .manifold import RAD_S_TO_RPM, air_charge_kg, manifold_dpdt_pa_s, port_flow_kg_s
from .special_ops import iac_feedforward, idle_governor, overspeed_latch, stall_latch
from .throttle import flow_function_reg, throttle_effective_area_m2, throttle_flow_kg_s
from .torque import afr_influence, friction_torque_nm, ideal_torque_nm, mbt_deg, misfire_fuel_kg_s, spark_influence

P_MAN_MIN_PA = 1000.0
SPARK_MIN_DEG = -20.0
SPARK_MAX_DEG = 60.0


@njit(cache=True)
def _clamp(x, lo, hi):
    return min(max(x, lo), hi)


@njit(cache=True)
def leak_flow_kg_s(area_m2, p_man_pa, P):
    """Unmetered air through a leak of effective area C_d A from ambient into the manifold [kg/s]: the throttle's
    isentropic orifice flow (Eqs 3.1-3.4) without the bypass; 0 for no leak (faults.py, air_leak)."""
    if area_m2 <= 0.0:
        return 0.0
    pr = min(p_man_pa / P[P_P_AMB], 1.0)
    return area_m2 * P[P_P_AMB] / math.sqrt(P[P_R_AIR] * P[P_T_AMB]) * flow_function_reg(pr, P[P_KAPPA], P[P_PR_LIN])


@njit(cache=True)
def engine_step(X, B, head, U, P, dt_s, O, plate_area, a_film, a_sens, a_dyno):
    """Advance one engine (state row X, delay buffer B[channel, sample]) by dt_s; write outputs into O.

    ``head`` is the buffer slot that receives this step's samples. Inputs outside their ranges are clamped and
    flagged (FLAG_INPUT_CLAMPED); NaN/inf are rejected before this kernel by the Python wrappers. The last four
    arguments are invariants of a kernel call (effective plate area C_d*A of the held throttle, exp(-dt/tau) factors).
    """
    flags = 0
    # ---- inputs (clamped to physical ranges) ----
    theta = _clamp(U[U_THROTTLE], 0.0, P[P_THETA_MAX])
    fuel_cmd = _clamp(U[U_FUEL], 0.0, P[P_FUEL_MAX])
    load = _clamp(U[U_LOAD], -P[P_T_LIM], P[P_T_LIM])
    w_sp = _clamp(U[U_SPEED_SP], 0.0, P[P_W_MAX])
    j_extra = _clamp(U[U_JEXTRA], 0.0, P[P_J_LIM])
    spark_in = _clamp(U[U_SPARK], SPARK_MIN_DEG, SPARK_MAX_DEG)
    mode = 0
    if U[U_MODE] == 1.0:
        mode = 1
    elif U[U_MODE] == 2.0:
        mode = 2
    elif U[U_MODE] != 0.0:      # unknown mode: torque mode, flagged (never an int cast of garbage)
        flags |= FLAG_INPUT_CLAMPED
    if (theta != U[U_THROTTLE] or fuel_cmd != U[U_FUEL] or load != U[U_LOAD] or w_sp != U[U_SPEED_SP]
            or j_extra != U[U_JEXTRA] or (U[U_SPARK_MBT] == 0.0 and spark_in != U[U_SPARK])):
        flags |= FLAG_INPUT_CLAMPED
    clutch = U[U_CLUTCH] != 0.0

    omega = X[S_OMEGA]
    p_man = X[S_PMAN]
    n_rpm = omega * RAD_S_TO_RPM
    n_krpm = n_rpm * 1e-3

    # ---- special operation latches (Fig 4.22); overrun cut and rev limiter are the ECU's, not here ----
    stalled = stall_latch(X[S_STALL], n_rpm, P[P_STALL_RPM], P[P_RESTART_RPM])
    protect = overspeed_latch(X[S_PROTECT], n_rpm, P[P_PROTECT_RPM], P[P_PROTECT_HYST])
    gov_int, iac_trim, iac = 0.0, 0.0, 0.0
    if P[P_GOV_ON] != 0.0:      # the ECU's idle-air valve, modelled here (off when a real ECU drives the engine)
        gov_int, iac_trim = idle_governor(X[S_GOV], n_rpm, P[P_IDLE_RPM], P[P_GOV_KP], P[P_GOV_KI],
                                          stalled > 0.5, dt_s)
        iac = iac_trim
        if stalled < 0.5:
            iac = min(iac + iac_feedforward(plate_area, P[P_IDLE_AREA], P[P_IAC_AREA]), 1.0)
    mdot_inj = fuel_cmd
    if U[U_INJ_CLOG] != 0.0:    # fault injection: a clogged injector delivers less than commanded
        mdot_inj = fuel_cmd * (1.0 - _clamp(U[U_INJ_CLOG], 0.0, 1.0))
    if stalled > 0.5 or protect > 0.5:
        mdot_inj = 0.0

    # ---- air path: throttle (Eqs 3.1-3.9) -> manifold (3.13) -> port (3.14-3.16) ----
    mdot_th = throttle_flow_kg_s(plate_area, p_man, iac, P[P_GOV_FLOW], P)
    mdot_leak = leak_flow_kg_s(U[U_AIR_LEAK], p_man, P)     # fault injection, downstream of the MAF
    mdot_port = port_flow_kg_s(p_man, omega, P)
    m_ac_kg = air_charge_kg(p_man, n_rpm, P)
    if p_man / P[P_P_AMB] <= P[P_PR_CRIT]:
        flags |= FLAG_CHOKED

    # ---- fuel path: X-tau film (Eqs 3.22-3.23) ----
    film_new, mdot_cyl = film_step(X[S_FILM], mdot_inj, dt_s, P[P_KAPPA_F], P[P_TAU_F], a_film)
    lam_cyl = cylinder_lambda(mdot_port, mdot_cyl, P[P_AFR_S])
    # misfire: a charge beyond the flammability limits (or a stalled engine) does not burn; its fuel leaves
    # with the air as unburned HC (the exhaust AFR is the mixture's: lam_cyl * AFR_s)
    mdot_misfire = misfire_fuel_kg_s(mdot_cyl, lam_cyl, stalled > 0.5, P)
    if mdot_misfire > 0.0:
        flags |= FLAG_MISFIRE

    # ---- torque production samples (Eqs 3.33-3.40) into the delay buffers ----
    m_ac_g = m_ac_kg * 1e3
    mbt = mbt_deg(n_krpm, m_ac_g, lam_cyl, P)
    spark = mbt if U[U_SPARK_MBT] != 0.0 else spark_in
    B[B_TIDEAL, head] = ideal_torque_nm(n_krpm, m_ac_g, P)
    B[B_ISA, head] = spark_influence(mbt - spark, P)
    B[B_IAF, head] = afr_influence(lam_cyl, P)
    B[B_LAMBDA, head] = lam_cyl
    B[B_TFP, head] = friction_torque_nm(n_krpm, m_ac_g, P)

    # ---- delayed torque, Eqs 3.47-3.48 ----
    dmin = P[P_D_MIN_RPM]
    t_ideal = read_delayed(B, B_TIDEAL, head, delay_steps(P[P_D_MBT], n_rpm, dmin, dt_s))
    i_sa = read_delayed(B, B_ISA, head, delay_steps(P[P_D_SA], n_rpm, dmin, dt_s))
    i_af = read_delayed(B, B_IAF, head, delay_steps(P[P_D_AF], n_rpm, dmin, dt_s))
    t_fp = read_delayed(B, B_TFP, head, delay_steps(P[P_D_FP], n_rpm, dmin, dt_s))
    t_ind = 0.0 if stalled > 0.5 else t_ideal * i_sa * i_af
    t_brake = t_ind - t_fp

    # ---- crankshaft (Eqs 3.43-3.46) with the dyno / vehicle load ----
    omega_new, t_load = crank_step(omega, t_brake, mode, load, w_sp, j_extra, clutch, P[P_I_EFF],
                                   a_dyno, P[P_W_MAX], dt_s)

    # ---- manifold pressure (Eq 3.13), explicit Euler ----
    mdot_in = mdot_th if mdot_leak == 0.0 else mdot_th + mdot_leak
    p_new = _clamp(p_man + dt_s * manifold_dpdt_pa_s(mdot_in, mdot_port, P), P_MAN_MIN_PA, P[P_P_AMB])

    # ---- exhaust lambda sensor, Eq 3.49: transport delay, first-order response, range (afr_hil_common model) ----
    lam_del = read_delayed(B, B_LAMBDA, head, sensor_transport_s(P[P_D_LAM], n_rpm, dmin) / dt_s)
    lag_new = sensor_lag(X[S_LAMLAG], lam_del, a_sens)
    lam_sens = sensor_reading(lag_new, P[P_LAM_MIN], P[P_LAM_MAX])
    if lam_sens != lag_new:
        flags |= FLAG_SENSOR_SATURATED

    # ---- bookkeeping ----
    X[S_INT_TH] += mdot_in * dt_s      # all air into the manifold (throttle + bypass + a leak)
    X[S_INT_PORT] += mdot_port * dt_s
    X[S_INT_INJ] += mdot_inj * dt_s
    X[S_INT_CYL] += mdot_cyl * dt_s
    X[S_WORK] += t_brake * 0.5 * (omega + omega_new) * dt_s    # trapezoid: closes the kinetic-energy audit
    X[S_OMEGA] = omega_new
    X[S_PMAN] = p_new
    X[S_FILM] = film_new
    X[S_LAMLAG] = lag_new
    X[S_GOV] = gov_int
    X[S_PROTECT] = protect
    X[S_STALL] = 1.0 if omega_new <= 0.0 else stalled    # a crank at standstill is stalled
    X[S_TIME] += dt_s
    X[S_STEPS] += 1.0

    if iac_trim > 0.0:
        flags |= FLAG_IDLE_FLOOR
    if fuel_cmd == 0.0 and stalled < 0.5:      # observed: the ECU cut the fuel (a running engine, no command)
        flags |= FLAG_FUEL_CUT
    if protect > 0.5:
        flags |= FLAG_REV_LIMIT
    if X[S_STALL] > 0.5:
        flags |= FLAG_STALL

    O[O_OMEGA] = omega_new
    O[O_PMAN] = p_new
    O[O_MDOT_TH] = mdot_th
    O[O_MDOT_PORT] = mdot_port
    O[O_MDOT_INJ] = mdot_inj
    O[O_MDOT_CYL] = mdot_cyl
    O[O_FILM] = film_new
    O[O_MAC] = m_ac_kg
    O[O_TBRAKE] = t_brake
    O[O_TIND] = t_ind
    O[O_TFRIC] = t_fp
    O[O_TLOAD] = t_load
    O[O_SPARK] = spark
    O[O_LAMCYL] = lam_cyl
    O[O_AFRCYL] = lam_cyl * P[P_AFR_S]
    O[O_LAMSENS] = lam_sens
    O[O_FLAGS] = flags
    O[O_THROTTLE] = theta
    O[O_FUEL_CMD] = fuel_cmd
    O[O_TIME] = X[S_TIME]
    O[O_MDOT_MISFIRE] = mdot_misfire


@njit(cache=True)
def run_batch(X, B, head, U, P, dt_s, n_steps, O):
    """Advance N engines (rows of X, U, O; B[N, channel, sample]) by n_steps with inputs held; returns new head.

    The same scalar kernel runs for every row, so a batch gives the same numbers as N single runs.
    """
    n_buf = B.shape[2]
    n_eng = X.shape[0]
    a_film = film_decay(dt_s, P[P_TAU_F])
    a_sens = sensor_decay(dt_s, P[P_TAU_SENS])
    a_dyno = math.exp(-dt_s / P[P_DYNO_TAU])
    areas = np.empty(n_eng)
    for r in range(n_eng):   # the throttle is held over the call: its effective area once per engine
        areas[r] = throttle_effective_area_m2(_clamp(U[r, U_THROTTLE], 0.0, P[P_THETA_MAX]), P)
    h = head
    for _ in range(n_steps):
        h = (h + 1) % n_buf
        for r in range(n_eng):
            engine_step(X[r], B[r], h, U[r], P, dt_s, O[r], areas[r], a_film, a_sens, a_dyno)
    return h
