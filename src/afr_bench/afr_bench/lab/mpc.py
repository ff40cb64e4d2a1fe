"""A model-predictive variant of the ``ecu`` controller (lab study, issue 13 item 7; not a shipped kind).

It is the ``ecu`` controller (afr_controller_node.core.ecu.controller: same calibration, manifold observer, trims,
delay-compensated short-term loop, hand-over offset) with one component swapped: the one-step exact X-tau film
inverse (film.py) becomes a receding-horizon optimisation of the injector commands u_0..u_{N-1} over N control
steps. Only the first command is applied; the film estimate then advances with it exactly as in the ecu.

Horizon model (thesis Eqs 3.22-3.23, exact zero-order-hold discretisation as in film.py), X and tau held at the
current (N, p) map point over the horizon, a = exp(-dt / tau), g = X tau (1 - a):

    m_{j+1} = a m_j + g u_j,    f_j = (1 - g / dt) u_j + m_j (1 - a) / dt       (mean cylinder fuel of step j)
    => f = G u + h,  G lower triangular, G_jj = 1 - g / dt > 0,  G_ji = g (1 - a) a^(j-1-i) / dt (i < j),
       h_j = a^j m_0 (1 - a) / dt

Wanted cylinder fuel F_j = F_0 r_j: F_0 is the ecu's own target of this step (air prediction x trims x offset /
(lambda_d AFR_s), Eq 6.6), r_j the air of step j over the air of step 0 -- ``air="held"``: r_j = 1 (throttle,
speed and manifold held); ``air="extrapolated"``: the observer's held-throttle closed-form manifold solution
(air.py, Eq 3.13 linearised) evaluated over [j dt, (j + 1) dt], i.e. the manifold keeps filling / emptying towards
its steady state for the last measured throttle.

Cost (a bounded linear least squares, solved exactly by BVLS, scipy.optimize.lsq_linear):

    J = sum_j (f_j / F_j - 1)^2 + rho sum_j ((u_j - u_{j-1}) / F_0)^2,   u_min <= u_j <= u_max (hard)

(f/F - 1 is the first-order form of lambda/lambda_d - 1 = F/f - 1; both are zero at the same optimum.) With
``gauss_newton_iters`` = k > 0 the exact lambda cost sum (F_j/f_j - 1)^2 is minimised instead by k more bounded
Gauss-Newton steps from that solution (F/f linearised at the last plan's f: rich and lean weighted as the sensor
sees them). The iteration count is fixed: the compute per step is bounded and runs are deterministic. G has a
positive diagonal, so with rho = 0 and no bound active the optimum is f = F exactly and u_0 is the ecu's exact
inverse: the MPC can only differ from the ecu where a bound is active somewhere in its plan, or with rho > 0.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

from afr_controller_node.core.ecu.air import ManifoldObserver
from afr_controller_node.core.ecu.controller import EcuController
from afr_controller_node.core.ecu.film import FilmInverse

AIR_MODES = ("held", "extrapolated")
FUEL_EPS_KG_S = 1e-9   # below this wanted fuel there is nothing to optimise (fuel cut, no air)
AIR_RATIO_MIN = 1e-3   # floor of a_j / a_0: the relative cost needs F_j > 0


@dataclass(frozen=True)
class MpcParams:
    """Receding-horizon settings: horizon [control steps], move penalty rho [-], air over the horizon."""

    horizon_steps: int = 10
    move_penalty: float = 0.0
    air: str = "extrapolated"
    gauss_newton_iters: int = 0     # extra iterations on the exact (F/f - 1)^2 cost; 0 = linearised cost only

    def __post_init__(self):
        n = self.horizon_steps
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 100:
            raise ValueError(f"horizon_steps: must be an integer in [1, 100], got {n!r}")
        rho = self.move_penalty
        if isinstance(rho, bool) or not isinstance(rho, (int, float)) or not math.isfinite(rho) or rho < 0.0:
            raise ValueError(f"move_penalty: must be a finite number >= 0, got {rho!r}")
        if self.air not in AIR_MODES:
            raise ValueError(f"air: must be one of {AIR_MODES}, got {self.air!r}")
        k = self.gauss_newton_iters
        if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k <= 10:
            raise ValueError(f"gauss_newton_iters: must be an integer in [0, 10], got {k!r}")


class HorizonObserver(ManifoldObserver):
    """The ecu's manifold observer that also gives the air ratios r_j = a_j / a_0 over the horizon."""

    def __init__(self, cal, map_correction_gain: float, p_amb_pa: float, mpc: MpcParams):
        super().__init__(cal, map_correction_gain, p_amb_pa)
        self.mpc = mpc
        self.air_ratio = np.ones(mpc.horizon_steps)

    def predict(self, speed_rpm, omega_rad_s, t_k, maf_kg_s, delay_s, window_s, dt_s):
        a_pred, a_now = super().predict(speed_rpm, omega_rad_s, t_k, maf_kg_s, delay_s, window_s, dt_s)
        r = np.ones(self.mpc.horizon_steps)
        if self.mpc.air == "extrapolated" and a_pred > 0.0:
            p_next = self.p_pred_pa            # the same closed form, later windows; the state is kept as is
            for j in range(1, r.size):
                a_j, _ = super().predict(speed_rpm, omega_rad_s, t_k, maf_kg_s, delay_s + j * dt_s, window_s,
                                         dt_s)
                r[j] = max(a_j / a_pred, AIR_RATIO_MIN)
            self.p_pred_pa = p_next
        self.air_ratio = r
        return a_pred, a_now


