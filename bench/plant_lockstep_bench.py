"""Distributed-bench speed (not a test): plant + stoichiometric injector + input node as separate processes.

Run: .venv/bin/python bench/plant_lockstep_bench.py [--lockstep-s 120] [--realtime-s 300]
Lockstep: simulated seconds per wall second at 100 Hz (goal >= 20x). Real time: missed deadlines and step
compute / lateness percentiles at 100 Hz. Uses its own ROS domain and LOCALHOST discovery.
"""
import argparse
import os
import re
import tempfile
from pathlib import Path

from afr_bench import procs

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
EXTRA_ENV = dict(kv.split("=", 1) for kv in os.environ.get("AFR_BENCH_EXTRA_ENV", "").split(",") if kv)


def run(mode: str, seconds: float, domain: int, log_dir: Path) -> str:
    env = procs.ros_env(domain_id=domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.update(EXTRA_ENV)
    plant = procs.start_node(f"plant_{mode}", procs.resolve_executable("engine_plant_node", "engine_plant_node") +
                             ["--ros-args", "-p", f"mode:={mode}", "-p", f"duration_s:={seconds}"], log_dir, env=env)
    others = [
        procs.start_node(f"stoich_{mode}", procs.resolve_executable("engine_plant_node", "stoich_injector_node"),
                         log_dir, env=env),
        procs.start_node(f"input_{mode}", procs.resolve_executable("drive_cycle_node", "drive_cycle_node") +
                         ["--ros-args", "-p", f"scenario:=constant:throttle=20,load=30,duration={seconds + 5:g}",
                          "-p", f"mode:={mode}",
                          "-p", "exit_on_finish:=false"], log_dir, env=env),
    ]
    try:
        plant.wait(timeout=seconds * 3 + 120)
    finally:
        procs.stop_all([plant] + others)
    lines = [ln for ln in plant.log_text().splitlines() if "finished at step" in ln]
    return lines[-1] if lines else plant.log_text()[-2000:]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--lockstep-s", type=float, default=120.0)
    ap.add_argument("--realtime-s", type=float, default=300.0)
    ap.add_argument("--domain", type=int, default=0,
                    help="ROS_DOMAIN_ID (default: an exclusive one from the lock-file allocator the tests use)")
    a = ap.parse_args()
    log_dir = Path(tempfile.mkdtemp(prefix="afr_bench_"))
    if a.domain == 0:   # hold an exclusive domain for the whole benchmark (never collide with tests/runs)
        from afr_bench.domains import acquire
        a.domain, _lock_fd = acquire()
    if a.lockstep_s > 0:
        s = run("lockstep", a.lockstep_s, a.domain, log_dir)
        m = re.search(r"= ([0-9.]+)x real time", s)
        print(f"lockstep, 100 Hz, {a.lockstep_s:g} s simulated: {m.group(1) if m else '?'}x real time")
        print("  plant summary:", s.split("]: ")[-1])
    if a.realtime_s > 0:
        s = run("realtime", a.realtime_s, a.domain, log_dir)
        print(f"real time, 100 Hz, {a.realtime_s:g} s:")
        print("  plant summary:", s.split("]: ")[-1])
    print(f"logs: {log_dir}")


if __name__ == "__main__":
    main()
