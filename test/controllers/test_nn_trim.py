"""The NN controller's adaptive trim (core/nn.py) and the reproducibility of ``train`` from its artefact.

Success means: on a steady operating point with a 10 % fuel-path error (the injector delivers 0.9x the command:
the engine runs ~10 % lean) the trim integrates away what the network alone leaves (~2 %: below 1 % after 45 s
and still falling, the trim adding fuel towards 1/0.9 - 1 = +11.1 %); it is frozen (bit-identical) during a
lambda fault, a loop hold and a cut, and bounded by trim_limit; a take-over keeps the applied command (bumpless);
two short trainings from the arguments recorded in an artefact give bit-identical weights.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from afr_bench.lab import sim
from afr_controller_node.core import FeedforwardParams, NnController, NnParams, load_params
from afr_hil_common.sensors import Sensors
from drive_cycle_node.core.profiles import constant_profile

FF = load_params()["feedforward"]
LAMBDA_D = FF.desired_afr / FF.afr_stoich
DT = 0.01


class FuelPathError:
    """The controller's command scaled by ``factor`` before the plant (a clogged injector / fuel-pressure drop)."""

    def __init__(self, inner, factor: float):
        self.inner, self.factor, self.name = inner, factor, inner.name

    def reset(self):
        self.inner.reset()

    def step(self, sensors, dt_s):
        return self.factor * self.inner.step(sensors, dt_s)

    def track(self, sensors, applied, dt_s):
        self.inner.track(sensors, applied / self.factor, dt_s)


def _run(trim_ki: float, factor: float = 0.9, duration_s: float = 45.0):
    c = NnController(NnParams(trim_ki_per_s=trim_ki), FF)
    tr = sim.run(FuelPathError(c, factor), constant_profile(25.0, 80.0, duration_s=duration_s),
                 initial={"speed_rpm": 2200.0, "throttle_deg": 25.0}, want_sensors=False)
    return c, tr


def test_trim_removes_a_10_percent_fuel_path_error():
    """The network alone (its lambda inputs act like a proportional term) leaves ~2 % of the 10 % lean; the trim
    integrates it away: below 1 % after 45 s and still falling (on this point the network leaves the trim a loop
    gain ~0.25, so its time constant is ~40 s at trim_ki_per_s = 0.1/s)."""
    c, tr = _run(NnParams().trim_ki_per_s)
    _, tr0 = _run(0.0, duration_s=8.0)
    err = tr.lambda_cyl / LAMBDA_D - 1.0
    err0 = tr0.lambda_cyl[tr0.time_s >= tr0.time_s[-1] - 3.0] / LAMBDA_D - 1.0
    tail = tr.time_s >= tr.time_s[-1] - 3.0
    mid = (tr.time_s >= 20.0) & (tr.time_s < 23.0)
    assert np.mean(err0) > 0.015, f"network alone: {100 * np.mean(err0):.2f} % (the error the trim must remove)"
    assert np.max(np.abs(err[tail])) < 0.01, f"with trim: lambda error {100 * np.max(np.abs(err[tail])):.2f} %"
    assert np.mean(err[tail]) < 0.7 * np.mean(err[mid])          # still converging, not a standing offset
    assert 0.05 < c.trim < 1.0 / 0.9 - 1.0                      # adds fuel, towards the 11.1 % the path lacks


def _sensors(lam: float, k: int) -> Sensors:
    return Sensors(omega_rad_s=230.0, p_man_pa=5.5e4, t_man_k=300.0, maf_kg_s=0.02, throttle_deg=25.0,
                   lambda_sensor=lam, time_s=k * DT)


def test_trim_is_frozen_on_faults_and_holds_and_bounded():
    c = NnController(NnParams(), FF)
    for k in range(100):
        c.step(_sensors(1.05, k), DT)      # lean: the trim grows at ki e dt per step
    assert c.trim > 0.0
    t0, y0 = c.trim, c.y_held
    for k in range(50):                     # lambda fault, then a loop hold (ECU base functions), then a cut
        c.step(_sensors(math.nan, k), DT)
    c.loop_inhibited = True
    for k in range(50):
        c.step(_sensors(1.3, k), DT)
    c.loop_inhibited = False
    for k in range(50):
        c.coast(_sensors(1.3, k), DT)
    assert (c.trim, c.y_held) == (t0, y0)
    for k in range(5000):                   # a persistent lean reading: the trim stops at its bound
        c.step(_sensors(1.25, k), DT)
    assert c.trim == NnParams().trim_limit


def test_take_over_with_the_trim_is_bumpless_and_keeps_the_applied_correction():
    c = NnController(NnParams(), FF)
    s = _sensors(LAMBDA_D, 0)
    x, ff, _ = NnController(NnParams(), FF).features(s)
    own = c.weights.predict(x)[0]
    applied = ff * (1.0 + own) * 1.08      # the other controller applies 8 % more than the bare network
    for k in range(200):
        c.track(_sensors(LAMBDA_D, k), applied, DT)
    assert c.trim == pytest.approx(0.08, rel=1e-6) and c.offset == pytest.approx(0.0, abs=1e-12)
    assert c.step(_sensors(LAMBDA_D, 200), DT) == pytest.approx(applied, rel=1e-9)


_TRAIN_FIXED_MAP = ("import sys; import afr_bench.lab.train as t; "
                    "from drive_cycle_node.core.torque_map import analytic_map; "
                    "t.protection_map = lambda progress=False: analytic_map(); sys.exit(t.main(sys.argv[1:]))")


def test_short_training_twice_from_the_recorded_arguments_gives_identical_weights(tmp_path):
    """`afr-bench train` re-run from the arguments recorded in its artefact (``--from-artefact``), each run in a
    fresh interpreter as a user would run it. Success: bit-identical weights, metrics and arguments. The
    protection tables (72 s of steady-state runs) are a fixed input here (the analytic map): the test is about
    the rest. (In one interpreter after other tests the two runs once differed: some process state still reaches
    the fit -- not found; the command's contract is per process.)"""
    import subprocess
    import sys

    from afr_bench.lab import train

    out1, out2 = tmp_path / "a.json", tmp_path / "b.json"
    run = lambda *a: subprocess.run([sys.executable, "-c", _TRAIN_FIXED_MAP, *a], capture_output=True,  # noqa: E731
                                    text=True, timeout=300)
    r1 = run("--seed", "3", "--pid-seconds", "60", "--eval-seconds", "10", "--max-samples", "800", "--max-nfev",
             "6", "--max-tests", "2", "--engines", "3", "--cycle-fraction", "0", "--chunk-s", "10", "--out",
             str(out1), "--no-progress")
    assert r1.returncode == 0, r1.stderr[-2000:]
    args = train.recorded_args(str(out1))
    assert args["seed"] == 3 and args["pid_seconds"] == 60.0 and args["chunk_s"] == 10.0
    r2 = run("--from-artefact", str(out1), "--out", str(out2), "--no-progress")
    assert r2.returncode == 0, r2.stderr[-2000:]
    a, b = (json.loads(p.read_text()) for p in (out1, out2))
    for key in ("w1", "b1", "w2", "b2", "x_min", "x_max", "y_min", "y_max"):
        assert a[key] == b[key], key           # JSON floats round-trip exactly: bit-identical weights
    assert a["meta"]["metrics_per_test"] == b["meta"]["metrics_per_test"]
    assert a["meta"]["args"] == b["meta"]["args"]
