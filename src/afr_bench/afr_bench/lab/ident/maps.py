"""Steady volumetric efficiency, bilinear least-squares maps and the manifold volume (ECU models, thesis
Eqs 3.13-3.14). Pure numpy: fed with sensor records, never with plant parameters.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from . import DISPLACEMENT_M3, GAS_CONSTANT_J_KG_K
from .excite import SensorRecord

RPM_TO_RAD_S = math.pi / 30.0


@dataclass(frozen=True)
class SteadyPoint:
    """Means over a settled window [SI]; ``drift`` = largest relative half-window change of MAP / MAF."""
    speed_rpm: float
    p_man_pa: float
    t_man_k: float
    maf_kg_s: float
    drift: float


def steady_point(rec: SensorRecord, k0: int, k1: int, tol: float = 2e-3, label: str = "") -> SteadyPoint | None:
    """Means of samples k0..k1-1, or None (with a warning) if a value is not finite or MAP / MAF still move
    (first vs second half of the window differ by more than ``tol``, relative)."""
    w = rec.window(k0, k1)
    cols = (w.speed_rpm, w.p_man_pa, w.t_man_k, w.maf_kg_s)
    if len(w) < 4 or not all(np.isfinite(c).all() for c in cols):
        warnings.warn(f"steady point {label}: non-finite or too few samples, dropped", RuntimeWarning, stacklevel=2)
        return None
    h = len(w) // 2
    drift = max(abs(c[h:].mean() - c[:h].mean()) / max(abs(c.mean()), 1e-12) for c in (w.p_man_pa, w.maf_kg_s))
    if drift > tol:
        warnings.warn(f"steady point {label}: not settled (MAP/MAF drift {drift:.2%} > {tol:.2%}), dropped",
                      RuntimeWarning, stacklevel=2)
        return None
    return SteadyPoint(float(w.speed_rpm.mean()), float(w.p_man_pa.mean()), float(w.t_man_k.mean()),
                       float(w.maf_kg_s.mean()), float(drift))


def port_air_kg_s(ve, p_man_pa, speed_rpm, t_man_k, v_d_m3=DISPLACEMENT_M3, r=GAS_CONSTANT_J_KG_K):
    """Speed-density port air flow (Eq 3.14): ve V_d p omega / (4 pi R T) [kg/s]."""
    return ve * v_d_m3 * p_man_pa * np.asarray(speed_rpm) * RPM_TO_RAD_S / (4.0 * math.pi * r * t_man_k)


def steady_ve(pt: SteadyPoint, v_d_m3=DISPLACEMENT_M3, r=GAS_CONSTANT_J_KG_K) -> float:
    """ve = MAF 4 pi R T / (V_d p omega): at steady state the air-flow meter reads the port air [-]."""
    return pt.maf_kg_s / float(port_air_kg_s(1.0, pt.p_man_pa, pt.speed_rpm, pt.t_man_k, v_d_m3, r))


def bilinear_weights(axis_x, axis_y, x, y) -> np.ndarray:
    """Row of the bilinear basis (clamped at the ends, as ``interp2``) for each (x, y): shape (n, nx * ny)."""
    ax, ay = np.asarray(axis_x, float), np.asarray(axis_y, float)
    x, y = np.clip(np.asarray(x, float), ax[0], ax[-1]), np.clip(np.asarray(y, float), ay[0], ay[-1])
    i = np.clip(np.searchsorted(ax, x, side="right") - 1, 0, len(ax) - 2)
    j = np.clip(np.searchsorted(ay, y, side="right") - 1, 0, len(ay) - 2)
    fx = (x - ax[i]) / (ax[i + 1] - ax[i])
    fy = (y - ay[j]) / (ay[j + 1] - ay[j])
    w = np.zeros((len(x), len(ax) * len(ay)))
    r = np.arange(len(x))
    ny = len(ay)
    for di, wi in ((0, 1 - fx), (1, fx)):
        for dj, wj in ((0, 1 - fy), (1, fy)):
            np.add.at(w, (r, (i + di) * ny + j + dj), wi * wj)
    return w


def _second_differences(nx: int, ny: int) -> np.ndarray:
    rows = []
    for a in range(nx):
        for b in range(ny):
            for da, db in ((1, 0), (0, 1)):
                if 0 < a < nx - 1 if da else 0 < b < ny - 1:
                    r = np.zeros(nx * ny)
                    r[(a - da) * ny + b - db], r[a * ny + b], r[(a + da) * ny + b + db] = 1.0, -2.0, 1.0
                    rows.append(r)
    return np.array(rows).reshape(-1, nx * ny)


@dataclass(frozen=True)
class MapFit:
    table: np.ndarray        # (len(axis_x), len(axis_y))
    rms: float               # rms data residual (table units)
    n_points: int
    observed: np.ndarray     # bool per node: inside the data's span on its row (not extrapolated)


def fit_map(axis_x, axis_y, x, y, v, reg: float = 1e-3) -> MapFit:
    """Table on the (axis_x x axis_y) grid minimising sum (interp2(x_i, y_i) - v_i)^2 + reg * n / nodes * sum D^2
    (D: second differences along both axes, index units; it only decides where the data leave nodes free)."""
    x, y, v = (np.asarray(a, float).ravel() for a in (x, y, v))
    if not (len(x) == len(y) == len(v)) or len(v) < 4:
        raise ValueError(f"fit_map: need >= 4 points with x, y, v of equal length, got {len(x)}, {len(y)}, {len(v)}")
    if not (np.isfinite(x).all() and np.isfinite(y).all() and np.isfinite(v).all()):
        raise ValueError("fit_map: points must be finite (drop bad points first)")
    nx, ny = len(axis_x), len(axis_y)
    A = bilinear_weights(axis_x, axis_y, x, y)
    D = _second_differences(nx, ny)
    lam = math.sqrt(reg * len(v) / (nx * ny))
    sol = np.linalg.lstsq(np.vstack([A, lam * D]), np.concatenate([v, np.zeros(len(D))]), rcond=None)[0]
    table = sol.reshape(nx, ny)
    rms = float(np.sqrt(np.mean((A @ sol - v) ** 2)))
    observed = np.zeros((nx, ny), bool)
    ax, ay = np.asarray(axis_x, float), np.asarray(axis_y, float)
    for a in range(nx):
        near = np.abs(x - ax[a]) <= 0.02 * ax[a]     # points measured at this breakpoint's speed
        if near.any():
            observed[a] = (ay >= y[near].min() - 1e-9) & (ay <= y[near].max() + 1e-9)
    return MapFit(table, rms, len(v), observed)


@dataclass(frozen=True)
class VolumeFit:
    v_man_m3: float
    rel_rms: float           # rms of (R T (MAF - port) - V dp/dt) / rms(R T (MAF - port))
    n_samples: int


def fit_manifold_volume(records: list[SensorRecord], ve_fn, v_d_m3=DISPLACEMENT_M3, r=GAS_CONSTANT_J_KG_K,
                        min_rate_pa_s: float = 2e3, max_curvature: float = 0.05) -> VolumeFit:
    """V_man of dp/dt = R T / V (MAF - port air) (Eq 3.13) by least squares, x = R T (MAF - port) on y = dp/dt:
    V = sum(x y) / sum(y^2). dp/dt: central MAP differences; samples next to a throttle change (the flow
    changes inside the difference), quasi-steady samples (|dp/dt| < ``min_rate_pa_s``) and samples where MAP moves
    too fast for the sampling are left out: |second difference| / |central difference| ~ dt / (2 tau) must stay
    below ``max_curvature`` (near WOT the manifold settles in a few ms, a 10 ms difference cannot follow)."""
    xs, ys = [], []
    for rec in records:
        p, th = rec.p_man_pa, rec.throttle_deg
        if len(p) < 3:
            continue
        k = np.arange(1, len(p) - 1)
        dpdt = (p[k + 1] - p[k - 1]) / (2.0 * rec.dt_s)
        ve = np.array([ve_fn(n, pp) for n, pp in zip(rec.speed_rpm[k], p[k])])
        x = r * rec.t_man_k[k] * (rec.maf_kg_s[k] - port_air_kg_s(ve, p[k], rec.speed_rpm[k], rec.t_man_k[k],
                                                                   v_d_m3, r))
        d2 = np.abs(p[k + 1] - 2.0 * p[k] + p[k - 1])
        keep = (th[k + 1] == th[k]) & (th[k] == th[k - 1]) & (np.abs(dpdt) >= min_rate_pa_s)
        keep &= d2 <= max_curvature * np.abs(p[k + 1] - p[k - 1])
        keep &= np.isfinite(x) & np.isfinite(dpdt)
        xs.append(x[keep])
        ys.append(dpdt[keep])
    x, y = (np.concatenate(a) if a else np.zeros(0) for a in (xs, ys))
    if len(y) < 10:
        raise ValueError(f"fit_manifold_volume: only {len(y)} transient samples (need >= 10): no throttle steps?")
    v = float(np.dot(x, y) / np.dot(y, y))
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"fit_manifold_volume: fitted volume {v} is not positive")
    rel = float(np.sqrt(np.mean((x - v * y) ** 2)) / np.sqrt(np.mean(x ** 2)))
    return VolumeFit(v, rel, len(y))
