"""Neural-network off-line-tuned predictive AFR controller (thesis chapter 6: 6.3-6.5, Table 6.1 Test 10, Eqs 6.5-6.8).

Network: the "Test 10" inputs (Table 6.1), one hidden layer of 9 sigmoid neurons (6.4.3; tansig = tanh, the
sigmoid of MATLAB's two-layer feed-forward network of Fig 6.12), one linear output:

    x = [lambda_D, lambda_F, lambda_F(n-1), omega, omega(n-1), m_a, m_a(n-1), throttle, throttle(n-1)]
    x_n = mapminmax(x)                  (each input scaled to [-1, 1] over the training range, as MATLAB does)
    h   = tanh(W1 x_n + b1)             W1: 9x9, b1: 9
    y_n = w2 . h + b2                   w2: 9, b2: 1
    y   = unmapminmax(y_n)              relative fuel ratio: cylinder fuel = ff (1 + y), ff = Eq 6.6 base fuel
                                        (injected through feedforward.WallFilmCompensator when enabled)

m_a is the ECU's speed-density port-air estimate (the thesis's "air-port flow rate"), omega the crank speed
[rad/s], throttle [deg]. Output scaling: the thesis's network outputs the injected fuel itself; here the target
is expressed relative to the Eq 6.6 base fuel ff(m_a, lambda_D) — the same information (ff is a fixed function
of two of the inputs) but it turns a 0.3..8 g/s regression into a ~+-20 % one, which is what lets a network
without integral action hold lambda within 1 % at steady state.

Lambda sensor fault (non-finite or out-of-range reading, ``CleanSensors.lambda_fault``): the network's lambda inputs
would be fake, so its closed-loop ratio y is held at its last valid value (0 before any) while the feedforward
keeps running, and the lambda history keeps the last valid reading.

ECU base functions (ecu_functions.py): ``loop_inhibited`` (after a fuel cut, while the sensor still sees the cut's
lean exhaust) is handled exactly like a lambda fault (y and the lambda history held) but not counted as one;
``coast`` (a step whose fuel the base functions cut) does the same and lets the wall-film estimate see zero fuel.

Training (6.5): Levenberg-Marquardt on the mean square error (6.4.1) via ``scipy.optimize.least_squares
(method='lm')`` with the analytic Jacobian. Adjustment strategy (6.5.2, Eqs 6.5-6.8): the fuel targets of a
closed-loop run are corrected by the base fuel times the relative lambda error that followed them, and the
network is retrained; ``adjust_targets`` implements Eq 6.8.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from .base import Diagnostics, SensorLike, check_dt, clean_sensors, param
from .feedforward import Feedforward, FeedforwardParams, WallFilmCompensator
from afr_hil_common.params import check_range
from afr_hil_common.lambda_sensor_model import LambdaSensorModel

FEATURES = ("lambda_desired", "lambda_sensor", "lambda_sensor_prev", "omega_rad_s", "omega_rad_s_prev",
            "air_kg_s", "air_kg_s_prev", "throttle_deg", "throttle_deg_prev")
N_HIDDEN = 9
ARTEFACT_VERSION = 1
DEFAULT_WEIGHTS = "nn_weights.json"


@dataclass
class NnWeights:
    """Weights and normalisation of the 9-9-1 network (all numpy arrays)."""

    w1: np.ndarray            # (n_hidden, n_in)
    b1: np.ndarray            # (n_hidden,)
    w2: np.ndarray            # (n_hidden,)
    b2: float
    x_min: np.ndarray         # (n_in,) mapminmax ranges
    x_max: np.ndarray
    y_min: float
    y_max: float
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.w1 = np.asarray(self.w1, dtype=float)
        self.b1 = np.asarray(self.b1, dtype=float).ravel()
        self.w2 = np.asarray(self.w2, dtype=float).ravel()
        self.b2 = float(self.b2)
        self.x_min = np.asarray(self.x_min, dtype=float).ravel()
        self.x_max = np.asarray(self.x_max, dtype=float).ravel()
        self.y_min, self.y_max = float(self.y_min), float(self.y_max)
        nh, ni = self.w1.shape
        if self.b1.shape != (nh,) or self.w2.shape != (nh,):
            raise ValueError("nn.weights: b1/w2 must have one entry per hidden neuron")
        if self.x_min.shape != (ni,) or self.x_max.shape != (ni,):
            raise ValueError("nn.weights: x_min/x_max must have one entry per input")
        arrays = (self.w1, self.b1, self.w2, self.x_min, self.x_max)
        if not all(np.all(np.isfinite(a)) for a in arrays) or not math.isfinite(self.b2 + self.y_min + self.y_max):
            raise ValueError("nn.weights: non-finite weight or range")

    # ---- parameter vector <-> weights (for the LM solver) ----
    def theta(self) -> np.ndarray:
        return np.concatenate([self.w1.ravel(), self.b1, self.w2, [self.b2]])

    def with_theta(self, theta: np.ndarray) -> "NnWeights":
        nh, ni = self.w1.shape
        i = 0
        w1 = theta[i:i + nh * ni].reshape(nh, ni); i += nh * ni
        b1 = theta[i:i + nh]; i += nh
        w2 = theta[i:i + nh]; i += nh
        return NnWeights(w1, b1, w2, theta[i], self.x_min, self.x_max, self.y_min, self.y_max, dict(self.meta))

    # ---- mapminmax ----
    def norm_x(self, x: np.ndarray) -> np.ndarray:
        span = np.where(self.x_max > self.x_min, self.x_max - self.x_min, 1.0)
        return 2.0 * (x - self.x_min) / span - 1.0

    def norm_y(self, y: np.ndarray) -> np.ndarray:
        span = self.y_max - self.y_min if self.y_max > self.y_min else 1.0
        return 2.0 * (y - self.y_min) / span - 1.0

    def denorm_y(self, yn: np.ndarray) -> np.ndarray:
        span = self.y_max - self.y_min if self.y_max > self.y_min else 1.0
        return (yn + 1.0) * 0.5 * span + self.y_min

    def forward_normalised(self, xn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(y_n, h) for normalised inputs xn of shape (N, n_in)."""
        h = np.tanh(xn @ self.w1.T + self.b1)
        return h @ self.w2 + self.b2, h

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Network output y (relative fuel ratio) for raw inputs of shape (N, n_in) or (n_in,)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        # inputs outside the training range are clipped to it: the network must not extrapolate tanh tails
        x = np.clip(x, self.x_min, self.x_max)
        yn, _ = self.forward_normalised(self.norm_x(x))
        return self.denorm_y(yn)

    # ---- artefact I/O ----
    def to_json(self) -> dict:
        return {"version": ARTEFACT_VERSION, "features": list(FEATURES), "n_hidden": int(self.w1.shape[0]),
                "activation": "tanh", "output": "relative_fuel_ratio",
                "w1": self.w1.tolist(), "b1": self.b1.tolist(), "w2": self.w2.tolist(), "b2": self.b2,
                "x_min": self.x_min.tolist(), "x_max": self.x_max.tolist(),
                "y_min": self.y_min, "y_max": self.y_max, "meta": self.meta}

    @classmethod
    def from_json(cls, d: dict) -> "NnWeights":
        if d.get("version") != ARTEFACT_VERSION:
            raise ValueError(f"nn.weights: unsupported artefact version {d.get('version')!r}")
        if tuple(d.get("features", ())) != FEATURES:
            raise ValueError("nn.weights: feature list does not match this controller (Test 10 inputs)")
        return cls(d["w1"], d["b1"], d["w2"], d["b2"], d["x_min"], d["x_max"], d["y_min"], d["y_max"],
                   d.get("meta", {}))

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1) + "\n", encoding="utf-8")


