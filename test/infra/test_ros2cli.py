"""The real ``ros2`` command (ros2cli 0.32.2, Jazzy) works with the bench, as on a full ROS 2 install.

Success means:
- after ``colcon build`` (session fixture ``colcon_ws``), ``ros2 pkg`` finds every package and executable in the
  install space, ``ros2 run`` starts every executable: the command-line tools print their usage, the nodes
  (NODE_RUNS) come up and show in ``ros2 node list``, ``ros2 param set/get`` changes the stoich injector's live ``afr_target`` (and a bad
  value is refused with the node's reason), and every node stops cleanly on SIGINT;
- ``ros2 interface show`` of every message and service prints its .msg/.srv file;
- on a real-time bench under ``afr-bench up`` (plant, drive cycle, two controllers, catalyst, recorder):
  ``ros2 node list`` shows exactly the scenario's nodes; ``ros2 topic echo --once`` gets one message, with every
  field of its type, on every contract topic (``typestore.BENCH_TOPICS`` = docs/ARCHITECTURE.md "Topics", but
  /clock, which the plant publishes in lockstep only); ``ros2 topic hz /engine/sensors`` measures 100 Hz (within 10 %); ``ros2 param
  get`` reads the plant's parameters and ``set`` is refused (they are read-only: the plant reads them once); ``ros2 service call`` of the
  active controller's switch service hands the injector to the standby controller (the plant's grant says so);
- no ``ros2`` daemon is left running (every verb that would start one gets ``--no-daemon``).
Skipped, with the reason, only where there is no ``ros2`` and no ros2cli wheels (ros2cli_util.require_ros2).
"""
from __future__ import annotations

import re
import signal
import subprocess
import sys
import textwrap
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
import yaml

import ros2cli_util as r2
from colcon_workspace import console_scripts

from afr_bench import procs
from afr_bench.bag import typestore

REPO = Path(__file__).resolve().parents[2]
MSGS = REPO / "msgs" / "afr_hil_msgs"
SPIN = ["--no-daemon", "--spin-time", "1"]      # daemon-less discovery time (LOCALHOST, the bench's Fast DDS profile)


@pytest.fixture(scope="module")
def ros2() -> str:
    return r2.require_ros2()


def _interfaces() -> list[str]:
    return sorted([f"afr_hil_msgs/msg/{p.stem}" for p in (MSGS / "msg").glob("*.msg")]
                  + [f"afr_hil_msgs/srv/{p.stem}" for p in (MSGS / "srv").glob("*.srv")])


def _nodes(ros2: str, env: dict[str, str]) -> set[str]:
    r = r2.run(ros2, ["node", "list", "--no-daemon", "--spin-time", "2"], env)
    assert r.returncode == 0, r.stderr
    return set(r.stdout.split())


def _wait_for_nodes(ros2: str, env: dict[str, str], expected: set[str], timeout_s: float = 60.0) -> set[str]:
    deadline = time.monotonic() + timeout_s
    seen: set[str] = set()
    while time.monotonic() < deadline:
        seen = _nodes(ros2, env)
        if expected <= seen:
            break
    return seen


# ------------------------------------------------------------------------------------------- availability
def test_without_ros2_the_tests_skip_only_when_there_are_no_wheels(monkeypatch, tmp_path):
    monkeypatch.setattr(r2, "find_ros2", lambda: None)
    monkeypatch.setattr(r2, "wheel_dirs", lambda: [tmp_path / "none"])
    with pytest.raises(pytest.skip.Exception, match="no `ros2` command.*ros2cli wheels"):
        r2.require_ros2()
    (tmp_path / "none").mkdir()
    (tmp_path / "none" / "ros2cli-0.32.2-py3-none-any.whl").write_bytes(b"")
    with pytest.raises(pytest.fail.Exception, match="wheels are at .* but no `ros2` is installed"):
        r2.require_ros2()


