"""How the MAF reading changes with the manifold pressure while the throttle is held (for the air prediction).

Compressible orifice flow (thesis Eqs 3.4-3.5; Heywood App. C): mdot = C_d A p0 / sqrt(R T0) Psi(p / p0) with

    Psi(pr) = sqrt(2k/(k-1) (pr^(2/k) - pr^((k+1)/k)))  above the critical ratio (2/(k+1))^(k/(k-1)), else choked

For a held throttle, mdot(p) = MAF_now Psi(p/p0) / Psi(p_now/p0): the relative slope needs only Psi and the
ambient pressure (a design value here: the bench's sensors carry no barometer). Psi is made linear to zero over
the last ``pr_linear``..1 of the ratio, where its slope is infinite (no flow when p reaches ambient).
"""
from __future__ import annotations

import math

KAPPA = 1.4
PR_CRIT = (2.0 / (KAPPA + 1.0)) ** (KAPPA / (KAPPA - 1.0))


def psi(pr: float, pr_linear: float = 0.98) -> float:
    """Flow function [-] of the pressure ratio downstream/upstream."""
    if pr >= 1.0:
        return 0.0
    if pr > pr_linear:
        return psi(pr_linear, pr_linear) * (1.0 - pr) / (1.0 - pr_linear)
    pr = max(pr, PR_CRIT)
    k = KAPPA
    return math.sqrt(2.0 * k / (k - 1.0) * (pr ** (2.0 / k) - pr ** ((k + 1.0) / k)))


def relative_slope_per_pa(p_pa: float, p_amb_pa: float, dp_pa: float = 100.0) -> float:
    """d ln(mdot) / dp [1/Pa] of the held-throttle flow at ``p_pa`` (<= 0; 0 when choked or at ambient)."""
    s0 = psi(p_pa / p_amb_pa)
    if s0 <= 0.0:
        return 0.0
    return (psi((p_pa + dp_pa) / p_amb_pa) - s0) / (dp_pa * s0)