def load_weights(name_or_path: str | None = None) -> NnWeights:
    """Load weights: a path, or a file name in ``afr_controller_node/data`` (default: the shipped artefact)."""
    name = name_or_path or DEFAULT_WEIGHTS
    if "/" in name:
        text = Path(name).read_text(encoding="utf-8")
    else:
        text = resources.files("afr_controller_node.data").joinpath(name).read_text(encoding="utf-8")
    return NnWeights.from_json(json.loads(text))


def init_weights(x: np.ndarray, y: np.ndarray, rng: np.random.Generator, n_hidden: int = N_HIDDEN) -> NnWeights:
    """Random initial weights (Nguyen-Widrow-like scale) and the mapminmax ranges of the training data."""
    x = np.asarray(x, dtype=float)
    n_in = x.shape[1]
    scale = 0.7 * n_hidden ** (1.0 / n_in)
    w1 = rng.uniform(-1, 1, (n_hidden, n_in))
    w1 *= scale / np.linalg.norm(w1, axis=1, keepdims=True)
    b1 = rng.uniform(-scale, scale, n_hidden)
    w2 = rng.uniform(-0.5, 0.5, n_hidden)
    return NnWeights(w1, b1, w2, 0.0, x.min(axis=0), x.max(axis=0), float(np.min(y)), float(np.max(y)))