def test_bootstrap_and_tests_look_for_the_wheels_in_the_same_places(monkeypatch):
    """scripts/bootstrap.sh stage 6 and ros2cli_util.wheel_dirs agree (env var, ../shared beside the repo, /work)."""
    monkeypatch.setenv(r2.WHEELS_ENV, "/x/wheels")
    text = (REPO / "scripts" / "bootstrap.sh").read_text()
    assert '"${AFR_HIL_ROS2CLI_WHEELS:-}" "$ROOT/../shared/wheels/ros2cli" /work/shared/wheels/ros2cli' in text
    assert r2.wheel_dirs() == [Path("/x/wheels"), REPO.parent / "shared" / "wheels" / "ros2cli",
                               Path("/work/shared/wheels/ros2cli")]


# ------------------------------------------------------------------------------------------- interfaces
def test_interface_show_prints_every_message_and_service(ros2, module_ros_env):
    env = dict(module_ros_env, AMENT_PREFIX_PATH=sys.prefix)   # the venv holds afr_hil_msgs (bootstrap stage 4)
    r = r2.run(ros2, ["interface", "package", "afr_hil_msgs"], env)
    assert r.returncode == 0, r.stderr
    assert sorted(r.stdout.split()) == _interfaces()
    for name in _interfaces():
        r = r2.run(ros2, ["interface", "show", name], env)
        assert r.returncode == 0, f"{name}: {r.stderr}"
        # nested types are expanded below their field, indented by tabs; the rest is the file as written
        own = [line for line in r.stdout.splitlines() if not line.startswith("\t")]
        path = MSGS / name.split("/")[1] / f"{name.split('/')[2]}.{name.split('/')[1]}"
        assert own == path.read_text().splitlines(), name


# ------------------------------------------------------------------------------------------- colcon + ros2 run
NODE_RUNS = {  # package executable -> (its node name, ROS arguments that keep it alone and running)
    ("engine_plant_node", "engine_plant_node"): ("/engine_plant", ["-p", "mode:=realtime"]),
    ("engine_plant_node", "stoich_injector_node"): ("/stoich_injector", []),
    ("afr_controller_node", "afr_controller_node"): ("/afr_controller", ["-p", "controller:=pid"]),
    ("catalyst_node", "catalyst_node"): ("/catalyst_node", []),
    ("drive_cycle_node", "drive_cycle_node"): ("/drive_cycle_node", [
        "-p", "mode:=realtime", "-p", "scenario:=step_5_3_3", "-p", "exit_on_finish:=false"]),
    ("ecu_bridge_node", "ecu_bridge_node"): ("/ecu_bridge", ["-p", "interface:=virtual", "-p", "channel:=ros2cli"]),
}   # every other executable is a command-line tool that answers --help


def _executables(ws) -> set[tuple[str, str]]:
    return {(p.parent.name, exe) for p in (ws.sources / "src").glob("*/setup.py") for exe in console_scripts(p)}


@pytest.mark.slow
def test_ros2_pkg_finds_every_package_and_executable_of_the_colcon_install(ros2, colcon_ws, ros_env):
    env = colcon_ws.env_for(ros_env)
    expected = _executables(colcon_ws)
    r = r2.run(ros2, ["pkg", "executables"], env)
    assert r.returncode == 0, r.stderr
    listed = {tuple(line.split()) for line in r.stdout.splitlines() if line.strip()}
    assert expected <= listed, f"missing: {sorted(expected - listed)}"
    for pkg in sorted({p for p, _ in expected} | {"afr_hil_msgs"}):
        r = r2.run(ros2, ["pkg", "prefix", pkg], env)
        assert r.returncode == 0 and Path(r.stdout.strip()) == colcon_ws.install / pkg, (pkg, r.stdout, r.stderr)


def _help(ros2, env, pkg, exe):
    """``ros2 run PKG EXE --help``, or the AssertionError of a run that did not finish in 60 s."""
    try:
        return r2.run(ros2, ["run", pkg, exe, "--help"], env, timeout=60)
    except AssertionError as e:
        return e


