"""Table builder of afr_bench.experiments on synthetic metrics with hand-checkable values.

Success: the numbers in the markdown/CSV tables are exactly the afr_bench.metrics values of hand-made AFR
records (no metric is recomputed by the table code), the thesis's values sit next to ours, the "comparison"
percentages are the thesis's reduction rule, and a failed run shows up as a row that says so.
"""
from __future__ import annotations

import csv
import io
import math

import numpy as np
import pytest

from afr_bench import metrics as M
from afr_bench.experiments import tables

T = np.round(np.arange(0.0, 10.0, 0.01), 2)   # 1000 samples at the thesis's 0.01 s


def lean_pulse(height_afr: float, t0: float = 2.0, width_s: float = 1.0) -> np.ndarray:
    afr = np.full(T.size, 14.7)
    afr[(T >= t0) & (T < t0 + width_s - 1e-9)] = 14.7 + height_afr
    return afr


def run(name: str, height_afr: float) -> M.RunMetrics:
    return M.compute_run_metrics(name, T, lean_pulse(height_afr), 14.7, stoich_afr=14.7)


def test_values_are_the_metrics_and_hand_checkable():
    # 1 s at +0.147 AFR = lambda error 0.01 for 100 samples -> 100 * 0.01 * 0.01 s = 0.01 lambda*s
    pid, fuzzy = run("pid_tuned", 0.147), run("fuzzy_pid", 0.0735)
    assert pid.lambda_error_integral_s == pytest.approx(0.01, rel=1e-9)
    assert fuzzy.lambda_error_integral_s == pytest.approx(0.005, rel=1e-9)
    rows = tables.make_rows({"pid_tuned": pid, "fuzzy_pid": fuzzy}, {"pid_tuned": "PID", "fuzzy_pid": "Fuzzy"})
    md = tables.markdown(rows, "transient", "fig5_13/torque_100nm")
    lines = [l for l in md.splitlines() if l.startswith("| PID ")]
    assert len(lines) == 1
    cells = [c.strip() for c in lines[0].strip("|").split("|")]
    # ours: integration, up max, down max, max error, std; then the thesis's table 5.4 values
    assert cells[1] == "0.0100" and cells[2] == "14.8470" and cells[3] == "14.7000"
    assert cells[4] == "+0.1470"
    assert "0.3550" in cells and "15.5007" in cells and "14.2295" in cells


def test_comparison_is_the_thesis_reduction_rule():
    rows = tables.make_rows({"pid_tuned": run("pid_tuned", 0.147), "fuzzy_pid": run("fuzzy_pid", 0.0735)}, {})
    c = tables.comparison(rows, "pid_tuned", "fuzzy_pid", 14.7)
    assert c["lambda_error_integral_s"] == pytest.approx(50.0)      # 0.01 -> 0.005
    assert c["up_peak_afr"] == pytest.approx(50.0)                  # 0.147 -> 0.0735 above the target
    assert c["max_error_afr"] == pytest.approx(50.0)
    assert c["down_peak_afr"] is None                               # down peak = target: undefined, not 0 %
    md = tables.comparison_markdown(rows, [("pid_tuned", "fuzzy_pid")], 14.7, {})
    assert "+50.0 %" in md


def test_step_table_settling_and_not_settled():
    afr = np.full(T.size, 14.7)
    afr[T >= 5.0] = 13.0                                            # rich step at 5 s ...
    afr[T >= 6.5] = 14.7                                            # ... back in the band at 6.5 s
    settled = M.compute_run_metrics("pid_tuned", T, afr, 14.7, t_disturbance_s=5.0)
    off = np.where(T >= 5.0, 15.3, 14.7)                            # 4 % lean to the end: never settles
    never = M.compute_run_metrics("no_feedback", T, off, 14.7, t_disturbance_s=5.0)
    rows = tables.make_rows({"no_feedback": never, "pid_tuned": settled}, {})
    md = tables.markdown(rows, "step", "step")
    assert "not settled" in md.splitlines()[2]
    line = md.splitlines()[3]
    # last outside sample 6.49 s (|e| = 1.7/14.7 = 0.1156), inside at 6.50 s: entry interpolated at
    # 6.49 + (0.1156 - 0.01) / 0.1156 * 0.01 = 6.4991 s -> 1.499 s after the step
    assert "1.499" in line and "-1.7000" in line and "1.800" in line and "-0.3390" in line


def test_failed_run_and_csv():
    rows = tables.make_rows({"pid_tuned": run("pid_tuned", 0.147), "nn": None}, {}, {"nn": "plant exit code 1"})
    md = tables.markdown(rows, "cycle", "cycles/nedc")
    assert "run failed: plant exit code 1" in md
    text = tables.csv_text([("fig5_13", "torque_100nm", r) for r in rows])
    recs = list(csv.DictReader(io.StringIO(text)))
    assert [r["controller"] for r in recs] == ["pid_tuned", "nn"]
    assert math.isclose(float(recs[0]["lambda_error_integral_s"]), 0.01, rel_tol=1e-9)
    assert recs[1]["status"] == "plant exit code 1" and recs[1]["lambda_error_integral_s"] == ""


def test_excluded_samples_are_reported():
    afr = lean_pulse(0.147)
    valid = np.ones(T.size, bool)
    valid[500:520] = False                                          # 20 fuel-cut steps
    m = M.compute_run_metrics("pid_tuned", T, afr, 14.7, valid=valid)
    rows = tables.make_rows({"pid_tuned": m}, {})
    assert rows[0].excluded_samples == 20
    assert tables.markdown(rows, "transient").splitlines()[2].rstrip(" |").endswith("20")
