"""Wall-wetting X-tau fuel film (Eqs 3.22-3.23)."""
import math

from numba import njit


@njit(cache=True)
def film_decay(dt_s, tau_s):
    """exp(-dt/tau): per-step decay of the film (computed once per kernel call)."""
    return math.exp(-dt_s / tau_s)


@njit(cache=True)
def film_step(m_film_kg, mdot_inj_kg_s, dt_s, kappa, tau_s, a):
    """Advance the film one step; returns (new film mass [kg], mean cylinder fuel flow over the step [kg/s]).
    ``a`` = film_decay(dt_s, tau_s).

    dm/dt = kappa mdot_inj - m/tau (Eq 3.23) is solved exactly for an input held over the step; the cylinder
    flow (1-kappa) mdot_inj + m/tau (Eq 3.22) is taken as injected minus film growth, so fuel mass is conserved
    to rounding.
    """
    m_new = m_film_kg * a + kappa * mdot_inj_kg_s * tau_s * (1.0 - a)
    return m_new, mdot_inj_kg_s - (m_new - m_film_kg) / dt_s