@pytest.mark.slow
@pytest.mark.dds
# catalyst_node once exited -11 (SIGSEGV, after its summary line: in rclpy's shutdown) on the SIGINT, in 1 of ~6
# runs of this test (12 of 12 clean alone; Python nodes on Jazzy, cf. ros-controls/ros2_controllers#1933). Rerun
# while that cause is open: a node that does not stop cleanly twice in a row still fails.
@pytest.mark.flaky(reruns=1)
def test_ros2_run_starts_every_executable(ros2, colcon_ws, ros_env, launch):
    env = colcon_ws.env_for(ros_env)
    execs = _executables(colcon_ws)
    assert set(NODE_RUNS) <= execs, f"NODE_RUNS names executables that do not exist: {set(NODE_RUNS) - execs}"
    # the nodes first (they take seconds to come up), the command-line tools while they do
    nodes = {name: launch([ros2, "run", pkg, exe, "--ros-args", *args], name=exe, env=env)
             for (pkg, exe), (name, args) in NODE_RUNS.items()}
    tools = sorted(execs - set(NODE_RUNS))
    with ThreadPoolExecutor(max_workers=len(tools)) as pool:   # at once: each is seconds of Python start-up
        helps = list(pool.map(lambda t: _help(ros2, env, *t), tools))
    for (pkg, exe), r in zip(tools, helps):
        if isinstance(r, AssertionError):   # a node, not a tool
            raise AssertionError(f"{pkg} {exe} does not answer --help: if it is a node, add it to NODE_RUNS\n{r}")
        assert r.returncode == 0 and r.stdout.startswith("usage:"), \
            f"ros2 run {pkg} {exe} --help:\n{r.stdout}{r.stderr}"

    seen = _wait_for_nodes(ros2, env, set(nodes))
    assert set(nodes) <= seen, f"not in `ros2 node list`: {sorted(set(nodes) - seen)}; seen {sorted(seen)}"
    for name, p in nodes.items():
        assert p.running(), f"{name} exited: {p.log_text()[-2000:]}"

    # the stoich injector's afr_target is live (its set-parameters callback validates and applies it)
    r = r2.run_on_node(ros2, ["param", "set", "/stoich_injector", "afr_target", "14.0"], env)
    assert r.returncode == 0 and "Set parameter successful" in r.stdout, r.stdout + r.stderr
    r = r2.run_on_node(ros2, ["param", "set", "/stoich_injector", "afr_target", "-1.0"], env)
    assert "Setting parameter failed: afr_target must be within 5.0..30.0" in r.stdout + r.stderr, \
        r.stdout + r.stderr
    r = r2.run_on_node(ros2, ["param", "get", "/stoich_injector", "afr_target"], env)
    assert r.returncode == 0 and r.stdout.strip() == "Double value is: 14.0", r.stdout + r.stderr

    procs.stop_all(list(nodes.values()), timeout_s=15.0)
    for name, p in nodes.items():
        assert p.exited_cleanly(), f"{name}: {procs.describe_exit(p.poll())}\n{p.log_text()[-2000:]}"
    assert not r2.stop_daemon(ros2, env), "a ros2 daemon was started"


# ------------------------------------------------------------------------------------------- a live bench
BENCH_NODES = {"/recorder", "/catalyst", "/pid_ctrl", "/fz_ctrl", "/drive_cycle", "/engine_plant"}