def residuals_and_jacobian(weights: NnWeights, xn: np.ndarray, yn: np.ndarray):
    """Residual r = y_pred_n - y_n and its Jacobian w.r.t. theta (analytic back-propagation)."""
    pred, h = weights.forward_normalised(xn)
    r = pred - yn
    g = (1.0 - h * h) * weights.w2  # dy/d(pre-activation), (N, nh)
    n, ni = xn.shape
    jac = np.concatenate([(g[:, :, None] * xn[:, None, :]).reshape(n, -1), g, h, np.ones((n, 1))], axis=1)
    return r, jac


def train_lm(x: np.ndarray, y: np.ndarray, seed: int, max_nfev: int = 200, init: NnWeights | None = None,
             progress=None) -> tuple[NnWeights, dict]:
    """Levenberg-Marquardt fit of the 9-9-1 network to (x, y); returns (weights, info with MSE).

    ``init`` warm-starts from previous weights (the adjustment iterations retrain the previous network);
    ``progress`` is called once per function evaluation (a tqdm ``update``).
    """
    from scipy.optimize import least_squares

    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float).ravel()
    rng = np.random.default_rng(seed)
    w0 = init if init is not None else init_weights(x, y, rng)
    if init is not None:  # keep the architecture, refresh the normalisation ranges to cover the new data
        w0 = NnWeights(w0.w1, w0.b1, w0.w2, w0.b2, np.minimum(w0.x_min, x.min(0)), np.maximum(w0.x_max, x.max(0)),
                       min(w0.y_min, float(y.min())), max(w0.y_max, float(y.max())), dict(w0.meta))
    xn, yn = w0.norm_x(x), w0.norm_y(y)
    cache = {}

    def fun(theta):
        if progress is not None:
            progress(1)
        r, j = residuals_and_jacobian(w0.with_theta(theta), xn, yn)
        cache["jac"] = (theta.copy(), j)
        return r

    def jac(theta):
        t, j = cache.get("jac", (None, None))
        if t is not None and np.array_equal(t, theta):
            return j
        return residuals_and_jacobian(w0.with_theta(theta), xn, yn)[1]

    res = least_squares(fun, w0.theta(), jac=jac, method="lm", max_nfev=max_nfev)
    w = w0.with_theta(res.x)
    pred = w.predict(x).ravel()
    info = {"mse_normalised": float(np.mean(res.fun ** 2)), "mse": float(np.mean((pred - y) ** 2)),
            "nfev": int(res.nfev), "status": int(res.status), "n_samples": int(len(y))}
    return w, info


