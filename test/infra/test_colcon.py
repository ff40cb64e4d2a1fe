"""`colcon build` of the workspace lays out what `ros2 run` needs on a full Jazzy install.

Success means: colcon (from PyPI, with the venv as the underlay: AMENT_PREFIX_PATH=<venv>) builds msgs/ and
every package under src/ into a scratch install base; each console script of each node package lands in
``install/<pkg>/lib/<pkg>/`` (where ``ros2 run`` looks), each package is in the ament index, the message package
has its Python module, and an installed executable starts from the sourced install space.
"""
from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
VENV = Path(sys.prefix)


def _console_scripts(setup_py: Path) -> list[str]:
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


@pytest.mark.slow
def test_colcon_build_installs_executables_where_ros2_run_finds_them(tmp_path, ros_env):
    colcon = VENV / "bin" / "colcon"
    assert colcon.exists(), "colcon not in the venv: run scripts/bootstrap.sh"
    ws = tmp_path / "ws"
    _copy_workspace(ws)
    env = dict(ros_env)
    env["PATH"] = f"{VENV / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["AMENT_PREFIX_PATH"] = str(VENV)
    env["CMAKE_PREFIX_PATH"] = str(VENV)
    env.pop("COLCON_PREFIX_PATH", None)
    env["COLCON_HOME"] = str(tmp_path / "colcon_home")  # no user defaults/mixins leak in
    r = subprocess.run([str(colcon), "--log-base", str(tmp_path / "log"), "build",
                        "--base-paths", str(ws), "--build-base", str(tmp_path / "build"),
                        "--install-base", str(tmp_path / "install"),
                        "--cmake-args", f"-DPython3_EXECUTABLE={VENV / 'bin' / 'python3'}", "-DBUILD_TESTING=OFF",
                        "--event-handlers", "console_direct-", "console_cohesion-", "summary+"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, f"colcon build failed:\n{r.stdout[-6000:]}\n{r.stderr[-4000:]}"
    install = tmp_path / "install"

    packages = sorted(p.parent for p in (ws / "src").glob("*/setup.py"))
    assert packages, "no ament_python packages under src/"
    for pkg_dir in packages:
        pkg = pkg_dir.name
        for exe in _console_scripts(pkg_dir / "setup.py"):
            path = install / pkg / "lib" / pkg / exe
            assert path.is_file() and os.access(path, os.X_OK), f"{pkg}: {exe} not at {path}"
        assert (install / pkg / "share" / "ament_index" / "resource_index" / "packages" / pkg).is_file(), pkg
        assert (install / pkg / "share" / pkg / "package.xml").is_file(), pkg

    msg_init = list((install / "afr_hil_msgs").glob("lib/python3*/site-packages/afr_hil_msgs/msg/__init__.py"))
    msg_init += list((install / "afr_hil_msgs").glob("local/lib/python3*/dist-packages/afr_hil_msgs/msg/__init__.py"))
    assert msg_init, "afr_hil_msgs Python module not installed"
    assert (install / "setup.bash").is_file()

    # From the sourced install space (underlay = venv), an installed executable imports rclpy + afr_hil_msgs:
    # an invalid parameter makes it exit 2 with its own message (so it really ran our code).
    exe = install / "engine_plant_node" / "lib" / "engine_plant_node" / "stoich_injector_node"
    script = (f'source "{install / "setup.bash"}" && export AMENT_PREFIX_PATH="$AMENT_PREFIX_PATH:{VENV}" && '
              f'cd / && "{exe}" --ros-args -p afr_target:=-1.0')
    run_env = {k: v for k, v in env.items() if k not in {"PYTHONPATH"}}
    r = subprocess.run(["bash", "-c", script], env=run_env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "afr_target must be within" in r.stderr