def horizon_matrices(m0_kg: float, a: float, g: float, dt_s: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(G, h) of f = G u + h over n steps for film mass m0 [kg] (module docstring; G [-], h [kg/s])."""
    e = (1.0 - a) / dt_s
    j = np.arange(n)
    lag = j[:, None] - 1 - j[None, :]                   # j - 1 - i
    G = np.where(lag >= 0, g * e * a ** np.maximum(lag, 0), 0.0)
    G[j, j] = 1.0 - g / dt_s
    return G, e * m0_kg * a ** j


class HorizonFilm(FilmInverse):
    """The ecu's film estimate whose ``command`` solves the horizon problem instead of the one-step inverse."""

    def __init__(self, mpc: MpcParams, observer: HorizonObserver, u_min_kg_s: float, u_max_kg_s: float):
        self.mpc = mpc
        self.observer = observer
        self.u_min, self.u_max = float(u_min_kg_s), float(u_max_kg_s)
        super().__init__()

    def reset(self) -> None:
        super().reset()
        self.u_prev: float | None = None
        self.last = {}                      # the last solve: fallback, solve time, bounds active in the plan
        self.dt_s = 0.01

    def set_point(self, x: float, tau_s: float, dt_s: float) -> None:
        super().set_point(x, tau_s, dt_s)
        self.dt_s = dt_s

    def plan(self, f_cyl_kg_s: float) -> np.ndarray:
        """Optimal commands u_0..u_{N-1} [kg/s] for wanted cylinder fuel F_0 = ``f_cyl_kg_s`` (bounded)."""
        t0 = time.perf_counter_ns()
        if not (math.isfinite(f_cyl_kg_s) and f_cyl_kg_s > FUEL_EPS_KG_S):
            # nothing wanted (or not a number): the injector closed, flagged
            self.last = {"fallback": True, "solve_ns": 0}
            return np.full(self.mpc.horizon_steps, self.u_min)
        a, g, _, _ = self._coef
        n = self.mpc.horizon_steps
        F = f_cyl_kg_s * self.observer.air_ratio[:n]
        G, h = horizon_matrices(self.m_kg, a, g, self.dt_s, n)
        # scaled unknown v = u / F_0 keeps every coefficient O(1); tracking rows w (G v F_0 + h) = t
        Gs, lo, hi = G * f_cyl_kg_s, self.u_min / f_cyl_kg_s, self.u_max / f_cyl_kg_s
        move_rows, move_rhs = self._move_rows(n, f_cyl_kg_s)
        w, t = 1.0 / F, np.ones(n)                      # the linearised cost f/F - 1
        for it in range(self.mpc.gauss_newton_iters + 1):
            if it:                                      # F/f - 1 linearised at the last plan's f
                f = np.maximum(Gs @ res.x + h, 1e-3 * F)
                w, t = F / f ** 2, 2.0 * F / f - 1.0
            res = lsq_linear(np.vstack([Gs * w[:, None], move_rows]), np.concatenate([t - w * h, move_rhs]),
                             bounds=(lo, hi), method="bvls")
        u = np.clip(res.x, lo, hi) * f_cyl_kg_s
        if not np.all(np.isfinite(u)):         # never expected (G has a positive diagonal): the ecu's inverse
            u = np.full(n, min(max(super().command(f_cyl_kg_s), self.u_min), self.u_max))
        self.last = {"fallback": False, "solve_ns": time.perf_counter_ns() - t0,
                     "at_min": int(np.sum(res.active_mask < 0)), "at_max": int(np.sum(res.active_mask > 0))}
        return u

    def _move_rows(self, n: int, f0: float) -> tuple[np.ndarray, np.ndarray]:
        """sqrt(rho) (v_j - v_{j-1}) rows, v_{-1} = last applied command / F_0 (none before the first)."""
        rho = self.mpc.move_penalty
        if rho <= 0.0:
            return np.zeros((0, n)), np.zeros(0)
        D = np.eye(n) - np.eye(n, k=-1)
        d0 = np.zeros(n)
        if self.u_prev is not None:
            d0[0] = self.u_prev / f0
        else:
            D[0, 0] = 0.0
        return math.sqrt(rho) * D, math.sqrt(rho) * d0

    def command(self, f_cyl_kg_s: float) -> float:
        """First command of the plan [kg/s] (already within the injector bounds)."""
        return float(self.plan(f_cyl_kg_s)[0])

    def advance(self, u_kg_s: float) -> float:
        self.u_prev = float(u_kg_s)
        return super().advance(u_kg_s)


class MpcController(EcuController):
    """``ecu`` with the horizon film command (module docstring); everything else is the ecu's own code."""

    name = "ecu_mpc"

    def __init__(self, params=None, calibration=None, feedforward=None, mpc: MpcParams | None = None):
        super().__init__(params, calibration, feedforward)
        self.mpc = mpc or MpcParams()
        self.observer = HorizonObserver(self.cal, self.params.map_correction_gain, self.params.ambient_pressure_pa,
                                        self.mpc)
        self.film = HorizonFilm(self.mpc, self.observer, self.ffp.fuel_min_kg_s, self.ffp.fuel_max_kg_s)
        self.reset()


def make_mpc(mpc: MpcParams | None = None, ecu_calibration=None):
    """The MPC variant behind the ECU base functions, from the shipped configs (as ``make_controller("ecu")``)."""
    from afr_controller_node.core import load_params
    from afr_controller_node.core.ecu import EcuCalibration, load_calibration, load_ecu_params
    from afr_controller_node.core.ecu_functions import EcuBaseFunctions

    p = load_params()
    cal = ecu_calibration if isinstance(ecu_calibration, EcuCalibration) else load_calibration(ecu_calibration)
    return EcuBaseFunctions(MpcController(load_ecu_params(), cal, p["feedforward"], mpc), p["ecu_functions"])
