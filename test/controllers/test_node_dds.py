"""Controller nodes over real DDS: lifecycle, live hand-over between processes, death and restart.

Success means: in lockstep every plant step gets exactly one injector command (never two sources for a step,
none missing while a controller is active); the switch takes effect from one step to the next; the command
changes by < 1 % at the switch; after the active node is killed the (test) plant's watchdog covers the missing
steps and a restarted node can be switched in and drives the plant again.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("afr_hil_msgs")
rclpy = pytest.importorskip("rclpy")

pytestmark = pytest.mark.dds

DOMAIN = os.environ.get("AFR_CTRL_TEST_DOMAIN", "43")
LOG_DIR = os.environ.get("AFR_CTRL_TEST_LOGS", "/tmp")


@pytest.fixture
def ros_env(monkeypatch):
    # test/conftest.py provides a per-test domain once it exists; until then our range is 40-49
    monkeypatch.setenv("ROS_DOMAIN_ID", os.environ.get("ROS_DOMAIN_ID_TEST", DOMAIN))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init(args=[])
    procs: list[subprocess.Popen] = []
    yield procs
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    rclpy.shutdown()


def start_node(procs, name: str, kind: str, autostart: str) -> subprocess.Popen:
    log = open(os.path.join(LOG_DIR, f"{name}.log"), "w")
    p = subprocess.Popen([sys.executable, "-m", "afr_controller_node.node", "--ros-args", "-r", f"__node:={name}",
                          "-p", f"controller:={kind}", "-p", f"autostart:={autostart}"],
                         stdout=log, stderr=subprocess.STDOUT, env=os.environ.copy())
    procs.append(p)
    return p


def switch(target: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "afr_controller_node.switch", target, "--timeout", "15"],
                          capture_output=True, text=True, env=os.environ.copy(), timeout=60)


def run_steps(plant, n: int) -> None:
    for _ in range(n):
        plant.step()


def sources(plant, k):
    return [c[0] for c in plant.cmds.get(k, [])]


def test_live_switch_and_restart(ros_env):
    from drive_cycle_node.core.profiles import constant_profile
    from lockstep_plant import LockstepPlant

    procs = ros_env
    start_node(procs, "pid_ctrl", "pid", "activate")
    start_node(procs, "fz_ctrl", "fuzzy_pid", "configure")
    plant = LockstepPlant(constant_profile(25.0, 80.0, duration_s=1e6), {"speed_rpm": 2500.0,
                                                                         "throttle_deg": 25.0})
    try:
        assert plant.wait_subscribers(2), "controller nodes did not subscribe to /engine/sensors"
        time.sleep(1.5)  # pid activates after its 1 s discovery wait
        run_steps(plant, 200)
        assert not plant.missing, f"missing commands before the switch: {plant.missing[:5]}"
        assert {s for k in range(50, 200) for s in sources(plant, k)} == {"/pid_ctrl"}

        # --- live switch while the plant keeps stepping (the CLI runs concurrently, as an operator would)
        cli = subprocess.Popen([sys.executable, "-m", "afr_controller_node.switch", "fuzzy_pid", "--timeout", "20"],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=os.environ.copy())
        t_end = time.monotonic() + 30
        while cli.poll() is None and time.monotonic() < t_end:
            plant.step()
        out = cli.communicate(timeout=5)[0]
        assert cli.returncode == 0, out
        run_steps(plant, 100)
        plant.settle_duplicates()
        steps = range(0, plant.k)
        multi = [k for k in steps if len(plant.cmds.get(k, [])) > 1]
        assert not multi, f"steps with two commands: {multi[:5]} {[plant.cmds[k] for k in multi[:2]]}"
        assert not [k for k in steps if k >= 150 and k not in plant.cmds], "a step without command"
        first_fz = min(k for k in steps if sources(plant, k) == ["/fz_ctrl"])
        assert all(sources(plant, k) == ["/pid_ctrl"] for k in range(150, first_fz))
        assert all(sources(plant, k) == ["/fz_ctrl"] for k in range(first_fz, plant.k))
        jump = plant.applied[first_fz] / plant.applied[first_fz - 1] - 1
        assert abs(jump) < 0.01, f"command jumped {100 * jump:.2f} % at the switch (step {first_fz})"

        # --- the active node dies: the plant's watchdog covers; a restarted node is switched in
        fz = procs[1]
        fz.send_signal(signal.SIGKILL)
        fz.wait(timeout=5)
        plant.timeout_s = 0.2
        run_steps(plant, 5)
        assert len(plant.missing) >= 5
        start_node(procs, "fz_ctrl2", "fuzzy_pid", "configure")
        time.sleep(2.0)
        run_steps(plant, 3)
        r = switch("/fz_ctrl2")
        assert r.returncode == 0, r.stdout + r.stderr
        plant.timeout_s = 2.0
        k0 = plant.k
        run_steps(plant, 50)
        assert {s for k in range(k0 + 2, plant.k) for s in sources(plant, k)} == {"/fz_ctrl2"}
        assert not [k for k in range(k0 + 2, plant.k) if k in plant.missing]
    finally:
        plant.close()