def adjust_targets(fuel_kg_s: np.ndarray, lambda_d: np.ndarray, lambda_f: np.ndarray, air_kg_s: np.ndarray,
                   afr_stoich: float, lookahead_steps=1, gain: float = 1.0) -> np.ndarray:
    """Adjustment strategy, Eqs 6.5-6.8: corrected fuel I_F from the applied fuel I_t and the lambda that followed.

        I_F(k) = I_t(k) - f   if lambda_D(k+L) > lambda_F(k+L)    (rich afterwards: too much fuel at k)
               = I_t(k)       if equal
               = I_t(k) + f   if lambda_D(k+L) < lambda_F(k+L)
        f = gain * m_a(k) / (lambda_D(k)^2 AFR_s) * |lambda_F(k+L-1) - lambda_D(k+L-1)|      (Eq 6.7/6.8)

    With L = 1 and gain = 1 this is Eq 6.8 exactly (its N_e factor converts the thesis's per-revolution air
    charge to a flow; m_a here is already a flow [kg/s]). ``lookahead_steps`` may also be an array (one L per
    sample, e.g. the Eq 3.49 sensor delay at that speed, see ``sensor_delay_steps``). Samples whose k+L falls
    beyond the record are left unchanged.
    """
    it = np.asarray(fuel_kg_s, dtype=float)
    lam_d = np.asarray(lambda_d, dtype=float)
    lam_f = np.asarray(lambda_f, dtype=float)
    ma = np.asarray(air_kg_s, dtype=float)
    n = it.size
    L = np.broadcast_to(np.asarray(lookahead_steps, dtype=int), (n,))
    if np.any(L < 1):
        raise ValueError("lookahead_steps: must be >= 1")
    k = np.arange(n)
    j = k + L
    valid = j < n
    jv, jm = np.minimum(j, n - 1), np.minimum(j - 1, n - 1)
    sign = np.sign(lam_f[jv] - lam_d[jv])                     # + : lean afterwards -> add fuel
    mag = np.abs(lam_f[jm] - lam_d[jm])
    f = gain * ma / (lam_d ** 2 * afr_stoich) * mag
    return np.where(valid, it + sign * f, it)


def sensor_delay_steps(omega_rad_s: np.ndarray, dt_s: float = 0.01, model: LambdaSensorModel | None = None
                       ) -> np.ndarray:
    """Eq 3.49 fuel-to-sensor delay in control steps, from the shared sensor model
    (:mod:`afr_hil_common.lambda_sensor_model`): its mean delay, (intake + combustion + exhaust) crank angle
    / (6 N) + tau, N from the crank speed. Used as the "predictive" look-ahead of the adjustment."""
    m = LambdaSensorModel() if model is None else model
    rpm = np.asarray(omega_rad_s, dtype=float).reshape(-1) * 30.0 / math.pi
    return np.array([m.lookahead_steps(float(n), dt_s) for n in rpm], dtype=int)


def features_from_sensors(sensors: list, ff_params: FeedforwardParams) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                              np.ndarray]:
    """Test 10 input matrix for a recorded run, exactly as ``NnController.features`` builds it step by step.

    Returns (X (N, 9), base fuel ff [kg/s] (N,), desired lambda (N,), port-air estimate [kg/s] (N,)).
    """
    from .base import clean_sensors

    ff = Feedforward(ff_params)
    rows = []
    for s in sensors:
        cs = clean_sensors(s)
        lam_d, air, f = ff.evaluate(cs)
        rows.append((lam_d, cs.lambda_sensor, cs.omega_rad_s, air, cs.throttle_deg, f))
    a = np.asarray(rows, dtype=float).reshape(-1, 6)
    prev = np.vstack([a[:1], a[:-1]])  # (n-1) values; the first sample repeats itself, as the controller does
    x = np.column_stack([a[:, 0], a[:, 1], prev[:, 1], a[:, 2], prev[:, 2], a[:, 3], prev[:, 3], a[:, 4],
                         prev[:, 4]])
    return x, a[:, 5], a[:, 0], a[:, 3]