class Bench:
    def __init__(self, proc: procs.NodeProcess, env: dict[str, str]):
        self.proc, self.env = proc, env

    def wait_for(self, text: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while text not in self.proc.log_text():
            assert self.proc.running(), f"afr-bench up exited:\n{self.proc.log_text()[-4000:]}"
            assert time.monotonic() < deadline, f"no {text!r} in {timeout_s} s:\n{self.proc.log_text()[-4000:]}"
            time.sleep(0.2)


@pytest.fixture(scope="module")
def bench(ros2, module_ros_env, tmp_path_factory):
    """``afr-bench up`` of a real-time bench that runs until the module is done (SIGINT then)."""
    tmp = tmp_path_factory.mktemp("ros2cli_bench")
    scenario = tmp / "bench.yaml"
    scenario.write_text(textwrap.dedent(f"""\
        name: ros2cli_bench
        nodes:
          - name: recorder
            cmd: [python, -m, afr_bench.bag.recorder, "{tmp / 'bag'}", --compression, none]
          - {{name: catalyst, pkg: catalyst_node, exe: catalyst_node}}
          - name: pid_ctrl
            pkg: afr_controller_node
            exe: afr_controller_node
            parameters: {{controller: pid, autostart: activate, desired_afr: 14.7}}
          - name: fz_ctrl
            pkg: afr_controller_node
            exe: afr_controller_node
            parameters: {{controller: fuzzy_pid, autostart: configure, desired_afr: 14.7}}
          - name: drive_cycle
            pkg: drive_cycle_node
            exe: drive_cycle_node
            parameters: {{scenario: ece15, mode: realtime, exit_on_finish: false}}
          - name: engine_plant
            pkg: engine_plant_node
            exe: engine_plant_node
            # a fault of zero size: /plant/fault_events (published only on a fault's edges) carries a message
            parameters: {{mode: realtime, faults: "[{{kind: maf_bias, start_s: 0.5, magnitude: 0.0}}]"}}
        end: {{duration_s: 600}}
        """))
    env = dict(module_ros_env, AMENT_PREFIX_PATH=sys.prefix)
    proc = procs.start_node("up", [sys.executable, "-m", "afr_bench.cli", "up", str(scenario),
                                   "--log-dir", str(tmp / "logs")], tmp, env=env)
    b = Bench(proc, env)
    try:
        b.wait_for("injector grant: /pid_ctrl", 90.0)   # the plant runs and the active controller drives it
        b.wait_for("configured: controller=fuzzy_pid", 30.0)
        yield b
    finally:
        procs.stop_all([proc], timeout_s=30.0)
        leftover = r2.stop_daemon(ros2, env)
        if not proc.exited_cleanly() or leftover:
            print(f"\n----- afr-bench up ({procs.describe_exit(proc.poll())}), daemon left: {leftover} -----\n"
                  f"{proc.log_text()[-4000:]}")


@pytest.mark.dds
def test_node_list_shows_every_node_of_the_scenario(ros2, bench):
    seen = _wait_for_nodes(ros2, bench.env, BENCH_NODES, timeout_s=30.0)
    assert seen == BENCH_NODES


@pytest.mark.dds
def test_topic_echo_once_gets_every_topic(ros2, bench):
    topics = {t: ty for t, ty in typestore.BENCH_TOPICS.items() if t != "/clock"}
    runs = {}
    for topic, typename in topics.items():   # all at once: each waits for discovery and one message
        # latched topics: their last sample; per-step ones volatile (their writers' 20 s of history is for a
        # late recorder, and echo would otherwise print its oldest sample)
        qos = (["--qos-reliability", "reliable", "--qos-durability", "transient_local"]
               if topic in typestore.TRANSIENT_LOCAL_TOPICS else ["--qos-durability", "volatile"])
        # --no-lost-messages: a late reader's "message was lost" report is about its own queue, not the bench
        runs[topic] = subprocess.Popen([ros2, "topic", "echo", "--once", *SPIN, "--timeout", "40", *qos,
                                        "--no-lost-messages",
                                        topic, typename], env=bench.env, stdout=subprocess.PIPE,
                                       stderr=subprocess.PIPE, text=True, start_new_session=True)
    failures = []
    for topic, p in runs.items():
        try:
            out, err = p.communicate(timeout=90)
        except subprocess.TimeoutExpired:
            p.kill()
            out, err = p.communicate()
        doc = yaml.safe_load(out.split("\n---")[0]) if out.strip() else None
        fields = set(typestore.rclpy_class(topics[topic]).get_fields_and_field_types())
        if not isinstance(doc, dict) or set(doc) != fields:
            failures.append(f"{topic} (rc {p.returncode}): got {sorted(doc) if isinstance(doc, dict) else doc!r},"
                            f" want {sorted(fields)}\n{out[-800:]}{err[-800:]}")
    assert not failures, "\n".join(failures)


@pytest.mark.dds
def test_topic_hz_of_the_sensors_is_100_hz(ros2, bench):
    p = subprocess.Popen([ros2, "topic", "hz", "/engine/sensors"], env=bench.env, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, start_new_session=True)
    time.sleep(10.0)   # ~2 s discovery, then the average over every message since the first
    p.send_signal(signal.SIGINT)
    try:
        out, _ = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    rates = [float(x) for x in re.findall(r"average rate: ([0-9.]+)", out)]
    windows = [int(x) for x in re.findall(r"window: (\d+)", out)]
    assert rates and windows[-1] >= 300, out[-2000:]
    assert 90.0 <= rates[-1] <= 110.0, f"{rates[-1]} Hz over {windows[-1]} messages:\n{out[-1500:]}"


@pytest.mark.dds
def test_param_get_and_set_on_the_plant(ros2, bench):
    r = r2.run_on_node(ros2, ["param", "get", "/engine_plant", "mode"], bench.env)
    assert r.returncode == 0 and r.stdout.strip() == "String value is: realtime", r.stdout + r.stderr
    # the plant reads its parameters once at start: they are read-only, a live set is refused (valid value or not)
    for value in ("50.0", "fast"):
        r = r2.run_on_node(ros2, ["param", "set", "/engine_plant", "publish_rate_hz", value], bench.env)
        assert "Setting parameter failed" in r.stdout + r.stderr and "read-only" in r.stdout + r.stderr, \
            r.stdout + r.stderr
    r = r2.run_on_node(ros2, ["param", "get", "/engine_plant", "publish_rate_hz"], bench.env)
    assert r.stdout.strip() == "Double value is: 100.0", r.stdout + r.stderr
    r = r2.run_on_node(ros2, ["param", "list", "/engine_plant"], bench.env)
    assert {"mode", "publish_rate_hz", "watchdog_steps", "fail_on"} <= set(r.stdout.split()), r.stdout


@pytest.mark.dds
@pytest.mark.flaky(reruns=0)   # not repeatable: the switch happens once on the module's bench
def test_service_call_switches_the_active_controller(ros2, bench):
    r = r2.run(ros2, ["service", "call", "/pid_ctrl/switch_controller", "afr_hil_msgs/srv/SwitchController",
                      "{target: /fz_ctrl}"], bench.env)
    assert r.returncode == 0, r.stdout + r.stderr
    m = re.search(r"SwitchController_Response\(success=(\w+), message='([^']*)', switched_at_step=(\d+)\)",
                  r.stdout)
    assert m and m.group(1) == "True" and int(m.group(3)) > 0, r.stdout
    # the plant's latched grant names the new owner once the hand-over is done
    r = r2.run(ros2, ["topic", "echo", "--once", *SPIN, "--timeout", "30", "--qos-reliability", "reliable",
                      "--qos-durability", "transient_local", "--filter", "m.owner == '/fz_ctrl'",
                      "/plant/injector_grant", "afr_hil_msgs/msg/InjectorGrant"], bench.env)
    grant = yaml.safe_load(r.stdout.split("\n---")[0]) if r.stdout.strip() else None
    assert isinstance(grant, dict) and grant["owner"] == "/fz_ctrl", r.stdout + r.stderr
    # the hand-over itself, from the plant's log: the first grant to /fz_ctrl came from /pid_ctrl at the switch
    # step or later. The latched grant is only the newest: in real time on 2 cores a controller can stall 3 steps
    # and claim again after the watchdog, "before" itself (seen in a fresh clone: /fz_ctrl silent at 4449, back)
    bench.wait_for("injector grant: /fz_ctrl", 30.0)
    first = re.search(r"injector grant: /fz_ctrl from step (\d+) \((\w+); before: ([^)]*)\)", bench.proc.log_text())
    assert first and first.group(3) == "/pid_ctrl" and int(first.group(1)) >= int(m.group(3)), first
    assert grant["previous_owner"] in ("/pid_ctrl", "/fz_ctrl") and grant["since_step"] >= int(first.group(1)), grant
