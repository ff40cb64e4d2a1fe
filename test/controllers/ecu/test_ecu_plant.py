"""The ecu controller on the simulated 4G64 (in-process lab harness). The ORACLE calibration (ecu_oracle.py,
built from the plant's parameters in test code only) separates the controller's error from identification error.

Success means:
* pulse test at 2000 rpm (12 <-> 50 deg, edges at 10 s and 20 s): |mu| <= 1 % over [edge + 1 s, edge + 5 s];
* a 10 % rich injector (fuel scaled between controller and plant) is learned away: the trim settles at
  1/1.1 - 1 and lambda returns within 0.2 % of lambda_d;
* a take-over pid -> ecu changes the command by < 1 % and keeps lambda within 1 % of the pid-only run.
"""
from __future__ import annotations

import numpy as np
import pytest

from ecu_oracle import oracle_calibration
from ecu_pulse import edge_metrics, initial, pulse_profile

from afr_bench.lab import sim
from afr_controller_node.core import load_params, make_controller
from afr_controller_node.core.ecu import EcuController, load_ecu_params
from drive_cycle_node.core.profiles import constant_profile

FF = load_params()["feedforward"]
LAM_D = FF.desired_afr / FF.afr_stoich


@pytest.fixture(scope="module")
def oracle():
    return oracle_calibration()


def test_pulse_goal_after_the_edges_at_2000_rpm(oracle):
    c = EcuController(load_ecu_params(), oracle, FF)
    tr = sim.run(c, pulse_profile(2000.0, 25.0), initial=initial(2000.0), want_sensors=False)
    assert np.all(np.isfinite(tr.fuel_kg_s)) and np.all(np.isfinite(tr.lambda_cyl))
    for edge, win, _peak in edge_metrics(tr.time_s, tr.lambda_cyl, LAM_D, 25.0):
        assert win <= 0.01, f"edge at {edge} s: |mu| {100 * win:.2f} % in [edge+1, edge+5] s"


class ScaledInjector:
    """The plant receives ``scale`` x the controller's command (an injector flow error)."""

    def __init__(self, inner, scale: float):
        self.inner, self.scale, self.name = inner, scale, inner.name

    def reset(self):
        self.inner.reset()

    def step(self, sensors, dt_s):
        return self.scale * self.inner.step(sensors, dt_s)


def test_ten_percent_injector_error_is_learned_away(oracle):
    c = EcuController(load_ecu_params(), oracle, FF)
    tr = sim.run(ScaledInjector(c, 1.10), constant_profile(30.0, speed_rpm=2000.0, duration_s=6.0),
                 initial={"speed_rpm": 2000.0, "throttle_deg": 30.0}, want_sensors=False)
    early = tr.lambda_cyl[tr.time_s < 0.5] / LAM_D - 1.0
    assert np.min(early) < -0.03                                # the error shows before it is learnt
    tail = tr.lambda_cyl[tr.time_s > 4.0] / LAM_D - 1.0
    assert np.max(np.abs(tail)) < 0.002
    assert c.info.correction == pytest.approx(1 / 1.1 - 1, abs=0.002)


def test_take_over_from_the_pid_is_bumpless(oracle):
    prof = constant_profile(25.0, 80.0, duration_s=8.0)
    init = {"speed_rpm": 2200.0, "throttle_deg": 25.0, "lambda0": 1.02}
    ref = sim.run(make_controller("pid"), prof, initial=init, want_sensors=False)
    k_sw = 500
    sw = sim.SwitchingController(make_controller("pid"), EcuController(load_ecu_params(), oracle, FF), k_sw)
    tr = sim.run(sw, prof, initial=init, want_sensors=False)
    jump = tr.fuel_kg_s[k_sw] / tr.fuel_kg_s[k_sw - 1] - 1.0
    assert abs(jump) < 0.01, f"command jumped {100 * jump:+.3f} %"
    assert np.array_equal(tr.fuel_kg_s[:k_sw], ref.fuel_kg_s[:k_sw])
    dev = tr.lambda_cyl[k_sw:] / ref.lambda_cyl[k_sw:] - 1.0
    assert np.max(np.abs(dev)) < 0.01
    assert np.max(np.abs(tr.lambda_cyl[-100:] / LAM_D - 1.0)) < 0.002     # and the ecu holds the target after
