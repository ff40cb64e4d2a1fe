"""In-cylinder lambda and the exhaust lambda sensor (Eq 3.49: crank-angle transport delay + sensor lag)."""
import math

from numba import njit

LAMBDA_CAP = 10.0   # stands for 'no fuel' (fuel cut) so the state stays finite
LAMBDA_FLOOR = 0.1


@njit(cache=True)
def cylinder_lambda(mdot_air_kg_s, mdot_fuel_kg_s, afr_stoich):
    """lambda = (m_air / m_fuel) / AFR_s [-], bounded to [0.1, 10]."""
    if mdot_fuel_kg_s <= mdot_air_kg_s / (afr_stoich * LAMBDA_CAP):
        return LAMBDA_CAP
    return max(mdot_air_kg_s / (mdot_fuel_kg_s * afr_stoich), LAMBDA_FLOOR)


@njit(cache=True)
def sensor_decay(dt_s, tau_s):
    """exp(-dt/tau) of the sensor lag (0 for an ideal sensor); computed once per kernel call."""
    return 0.0 if tau_s <= 0.0 else math.exp(-dt_s / tau_s)


@njit(cache=True)
def sensor_lag(lag_state, lam_delayed, a):
    """First-order sensor response, exact for an input held over the step; ``a`` = sensor_decay(dt, tau)."""
    return lag_state * a + lam_delayed * (1.0 - a)


@njit(cache=True)
def sensor_reading(lag_state, lam_min, lam_max):
    """Reading clipped to the sensor range (thesis: 0.8-1.3)."""
    return min(max(lag_state, lam_min), lam_max)
