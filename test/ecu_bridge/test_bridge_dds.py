"""The ECU bridge over real processes, real DDS and the CAN link, in real time (issue 14 "Done when", short
versions; bench/can_loop_bench.py runs the full ECE-15 and the comparisons without the bridges).

- HIL direction: the plant (5.3.3 step profile) -> ``ecu_on_can`` bridge -> CAN -> ``virtual_ecu`` (PID, a
  CAN-only process). Success: the plant grants the injector to the bridge, the ECU's commands reach it for
  >= 90 % of the steps, the virtual ECU never loaded rclpy and rejected no frame, and the PID holds lambda within
  3 % of its target in the steady part before the step.
- Back to back with a live swap and a cut link: plant -> ``ecu_on_can`` -> CAN -> ``engine_on_can`` -> PID, then
  fuzzy PID after a live swap behind the bridge (the controllers in a ROS world of their own); the test cuts
  the bus for 3 s and restores it. Success: the swap happens at its step, the plant's watchdog takes the injector
  within 3 control steps of the last command before the cut, lambda stays in [0.8, 1.3] over the cut and the
  second after it, and after the restore the bridge holds the grant again with no process restarted.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from afr_bench.bag.reader import topic_arrays

REPO = Path(__file__).resolve().parents[2]
AFR_BENCH = [sys.executable, "-m", "afr_bench.cli"]
pytestmark = [pytest.mark.dds, pytest.mark.slow]


def _scenario(tmp_path: Path, name: str, edit, end: dict | None = None) -> Path:
    doc = yaml.safe_load((REPO / "scenarios" / name).read_text())
    nodes = {n["name"]: n for n in doc["nodes"]}
    edit(nodes)
    if end is not None:
        doc["end"] = end
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _up(scenario: Path, run_dir: Path, env: dict, duration_s: float) -> subprocess.Popen:
    return subprocess.Popen(AFR_BENCH + ["up", str(scenario), "--duration", str(duration_s), "--log-dir",
                                         str(run_dir)], env=env, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


def _finish(p: subprocess.Popen, timeout_s: float) -> str:
    try:
        out, _ = p.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, _ = p.communicate()
        pytest.fail("afr-bench up did not finish:\n" + out[-4000:])
    assert p.returncode == 0, out[-6000:]
    return out


def test_hil_direction_with_the_can_only_virtual_ecu(tmp_path, ros_env):
    def edit(n):
        n["engine_plant"]["parameters"]["duration_s"] = 10.0
        n["hil_bridge"]["parameters"]["can_log"] = ""
    # the run ends with the plant's 10 s, however long its start takes (a 17-s wall cap cut it at 617 steps
    # in a fresh clone's suite on 2 workers: the plant had started ~11 s after the scenario)
    sc = _scenario(tmp_path, "can_hil_step.yaml", edit,
                   end={"node": "engine_plant", "timeout_s": 80, "shutdown_timeout_s": 10})
    run = tmp_path / "run"
    out = _finish(_up(sc, run, ros_env, 80.0), 120)
    summary = json.loads(re.search(r"virtual_ecu summary (\{.*\})", out).group(1))
    assert summary["rclpy_loaded"] is False and summary["rejected"] == {}, summary
    st = topic_arrays(run / "bag", "/engine/state", ["step", "time_s", "lambda_cylinder"])
    cmd = topic_arrays(run / "bag", "/plant/injector_cmd", ["step"])
    grants = [g for g in _grants(run / "bag")]
    n = len(st["step"])
    assert n > 700, n
    assert grants and grants[0][0] == "/hil_bridge"
    assert len(np.unique(cmd["step"])) >= 0.9 * n, (len(cmd["step"]), n)
    steady = (st["time_s"] > 2.5) & (st["time_s"] < 9.0)
    err = np.abs(st["lambda_cylinder"][steady] / 1.00136 - 1.0)   # lambda_d of desired AFR 14.7 (14.68 stoich)
    assert steady.sum() > 500 and np.percentile(err, 95) < 0.03, np.percentile(err, 95)


def _grants(bag):
    from afr_bench.bag import typestore as ts
    from afr_bench.bag.reader import read_messages
    for m in read_messages(bag, ["/plant/injector_grant"]):
        g = ts.decode(m.typename, m.data)
        yield g.owner, int(g.since_step), int(g.reason)


def test_back_to_back_loop_live_swap_and_cut_link(tmp_path, ros_env):
    def edit(n):
        n["engine_plant"]["parameters"]["duration_s"] = 21.0
        n["swap"]["cmd"][n["swap"]["cmd"].index("--at-step") + 1] = "300"
        for b in ("hil_bridge", "ecu_bridge"):
            n[b]["parameters"]["can_log"] = ""
    # the run ends with the plant's 21 s, however long its start takes (a 34-s wall cap was the plant's run plus
    # ~10.5 s of start in a fresh clone's suite; 28 s had ended it 94 steps short of the last check's 300)
    sc = _scenario(tmp_path, "can_loop_ece15.yaml", edit,
                   end={"node": "engine_plant", "timeout_s": 90, "shutdown_timeout_s": 10})
    run = tmp_path / "run"
    p = _up(sc, run, ros_env, 90.0)
    pid_file = run / "can" / "pid"
    deadline = time.monotonic() + 30
    while not pid_file.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    link_pid = int(pid_file.read_text())
    # cut ~2.5 s after the swap at step 300 and restore 3 s later: all of it in ECE-15's first idle (0-11 s), as
    # the input node is clocked by the plant's steps. Cut at ~12 s, the cut began on the first tip-in, whose lean
    # excursion (lambda 1.30-1.34 in the steps before the watchdog took over, measured) is not the bridge's. Not
    # at the swap itself: the release, not the cut, would take the grant.
    swap_log = run / "swap.log"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (swap_log.is_file() and "switched" in swap_log.read_text()):
        time.sleep(0.1)
    assert "switched" in swap_log.read_text(), "the swap at step 300 did not happen"
    time.sleep(2.5)
    os.kill(link_pid, signal.SIGUSR1)
    time.sleep(3.0)
    os.kill(link_pid, signal.SIGUSR2)
    out = _finish(p, 150)
    assert "switched" in out and "/fuzzy_ctrl" in out
    st = topic_arrays(run / "bag", "/engine/state", ["step", "lambda_cylinder"])
    cmd = topic_arrays(run / "bag", "/plant/injector_cmd", ["step", "controller_name"])
    grants = list(_grants(run / "bag"))
    names = cmd["controller_name"]
    assert "can:pid" in names and "can:fuzzy_pid" in names             # the swap, seen through the ECU heartbeat
    # the cut: the longest gap between commanded steps is the 3 s without a bus
    steps = np.unique(cmd["step"])
    gaps = np.diff(steps)
    i = int(np.argmax(gaps))
    assert 200 <= gaps[i] <= 450, gaps[i]
    last_before = int(steps[i])
    # lambda over the cut and 1 s after the restore, or up to the driver's next throttle move if that comes sooner
    # (at least 0.2 s): the controllers' own tip-in/out excursions on ECE-15 -- PID down to 0.66 at the 6-8 s gear
    # change, fuzzy 0.73 at the 23-s tip-out, with or without the bridges -- are not the bridge's
    restore = last_before + int(gaps[i])
    th = topic_arrays(run / "bag", "/plant/throttle_cmd", ["step", "throttle_deg"])
    after = th["step"] >= restore
    moved = th["step"][after][np.abs(th["throttle_deg"][after] - th["throttle_deg"][after][0]) > 0.2]
    end = max(restore + 20, min(restore + 100, int(moved[0]) if moved.size else restore + 100))
    window = (st["step"] >= last_before) & (st["step"] <= end)
    lam = st["lambda_cylinder"][window]
    assert window.sum() >= gaps[i] + 20 and lam.min() >= 0.8 and lam.max() <= 1.3, (lam.min(), lam.max(),
                                                                                   end - restore)
    silent = [g for g in grants if g[0] == "" and g[2] == 2 and g[1] > last_before - 5]
    assert silent and silent[0][1] <= last_before + 4, (last_before, grants)   # watchdog within 3 steps
    back = [g for g in grants if g[0] == "/hil_bridge" and g[1] > last_before]
    assert back, grants                                                      # closed loop again
    assert steps[-1] > steps[i + 1] + 300                                    # and stays so to the end
    counts = re.findall(r"reconnects (\d+)", out)                          # both bridges' summaries
    assert len(counts) == 2 and counts == ["0", "0"], counts                  # a cut bus is not a lost adapter