@dataclass(frozen=True)
class NnParams:
    weights: str = param(DEFAULT_WEIGHTS, "file")  # artefact file (name in afr_controller_node/data, or a path)
    handover_tau_s: float = param(0.5, "s")  # bumpless take-over: decay time of the initial offset [s]
    output_min: float = param(-0.35, "-")  # limits on the relative correction y [-] (same as the PID trim limits)
    output_max: float = param(0.35, "-")
    trim_ki_per_s: float = param(0.1, "1/s")  # adaptive trim: integral gain on the relative lambda error [1/s]
    trim_limit: float = param(0.2, "-")  # |trim| bound [-] (a fuel-path error larger than this is a fault)

    def __post_init__(self):
        if not isinstance(self.weights, str) or not self.weights:
            raise ValueError("weights: must be a non-empty file name or path")
        check_range("handover_tau_s", self.handover_tau_s, 0.0, 100.0)
        check_range("output_min", self.output_min, -1.0, 0.0)
        check_range("output_max", self.output_max, 0.0, 10.0)
        check_range("trim_ki_per_s", self.trim_ki_per_s, 0.0, 100.0)
        check_range("trim_limit", self.trim_limit, 0.0, 0.5)


class NnController:
    """Off-line-trained NN controller (``name = "nn"``): fuel = ff (1 + NN(Test 10 inputs)).

    Adaptive trim (what the network lacks on drive cycles: it has no integral action, so any fuel-path error
    or operating point its training did not cover stays as a lambda offset): a slow integral of the relative
    lambda error e = lambda_F / lambda_D - 1 as a multiplicative trim on the network's fuel,

        trim[k] = clip(trim[k-1] + trim_ki_per_s e[k] dt, -trim_limit, trim_limit)
        fuel    = ff (1 + y_NN) (1 + trim)            (y_held = (1 + y_NN)(1 + trim) - 1, the applied ratio)

    chosen over an integral-of-error input to the network because it leaves the trained network as it is
    (training and the Table 6.5 tests run with the trim off) and it is the production ECU's short-term fuel
    trim. It is frozen on a lambda fault, ``loop_inhibited`` and ``coast`` (no error to act on), does not
    integrate while the injector limit cuts the command (anti-windup), and ``track`` back-calculates it to the
    applied command (the other controller's learned correction is kept at a take-over); what the bounded trim
    cannot absorb is a multiplicative offset that decays with ``handover_tau_s`` (bumpless take-over).
    """

    name = "nn"

    def __init__(self, params: NnParams | None = None, feedforward: FeedforwardParams | None = None,
                 weights: NnWeights | None = None):
        self.params = params or NnParams()
        self.ff = Feedforward(feedforward or FeedforwardParams())
        self.weights = weights if weights is not None else load_weights(self.params.weights)
        self.film = WallFilmCompensator(self.ff.params)
        self.reset()

    def reset(self) -> None:
        self.prev: tuple | None = None
        self.y_held = 0.0         # the last valid network ratio [-] (applied during a lambda fault)
        self.offset = 0.0
        self.trim = 0.0           # adaptive trim [-]
        self._limited = False     # the last command was cut by the injector limit (no trim integration)
        self._limited_high = False  # ... at its upper end
        self.tracking = False
        self.diagnostics = Diagnostics()
        self.last_fuel_kg_s = 0.0
        self.loop_inhibited = False   # set by the ECU base functions: y and lambda history held, no fault
        if hasattr(self, "film"):
            self.film.reset()

    def features(self, sensors: SensorLike) -> tuple[np.ndarray, float, float]:
        """(Test 10 input vector, base fuel [kg/s], desired lambda) and advance the (n-1) history."""
        x, ff, lam_d, _, _ = self._features(sensors)
        return x, ff, lam_d

    def _features(self, sensors: SensorLike) -> tuple[np.ndarray, float, float, bool, float]:
        cs = clean_sensors(sensors, self.diagnostics)
        lam_d, air, ff = self.ff.evaluate(cs)
        lam = cs.lambda_sensor
        hold = cs.lambda_fault or self.loop_inhibited
        if hold:   # keep the last valid reading in the history, not the placeholder / the cut's lean exhaust
            lam = self.prev[0] if self.prev is not None else lam_d
        cur = (lam, cs.omega_rad_s, air, cs.throttle_deg)
        prev = self.prev if self.prev is not None else cur
        self.prev = cur
        x = np.array([lam_d, cur[0], prev[0], cur[1], prev[1], cur[2], prev[2], cur[3], prev[3]])
        return x, ff, lam_d, hold, cs.lambda_sensor / lam_d - 1.0

    def _nn_ratio(self, x: np.ndarray) -> float:
        y = float(self.weights.predict(x)[0])
        return min(max(y, self.params.output_min), self.params.output_max)

    def _combine(self, y_nn: float) -> float:
        return y_nn if self.trim == 0.0 else (1.0 + y_nn) * (1.0 + self.trim) - 1.0

    def _ratio(self, x: np.ndarray, lambda_fault: bool, e: float = 0.0, dt: float = 0.0) -> float:
        """The closed-loop ratio: the network's times the trim (integrated with error ``e`` over ``dt``), or
        during a lambda fault the last valid one (held, trim frozen)."""
        if not lambda_fault:
            ki = self.params.trim_ki_per_s
            if ki > 0.0 and dt > 0.0 and not (self._limited and (e > 0.0) == self._limited_high):
                lim = self.params.trim_limit
                self.trim = min(max(self.trim + ki * e * dt, -lim), lim)
            self.y_held = self._combine(self._nn_ratio(x))
        return self.y_held

    def step(self, sensors: SensorLike, dt_s: float) -> float:
        dt = check_dt(dt_s)
        x, ff, _, fault, e = self._features(sensors)
        y = self._ratio(x, fault, e, dt)
        if self.params.handover_tau_s > 0.0:
            self.offset *= math.exp(-dt / self.params.handover_tau_s)
        else:
            self.offset = 0.0
        want = ff * (1.0 + y) * (1.0 + self.offset)
        fuel = self.film.command(want, dt, self.ff.limit)
        if not self.film.enabled:   # injector limit: the trim must not wind up against it
            self._limited, self._limited_high = fuel != want, fuel < want
        self.tracking = False
        self.last_fuel_kg_s = fuel
        return fuel

    def coast(self, sensors: SensorLike, dt_s: float) -> None:
        """The ECU base functions cut the fuel this step: y and the lambda history held (as on a lambda fault,
        no fault counted), the take-over offset keeps decaying, the wall-film estimate sees zero fuel."""
        dt = check_dt(dt_s)
        inhibited, self.loop_inhibited = self.loop_inhibited, True
        self._features(sensors)
        self.loop_inhibited = inhibited
        if self.params.handover_tau_s > 0.0:
            self.offset *= math.exp(-dt / self.params.handover_tau_s)
        self.film.observe(0.0, dt)
        self.last_fuel_kg_s = 0.0

    def track(self, sensors: SensorLike, applied_fuel_kg_s: float, dt_s: float) -> None:
        dt = check_dt(dt_s)
        x, ff, _, fault, _ = self._features(sensors)
        own = ff * (1.0 + self._ratio(x, fault))  # desired cylinder fuel (trim not integrated: not in charge)
        applied = float(applied_fuel_kg_s)
        if not math.isfinite(applied):
            self.diagnostics.note("applied_fuel_kg_s")
            applied = own
        f_cyl = self.film.implied_cylinder_fuel(applied, dt)
        self.film.observe(applied, dt)
        if not fault and self.params.trim_ki_per_s > 0.0 and ff > 1e-9:
            # back-calculate the trim to the applied command (bounded); the offset takes the rest
            y_nn = self._nn_ratio(x)
            lim = self.params.trim_limit
            self.trim = min(max(f_cyl / (ff * (1.0 + y_nn)) - 1.0, -lim), lim) if 1.0 + y_nn > 1e-9 else self.trim
            self.y_held = self._combine(y_nn)
            own = ff * (1.0 + self.y_held)
        self._limited = False
        # offset that makes the NN's command equal the applied one; it decays once this controller takes over
        self.offset = f_cyl / own - 1.0 if own > 1e-9 else 0.0
        self.offset = min(max(self.offset, -0.5), 0.5)
        self.tracking = True
        self.last_fuel_kg_s = applied
