"""A `colcon build` of this repository (msgs/ + src/) into a scratch folder, with the venv as the underlay.

``build(root)`` copies the workspace, builds it into ``root/install`` and returns a :class:`ColconWorkspace`
whose ``env`` is the environment of ``source install/setup.bash`` with the venv kept in AMENT_PREFIX_PATH (what
README "On a full ROS 2 Jazzy install" describes). The test session builds once (``colcon_ws`` fixture in
test/conftest.py); test_colcon.py checks the layout and test_ros2cli.py runs the executables with ``ros2 run``.
"""
from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
VENV = Path(sys.prefix)
BUILD_TIMEOUT_S = 900


class ColconBuildError(AssertionError):
    pass


@dataclass
class ColconWorkspace:
    root: Path                                   # scratch folder: ws/ (sources), build/, install/, log/
    env: dict[str, str] = field(repr=False)      # sourced install space + venv underlay

    @property
    def sources(self) -> Path:
        return self.root / "ws"

    @property
    def install(self) -> Path:
        return self.root / "install"

    def env_for(self, ros_env: dict[str, str]) -> dict[str, str]:
        """The sourced environment with a test's DDS settings (its ROS_DOMAIN_ID, LOCALHOST, Fast DDS profile)."""
        dds = {k: v for k, v in ros_env.items() if k.startswith(("ROS_", "RMW_", "FASTRTPS_"))}
        return {**self.env, **dds}


def console_scripts(setup_py: Path) -> list[str]:
    """Executable names declared in a setup.py's entry_points['console_scripts'] (parsed, not executed)."""
    tree = ast.parse(setup_py.read_text())
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values):
                if isinstance(k, ast.Constant) and k.value == "console_scripts" and isinstance(v, ast.List):
                    names += [e.value.split("=")[0].strip() for e in v.elts if isinstance(e, ast.Constant)]
    return names


def _copy_workspace(dst: Path) -> None:
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "build", "install", "log", ".pytest_cache")
    shutil.copytree(REPO / "msgs", dst / "msgs", ignore=ignore)
    shutil.copytree(REPO / "src", dst / "src", ignore=ignore)


def _sourced_env(install: Path, env: dict[str, str]) -> dict[str, str]:
    """The environment after ``source install/setup.bash`` (captured once: sourcing costs ~0.5 s a call)."""
    script = f'source "{install / "setup.bash"}" && export AMENT_PREFIX_PATH="$AMENT_PREFIX_PATH:{VENV}" && env -0'
    r = subprocess.run(["bash", "-c", script], env=env, capture_output=True, timeout=60)
    if r.returncode != 0:
        raise ColconBuildError(f"sourcing {install / 'setup.bash'} failed:\n{r.stderr.decode()[-3000:]}")
    return dict(kv.split("=", 1) for kv in r.stdout.decode().split("\0") if "=" in kv)


def build(root: Path, base_env: dict[str, str]) -> ColconWorkspace:
    """colcon build of msgs/ and src/ into ``root``; ColconBuildError with colcon's output if it fails."""
    colcon = VENV / "bin" / "colcon"
    if not colcon.exists():
        raise ColconBuildError("colcon not in the venv: run scripts/bootstrap.sh")
    root.mkdir(parents=True, exist_ok=True)
    _copy_workspace(root / "ws")
    env = dict(base_env)
    env["PATH"] = f"{VENV / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["AMENT_PREFIX_PATH"] = str(VENV)
    env["CMAKE_PREFIX_PATH"] = str(VENV)
    env.pop("COLCON_PREFIX_PATH", None)
    env.pop("PYTHONPATH", None)
    env["COLCON_HOME"] = str(root / "colcon_home")  # no user defaults/mixins leak in
    r = subprocess.run([str(colcon), "--log-base", str(root / "log"), "build",
                        "--base-paths", str(root / "ws"), "--build-base", str(root / "build"),
                        "--install-base", str(root / "install"),
                        "--cmake-args", f"-DPython3_EXECUTABLE={VENV / 'bin' / 'python3'}", "-DBUILD_TESTING=OFF",
                        "--event-handlers", "console_direct-", "console_cohesion-", "summary+"],
                       cwd=root, env=env, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    if r.returncode != 0:
        raise ColconBuildError(f"colcon build failed:\n{r.stdout[-6000:]}\n{r.stderr[-4000:]}")
    return ColconWorkspace(root, _sourced_env(root / "install", env))


def build_shared(root: Path, base_env: dict[str, str]) -> ColconWorkspace:
    """``build`` once for every process of a test run (the pytest-xdist workers share ``root``): the first takes
    the lock and builds, the others wait and reuse its install (a build costs ~70 s of the 2 cores)."""
    import fcntl
    import json

    root.parent.mkdir(parents=True, exist_ok=True)
    with open(root.with_name(root.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        done = root / "sourced_env.json"
        if done.exists():
            return ColconWorkspace(root, json.loads(done.read_text()))
        if root.exists():
            shutil.rmtree(root)          # a build that failed: try again, and fail with colcon's own output
        ws = build(root, base_env)
        done.write_text(json.dumps(ws.env))
        return ws
