"""Shared pytest setup: markers, a unique ROS domain per DDS test, the ROS environment, a node-process launcher.

Fixtures
- ``ros_domain_id``: a ROS_DOMAIN_ID in 1..101 held exclusively (lock file) for the test, so tests (and parallel
  sessions on the same machine) never see each other's nodes.
- ``ros_env``: a complete environment dict for child processes: ``ROS_DOMAIN_ID`` (from ``ros_domain_id``),
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, ``RMW_IMPLEMENTATION=rmw_fastrtps_cpp``,
  ``FASTRTPS_DEFAULT_PROFILES_FILE`` (config/fastdds_localhost.xml: more initial announcements, faster matching),
  ``PYTHONUNBUFFERED=1``.
- ``module_ros_env`` (module): the same on a domain held for the whole test module.
- ``launch``: ``launch(cmd, name=..., env=None) -> afr_bench.procs.NodeProcess``; output goes to
  ``<tmp_path>/logs/<name>.log``; on teardown every process group is SIGINTed, then SIGKILLed. Logs of a failed
  test are printed.
- ``node_cmd``: ``node_cmd(pkg, exe, *args)`` -> argv that runs a package executable (like ``ros2 run``).
- ``colcon_ws`` (session): one ``colcon build`` of msgs/ + src/ into a scratch folder
  (test/infra/colcon_workspace.py).

Markers: ``slow`` (end-to-end runs, colcon build), ``dds`` (real processes over real DDS).
Once per session ``<venv>/bin/fastdds shm clean`` removes shared-memory files that killed nodes left behind
(leftovers slow down discovery).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
# Every process of the test run, this one included, stays on this host.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
if os.environ.get("AFR_HIL_MULTI_HOST", "") not in {"1", "true", "yes", "on"}:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"



# Test modules are imported with pytest's importlib mode (set below), so equal basenames in different areas
# (test/drive_cycle/test_node_dds.py, test/controllers/test_node_dds.py) do not clash. That mode does not put a
# test's directory on sys.path, so the areas' helper modules (ctrl_helpers.py, bagtest_util.py, ...) are made
# importable here: keep helper module names unique across test/.
for _area in sorted(p for p in Path(__file__).resolve().parent.iterdir() if p.is_dir() and not p.name.startswith((".", "_"))):
    if str(_area) not in sys.path:
        sys.path.append(str(_area))


def pytest_configure(config):
    if config.getoption("importmode", "prepend") == "prepend":
        config.option.importmode = "importlib"
    config.addinivalue_line("markers", "slow: slow end-to-end test (real runs, colcon build)")
    config.addinivalue_line("markers", "dds: starts real processes that talk over DDS (unique ROS_DOMAIN_ID)")


def pytest_collection_modifyitems(config, items):
    # A DDS test is real processes on this shared 2-core machine, where scheduling and discovery times vary: one
    # failure that does not repeat is rerun once and named in the summary (-raR: "rerun test summary info"; "N rerun"); a failure
    # that repeats fails the suite. A test that cannot repeat (a module fixture's state it changes) says reruns=0. Five CI runs in a row each failed on one different one-off (README, "Two commands").
    for item in items:
        if item.get_closest_marker("dds") is not None and item.get_closest_marker("flaky") is None:
            item.add_marker(pytest.mark.flaky(reruns=1))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    setattr(item, f"rep_{rep.when}", rep)


def _fastdds_shm_clean() -> None:
    tool = Path(sys.prefix) / "bin" / "fastdds"
    if not tool.exists():
        return
    try:
        subprocess.run([str(tool), "shm", "clean"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       timeout=30, check=False)
    except (OSError, subprocess.TimeoutExpired):
        pass


@pytest.fixture(scope="session", autouse=True)
def _clean_dds_shared_memory():
    _fastdds_shm_clean()
    yield


@pytest.fixture(scope="session")
def colcon_ws(tmp_path_factory, request):
    """One `colcon build` of msgs/ + src/ per test run (test/infra/colcon_workspace.py), shared by
    test_colcon.py and test_ros2cli.py, and by the xdist workers; a failed build fails each test that needs it
    with colcon's output."""
    import colcon_workspace as cw  # test/infra helper (on sys.path, see above)
    from afr_bench import procs

    if hasattr(request.config, "workerinput"):   # an xdist worker: the workers' basetemps share a parent
        return cw.build_shared(tmp_path_factory.getbasetemp().parent / "colcon_shared", procs.ros_env())
    return cw.build(tmp_path_factory.mktemp("colcon"), procs.ros_env())


@pytest.fixture
def ros_domain_id() -> int:
    from afr_bench import domains   # the one allocator: tests, experiments and benchmarks never share a domain

    domain, fd = domains.acquire()
    try:
        yield domain
    finally:
        domains.release(fd)


def _test_ros_env(domain_id: int) -> dict[str, str]:
    from afr_bench import procs

    env = procs.ros_env(domain_id=domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"   # tests never leave the host, multi-host or not
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env


@pytest.fixture
def ros_env(ros_domain_id) -> dict[str, str]:
    return _test_ros_env(ros_domain_id)


@pytest.fixture(scope="module")
def module_ros_env() -> dict[str, str]:
    """``ros_env`` on a domain held for a whole test module (one bench shared by several tests)."""
    from afr_bench import domains

    domain, fd = domains.acquire()
    try:
        yield _test_ros_env(domain)
    finally:
        domains.release(fd)


@pytest.fixture
def rclpy_ctx(ros_env, monkeypatch):
    """rclpy in this process on the test's exclusive domain (ros_env); shut down after the test (unless the test
    shut the default context down itself)."""
    import rclpy

    for k, v in ros_env.items():
        if k.startswith(("ROS_", "RMW_", "FASTRTPS_")):
            monkeypatch.setenv(k, v)
    rclpy.init(args=[])
    yield
    rclpy.try_shutdown()


@pytest.fixture
def node_cmd():
    from afr_bench import procs

    def make(pkg: str, exe: str, *args: str) -> list[str]:
        return procs.resolve_executable(pkg, exe) + list(args)

    return make


@pytest.fixture
def launch(request, tmp_path, ros_env):
    from afr_bench import procs

    started: list[procs.NodeProcess] = []
    log_dir = tmp_path / "logs"

    def start(cmd, name: str | None = None, env: dict[str, str] | None = None, cwd: str | None = None):
        name = name or f"proc{len(started)}"
        p = procs.start_node(name, [str(c) for c in cmd], log_dir, env=env if env is not None else ros_env,
                             cwd=cwd)
        started.append(p)
        return p

    yield start
    procs.stop_all(started, timeout_s=5.0)
    rep = getattr(request.node, "rep_call", None)
    if rep is not None and rep.failed:
        for p in started:
            text = p.log_text()
            tail = "\n".join(text.splitlines()[-60:])
            print(f"\n----- log of {p.name} ({procs.describe_exit(p.poll())}) {p.log_path} -----\n{tail}")
