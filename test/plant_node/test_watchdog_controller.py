"""The bench plant's injector watchdog with a real controller node: the PID node is SIGKILLed mid-run, the plant
falls back to open-loop stoichiometric fuel (flagged), and a restarted PID node is activated and drives again."""
import json
import signal
import sys
import time
from pathlib import Path

import pytest

from engine_plant_node.core import layout as L

NODES = Path(__file__).parent / "nodes"
pytestmark = [pytest.mark.dds, pytest.mark.slow]


def _rows(path):
    return [json.loads(x) for x in Path(path).read_text().splitlines() if x.strip()] if Path(path).exists() else []


def _wait_for(path, pred, timeout_s):
    t_end = time.time() + timeout_s
    while time.time() < t_end:
        rows = _rows(path)
        hit = next((r for r in rows if pred(r)), None)
        if hit is not None:
            return hit, rows
        time.sleep(0.2)
    return None, _rows(path)


def test_controller_death_watchdog_and_restart(launch, node_cmd, tmp_path):
    out = tmp_path / "states.jsonl"
    plant = launch(node_cmd("engine_plant_node", "engine_plant_node", "--ros-args", "-p", "wait_for_peers_s:=20.0",
                            "-p", "watchdog_steps:=5", "-p", "injector_timeout_s:=0.05"), name="plant")
    ctrl = [sys.executable, "-m", "afr_controller_node.node", "--ros-args", "-r", "__node:=pid_a",
            "-p", "controller:=pid", "-p", "autostart:=activate"]
    pid = launch(ctrl, name="pid")
    launch([sys.executable, str(NODES / "script_input_node.py"), "--steps", "100000", "--out", str(out)],
           name="script")
    driving, _ = _wait_for(out, lambda r: r["step"] > 100 and r["fuel_source"] == "pid", 90)
    assert driving is not None, "the PID node never drove the injector"
    k_kill = _rows(out)[-1]["step"]
    pid.signal(signal.SIGKILL)
    fallback, rows = _wait_for(out, lambda r: r["step"] > k_kill and r["flags"] & L.FLAG_WATCHDOG, 60)
    assert fallback is not None, "the watchdog never took over"
    assert fallback["fuel_source"] == "watchdog"
    assert all(r["fuel_source"] in ("pid", "watchdog") for r in rows[1:])   # step 0 is "initial"
    k_fb = _rows(out)[-1]["step"]
    launch(ctrl, name="pid_restarted")
    back, _ = _wait_for(out, lambda r: r["step"] > k_fb and r["fuel_source"] == "pid", 90)
    assert back is not None, "the restarted PID node did not take over again"
    assert not back["flags"] & L.FLAG_WATCHDOG
    assert plant.running()
