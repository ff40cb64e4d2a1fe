"""Transient fuel: the exact discrete inverse of the X-tau wall film with map-scheduled X and tau.

Film (thesis Eqs 3.22-3.23): dm/dt = X u - m / tau, cylinder fuel f = (1 - X) u + m / tau. For an injector command
u held over a step dt (the ECU's zero-order hold), with a = exp(-dt / tau):

    m[k+1] = a m[k] + X tau (1 - a) u[k]                      (exact)
    f[k]   = u[k] - (m[k+1] - m[k]) / dt                      (mean cylinder fuel over the step: mass balance)
    => u   = (F - m (1 - a) / dt) / (1 - X tau (1 - a) / dt)   gives f = F exactly

X and tau are looked up at (N, p) every step (the calibration's kappa and tau maps); the same X, tau are used for
the command and for the estimate's advance, so a film that really has those values is cancelled exactly. The
estimate always advances with the command actually applied (after the injector clamp, in track and in coast),
so a fuel cut empties it and the resume re-wets it. The injector cannot remove fuel: the least cylinder fuel
this step is the evaporation alone, ``zero_injection_fuel_kg_s`` (f with u = 0).
"""
from __future__ import annotations

import math


class FilmInverse:
    """ECU wall-film estimate and its inverse (see the module docstring)."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.m_kg = 0.0
        self.initialised = False
        self._coef = (1.0, 0.0, 0.0, 0.0)   # (a, X tau (1-a), c, e) of the current step

    def set_point(self, x: float, tau_s: float, dt_s: float) -> None:
        """X, tau for this step (from the maps) and the step length [s]."""
        a = math.exp(-dt_s / tau_s)
        g = x * tau_s * (1.0 - a)
        self._coef = (a, g, g / dt_s, (1.0 - a) / dt_s)

    def init_steady(self, f_cyl_kg_s: float) -> None:
        """Start at the steady film for a cylinder fuel (steady: u = f, m = X tau u)."""
        a, g, _, e = self._coef
        self.m_kg = g / (1.0 - a) * max(f_cyl_kg_s, 0.0) if a < 1.0 else 0.0
        self.initialised = True

    def command(self, f_cyl_kg_s: float) -> float:
        """Unclamped injector command [kg/s] that puts ``f_cyl_kg_s`` into the cylinders this step."""
        _, _, c, e = self._coef
        return (f_cyl_kg_s - self.m_kg * e) / (1.0 - c)

    def cylinder_fuel(self, u_kg_s: float) -> float:
        """Modelled mean cylinder fuel this step for command ``u`` [kg/s] (no state change)."""
        _, _, c, e = self._coef
        return (1.0 - c) * u_kg_s + self.m_kg * e

    def zero_injection_fuel_kg_s(self) -> float:
        """Cylinder fuel with the injector closed: the film's evaporation alone [kg/s]."""
        return self.m_kg * self._coef[3]

    def advance(self, u_kg_s: float) -> float:
        """Advance the estimate with the applied command; returns the modelled cylinder fuel [kg/s]."""
        f = self.cylinder_fuel(u_kg_s)
        a, g, _, _ = self._coef
        self.m_kg = a * self.m_kg + g * u_kg_s
        return f
