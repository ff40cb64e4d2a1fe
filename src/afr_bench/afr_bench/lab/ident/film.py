"""The ECU's fuel-path and lambda-sensor model and its least-squares fit to open-loop fuel steps.

Model at the control step dt (thesis Eqs 3.22-3.23, 3.49), fuel u[k] held over [t_k, t_k + dt):
- X-tau film, exact for a held input:  m+ = m e + X u tau (1 - e), e = exp(-dt / tau);
  cylinder fuel over the step = u - (m+ - m) / dt (mass conserved);
- lambda_cyl = c * air / (fuel_cyl AFR_s)  (air: the steady MAF; c: per-point steady offset, ~1);
- sensor: dead time T_d = transport_deg / (6 N), then 1 / (tau_s s + 1), exact for the piecewise-constant
  delayed input (a fractional dead time splits a step in two), so the fit sees a smooth function of T_d.
Before the window the point is assumed steady at u[0] (film and sensor at equilibrium).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from . import AFR_STOICH

LAMBDA_RANGE = (0.8, 1.3)    # sensor reading range (thesis 3.5.3); clipped samples carry no information


@dataclass(frozen=True)
class FilmPoint:
    """One open-loop fuel-step test at constant air: fuel commands and lambda readings at t_k, k = 0..n-1."""
    speed_rpm: float
    p_man_pa: float
    air_kg_s: float
    fuel_kg_s: np.ndarray
    lambda_sensor: np.ndarray
    label: str = ""


def simulate(fuel, air, speed_rpm, x, tau_s, c, transport_deg, sensor_tau_s, dt_s, afr_stoich=AFR_STOICH):
    """Sensor readings y[p, k] at t_k for P points (arrays over points, fuel (P, n)); unsaturated."""
    u = np.atleast_2d(np.asarray(fuel, float))
    P, n = u.shape
    x, tau, c, air, N = (np.broadcast_to(np.asarray(a, float), (P,)) for a in (x, tau_s, c, air, speed_rpm))
    e = np.exp(-dt_s / tau)
    m = x * u[:, 0] * tau                       # equilibrium film for u[0]
    lam = np.empty((P, n))
    for k in range(n):
        m1 = m * e + x * u[:, k] * tau * (1.0 - e)
        lam[:, k] = c * air / ((u[:, k] - (m1 - m) / dt_s) * afr_stoich)
        m = m1
    lam_pre = c * air / (u[:, 0] * afr_stoich)
    steps = transport_deg / (6.0 * N) / dt_s
    d = np.floor(steps).astype(int)
    f = steps - d
    pad = int(d.max()) + 1
    hist = np.concatenate([np.repeat(lam_pre[:, None], pad, axis=1), lam], axis=1)   # hist[:, pad + k] = lam[k]
    rows = np.arange(P)
    y = np.empty((P, n))
    y[:, 0] = lam_pre
    ts = max(float(sensor_tau_s), 1e-9)
    ea, eb = np.exp(-f * dt_s / ts), np.exp(-(1.0 - f) * dt_s / ts)
    yk = lam_pre.copy()
    for k in range(n - 1):
        a_in = hist[rows, pad + k - d - 1]
        b_in = hist[rows, pad + k - d]
        yk = (yk * ea + a_in * (1.0 - ea)) * eb + b_in * (1.0 - eb)
        y[:, k + 1] = yk
    return y


@dataclass(frozen=True)
class FilmFit:
    transport_deg: float
    sensor_tau_s: float
    x: np.ndarray            # per point
    tau_s: np.ndarray
    c: np.ndarray
    rms: float               # lambda residual rms over the fitted samples [-]
    rms_points: np.ndarray
    n_samples: int
    points: tuple            # the FilmPoints used (bad ones dropped)


def usable(points: list[FilmPoint], max_bad_fraction: float = 0.1) -> list[FilmPoint]:
    """Points with finite, positive fuel and conditions; a few non-finite lambda readings are ignored (warned:
    they carry no information, like clipped ones), more than ``max_bad_fraction`` drop the point (warned)."""
    out = []
    for p in points:
        ok = (np.isfinite(p.fuel_kg_s).all() and (p.fuel_kg_s > 0).all()
              and all(math.isfinite(v) and v > 0 for v in (p.speed_rpm, p.p_man_pa, p.air_kg_s)))
        bad = int(np.count_nonzero(~np.isfinite(p.lambda_sensor)))
        if not ok or bad > max_bad_fraction * len(p.lambda_sensor):
            warnings.warn(f"film point {p.label}: non-finite or non-positive data, dropped", RuntimeWarning,
                          stacklevel=2)
            continue
        if bad:
            warnings.warn(f"film point {p.label}: {bad} non-finite lambda reading(s) ignored", RuntimeWarning,
                          stacklevel=2)
        out.append(p)
    return out


def fit_film(points: list[FilmPoint], dt_s: float, skip_steps: int, afr_stoich: float = AFR_STOICH,
             guess=(540.0, 0.05, 0.3, 0.2)) -> FilmFit:
    """Least squares (scipy TRF, sparse Jacobian) of global transport_deg, sensor_tau_s and per-point X, tau,
    c on the lambda readings from step ``skip_steps`` on (the earlier ones let the real history settle).
    ``guess`` = (transport_deg, sensor_tau_s, X, tau_s): textbook starting values, not the answer."""
    pts = usable(points)
    if not pts:
        raise ValueError("fit_film: no usable film point")
    n = {len(p.fuel_kg_s) for p in pts} | {len(p.lambda_sensor) for p in pts}
    if len(n) != 1 or n.pop() <= skip_steps + 10:
        raise ValueError("fit_film: all points need the same number of samples (> skip_steps + 10)")
    P = len(pts)
    u = np.stack([p.fuel_kg_s for p in pts])
    ym = np.stack([p.lambda_sensor for p in pts])
    air = np.array([p.air_kg_s for p in pts])
    N = np.array([p.speed_rpm for p in pts])
    lo, hi = LAMBDA_RANGE
    mask = (ym > lo + 1e-6) & (ym < hi - 1e-6)        # False for NaN readings too
    ym = np.where(mask, ym, 0.0)
    mask[:, :skip_steps] = False
    c0 = np.ones(P)      # air from the steady MAF and the data-sheet AFR_s: no offset expected

    def unpack(th):
        return th[0], th[1], th[2:2 + P], th[2 + P:2 + 2 * P], th[2 + 2 * P:]

    def resid(th):
        td, ts, x, tau, c = unpack(th)
        y = simulate(u, air, N, x, tau, c, td, ts, dt_s, afr_stoich)
        return np.where(mask, y - ym, 0.0).ravel()

    nk = u.shape[1]
    S = lil_matrix((P * nk, 2 + 3 * P), dtype=int)
    S[:, :2] = 1
    for p in range(P):
        for col in (2 + p, 2 + P + p, 2 + 2 * P + p):
            S[p * nk:(p + 1) * nk, col] = 1
    x0 = np.concatenate([[guess[0], guess[1]], np.full(P, guess[2]), np.full(P, guess[3]), c0])
    lb = np.concatenate([[0.0, 1e-3], np.zeros(P), np.full(P, 0.01), np.full(P, 0.5)])
    ub = np.concatenate([[3000.0, 1.0], np.full(P, 0.95), np.full(P, 5.0), np.full(P, 2.0)])
    sol = least_squares(resid, np.clip(x0, lb, ub), bounds=(lb, ub), jac_sparsity=S.tocsr(), x_scale="jac",
                        method="trf", xtol=1e-10, ftol=1e-10, max_nfev=200)
    td, ts, x, tau, c = unpack(sol.x)
    r = sol.fun.reshape(P, nk)
    cnt = mask.sum(axis=1)
    rms_p = np.sqrt((r ** 2).sum(axis=1) / np.maximum(cnt, 1))
    return FilmFit(float(td), float(ts), x.copy(), tau.copy(), c.copy(),
                   float(np.sqrt((r ** 2).sum() / max(mask.sum(), 1))), rms_p, int(mask.sum()), tuple(pts))
