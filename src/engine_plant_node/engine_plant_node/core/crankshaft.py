"""Crankshaft rotational dynamics (Eqs 3.43-3.46) and the dyno load modes."""
from numba import njit

MODE_TORQUE = 0    # dyno applies a load torque
MODE_SPEED = 1     # dyno holds the speed; brake torque is the output (thesis 4.6.2.2)
MODE_VEHICLE = 2   # vehicle model: load torque + reflected inertia, clutch


@njit(cache=True)
def crank_step(omega_rad_s, t_brake_nm, mode, load_nm, speed_sp_rad_s, j_extra, clutch_closed,
               i_eff, a_dyno, omega_max, dt_s):
    """Advance crank speed one step (explicit Euler on Eq 3.43); returns (omega_new, applied load torque [N m]).

    Speed mode: the dyno's speed loop pulls omega to the set point (a_dyno = exp(-dt/tau_dyno)), and the load
    torque it absorbs is T_brake - I_eff domega/dt. The integrator is limited to [0, omega_max] (Fig 4.14).
    """
    if mode == MODE_SPEED:
        w = omega_rad_s + (speed_sp_rad_s - omega_rad_s) * (1.0 - a_dyno)
        w = min(max(w, 0.0), omega_max)
        return w, t_brake_nm - i_eff * (w - omega_rad_s) / dt_s
    j = i_eff
    t_load = load_nm
    if mode == MODE_VEHICLE:
        if clutch_closed:
            j = i_eff + j_extra
        else:
            t_load = 0.0
    w = omega_rad_s + dt_s * (t_brake_nm - t_load) / j
    return min(max(w, 0.0), omega_max), t_load
