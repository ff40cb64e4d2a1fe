"""The ECU bridge against the same runs without it (issue 14 "Done when"; not a test: real-time runs, minutes).

Run: .venv/bin/python bench/can_loop_bench.py [--cycle-s 195] [--hil-s 40] [--skip-loop] [--skip-hil]
     [--rt-path N]   (also the plant, input node and controllers under SCHED_FIFO N, in both runs; the scenarios
                      ship with it on the CAN processes only)

1. Back to back, ECE-15 in real time (scenarios/can_loop_ece15.yaml: plant -> ecu_on_can -> CAN link ->
   engine_on_can -> PID, fuzzy PID after the live swap at step 7000) against the same nodes without the bridges
   (the controllers on the plant's ROS domain). Prints the lambda metrics of both (afr_bench.report.run_metrics on
   the in-cylinder AFR, fuel-cut samples excluded, from 1 s, as in the cycle tables) with their ratio, and the sensor-to-injector
   latency at the plant (a probe node in the plant's domain: arrival of /plant/injector_cmd for step k minus
   arrival of /engine/sensors step k) with and without the bridge pair (p50/p99, and the p99 the pair adds),
   and, through CAN, that latency hop by hop (each bridge's ``latency_trace``, ecu_bridge_node/core/hop_trace.py).
2. HIL: the 5.3.3 step test with the CAN-only virtual ECU (PID) behind the ecu_on_can bridge against the PID as
   a ROS node (scenarios/can_hil_step.yaml), the table-5.3 metrics (window 10-40 s) and ratios.
3. The DBC's bus load at 500 kbit/s (nominal and worst-case bit stuffing).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

from ecu_bridge_node.core import hop_trace as ht

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
REPO = Path(__file__).resolve().parents[1]
BRIDGE_NODES = {"can_link", "hil_bridge", "ecu_bridge", "virtual_ecu"}


def scenario(name: str, bridged: bool, edit, out: Path, extra_nodes=()) -> Path:
    doc = yaml.safe_load((REPO / "scenarios" / name).read_text())
    if not bridged:
        doc["nodes"] = [n for n in doc["nodes"] if n["name"] not in BRIDGE_NODES]
        for n in doc["nodes"]:
            n.pop("world", None)
        doc["nodes"][1:1] = list(extra_nodes)
    nodes = {n["name"]: n for n in doc["nodes"]}
    edit(nodes)
    path = out / f"{name[:-5]}_{'can' if bridged else 'ros'}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


class LatencyProbe:
    """Arrival times of /engine/sensors and /plant/injector_cmd per step, in the plant's domain."""

    def __init__(self, domain: int) -> None:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from afr_hil_common.ros_qos import LOCKSTEP_QOS
        from afr_hil_msgs.msg import EcuSensors, InjectorCommand

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("latency_probe", context=self.ctx)
        self.sens: dict[int, int] = {}   # step -> CLOCK_MONOTONIC [ns] of arrival (the bridges' traces use it too)
        self.cmd: dict[int, int] = {}
        self.node.create_subscription(EcuSensors, "/engine/sensors",
                                      lambda m: self.sens.setdefault(int(m.step), time.monotonic_ns()), LOCKSTEP_QOS)
        self.node.create_subscription(InjectorCommand, "/plant/injector_cmd",
                                      lambda m: self.cmd.setdefault(int(m.step), time.monotonic_ns()), LOCKSTEP_QOS)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.stop = False
        self.t = threading.Thread(target=self._spin, daemon=True)
        self.t.start()

    def _spin(self) -> None:
        while not self.stop:
            self.ex.spin_once(timeout_sec=0.05)

    def close(self) -> np.ndarray:
        self.stop = True
        self.t.join()
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)
        lat = [self.cmd[k] - self.sens[k] for k in self.sens if k in self.cmd]
        return np.asarray(lat) * 1e-6


def run(path: Path, run_dir: Path, domain: int, probe: bool, duration_s: float):
    """-> (bag, latency [ms] per step from the settled start or None, wall [s], the probe or None)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    p = LatencyProbe(domain) if probe else None
    t0 = time.monotonic()
    rc = subprocess.run([sys.executable, "-m", "afr_bench.cli", "up", str(path), "--log-dir", str(run_dir),
                         "--duration", str(duration_s + 8.0)],   # + the start-up delays of the scenario
                        env=env, cwd=REPO, stdout=open(run_dir.parent / f"{run_dir.name}.log", "w"),
                        stderr=subprocess.STDOUT).returncode
    wall = time.monotonic() - t0
    lat = p.close() if p else None
    if lat is not None:
        np.save(run_dir.parent / f"{run_dir.name}_latency_ms.npy", lat)
        lat = lat[100:]     # the settled start: the first second has the controllers' first (late) answers
    if rc != 0:
        raise SystemExit(f"{path.name}: afr-bench up exited {rc}; log {run_dir.parent / (run_dir.name + '.log')}")
    return run_dir / "bag", lat, wall, p


HOPS = (  # (from, to): probe stages are "probe_sensors" / "probe_cmd", the rest hop_trace events
    ("probe_sensors", ht.SENSORS_IN, "plant -> hil_bridge (DDS; vs the probe's own delivery)"),
    (ht.SENSORS_IN, ht.SYNC_SENT, "hil_bridge: encode, write 3-4 frames"),
    (ht.SYNC_SENT, ht.SYNC_RECEIVED, "CAN link: pty -> can_link -> pty, python-can read"),
    (ht.SYNC_RECEIVED, ht.SENSORS_PUBLISHED, "ecu_bridge: assemble, publish sensors + lambda"),
    (ht.SENSORS_PUBLISHED, ht.CMD_IN, "ecu_bridge -> controller -> ecu_bridge (DDS x2 + control law)"),
    (ht.CMD_IN, ht.INJ_SENT, "ecu_bridge: arbiter, encode, write"),
    (ht.INJ_SENT, ht.INJ_RECEIVED, "CAN link back"),
    (ht.INJ_RECEIVED, ht.CMD_PUBLISHED, "hil_bridge: decode, publish"),
    (ht.CMD_PUBLISHED, "probe_cmd", "hil_bridge -> plant (DDS; at the probe)"),
)


def hop_table(stages: dict, skip_steps: int = 100):
    """Each hop's (name, p50, p99, max) [ms] over the steps every stage saw from ``skip_steps`` on, and the
    same for their sum; ``stages``: stage (a HOPS key) -> {step: t_ns}. None if a stage or the steps are missing
    (the reason as the second value)."""
    missing = {x for a, b, _ in HOPS for x in (a, b)} - set(stages)
    if missing:
        return None, f"no marks for {sorted(ht.NAMES.get(x, str(x)) for x in missing)}"
    steps = sorted(k for k in set.intersection(*(set(v) for v in stages.values())) if k >= skip_steps)
    if not steps:
        return None, "no step after the settled start was seen by every stage"
    rows, total = [], np.zeros(len(steps))
    for a, b, name in HOPS:
        d = np.array([stages[b][k] - stages[a][k] for k in steps]) * 1e-6
        total += d
        rows.append((name, float(np.percentile(d, 50)), float(np.percentile(d, 99)), float(d.max())))
    rows.append(("sum (= sensors to injector at the probe)", float(np.percentile(total, 50)),
                 float(np.percentile(total, 99)), float(total.max())))
    return rows, len(steps)


def per_hop(probe, traces: list[Path], skip_steps: int = 100) -> None:
    """Print each hop's p50 / p99 [ms] over the steps every stage saw (from the settled start on)."""
    stages: dict = {"probe_sensors": probe.sens, "probe_cmd": probe.cmd}
    for path in traces:
        if not path.is_file():
            print(f"  per hop: {path} was not written (see the bridge's log)")
            continue
        rows = np.load(path)
        for ev in ht.NAMES:
            t = ht.first_times(rows, ev)
            if t:
                stages[ev] = t
    rows, n = hop_table(stages, skip_steps)
    if rows is None:
        print(f"  per hop: {n}: not shown")
        return
    print(f"  per hop, through CAN ({n} steps seen by every stage) [ms]:")
    print(f"    {'hop':<66}{'p50':>7}{'p99':>7}{'max':>7}")
    for name, p50, p99, mx in rows:
        print(f"    {name:<66}{p50:>7.2f}{p99:>7.2f}{mx:>7.2f}")


def metrics(bag: Path, t_start_s: float, t_disturbance_s: float | None = None):
    """The experiment tables' metrics: in-cylinder AFR, fuel-cut samples excluded, window from ``t_start_s``
    (the step test's 10 s of table 5.3, the cycles' 1 s: afr_bench.experiments.specs)."""
    from afr_bench import report
    r = report.load_run(bag)
    return report.run_metrics(r, 14.7, "cylinder", t_disturbance_s, t_start_s, None, False)


def compare(title: str, a, b, names=("without bridges", "through CAN")) -> None:
    print(f"\n{title}")
    rows = [("AFR std", a.afr_std, b.afr_std), ("AFR mean", a.afr_mean, b.afr_mean),
            ("lambda error integral [s]", a.lambda_error_integral_s, b.lambda_error_integral_s),
            ("max error (normalised)", a.max_error_norm, b.max_error_norm),
            ("up peak AFR", a.up_peak_afr, b.up_peak_afr), ("down peak AFR", a.down_peak_afr, b.down_peak_afr)]
    if a.efficiencies and b.efficiencies:
        for k in ("nox", "hc", "co"):
            rows.append((f"{k.upper()} efficiency [%]", getattr(a.efficiencies, f"{k}_pct"),
                         getattr(b.efficiencies, f"{k}_pct")))
    print(f"  {'metric':<28}{names[0]:>18}{names[1]:>18}{'ratio':>9}")
    for name, x, y in rows:
        ratio = y / x if x else float("nan")
        print(f"  {name:<28}{x:>18.4f}{y:>18.4f}{ratio:>9.3f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycle-s", type=float, default=195.0, help="ECE-15 seconds to run (195 = all)")
    ap.add_argument("--hil-s", type=float, default=40.0, help="5.3.3 step test seconds (40 = all)")
    ap.add_argument("--skip-loop", action="store_true")
    ap.add_argument("--skip-hil", action="store_true")
    ap.add_argument("--rt-path", type=int, default=0, help="SCHED_FIFO priority of plant, input node, controllers")
    a = ap.parse_args()

    if a.rt_path:   # the probe too: at normal priority it is starved by the FIFO path and stamps arrivals late
        from afr_hil_common.rt import apply_from_env
        print(f"bench process (probe): {apply_from_env({'AFR_HIL_RT_PRIORITY': str(a.rt_path)}) or 'normal'}")

    def rt_path(n):
        for name in ("engine_plant", "drive_cycle", "pid_ctrl", "fuzzy_ctrl"):
            if a.rt_path and name in n:
                n[name].setdefault("env", {})["AFR_HIL_RT_PRIORITY"] = str(a.rt_path)
    from afr_bench import domains
    from ecu_bridge_node.core.database import bus_load

    nominal, worst = bus_load(500_000)
    print(f"bus load at 500 kbit/s (DBC cyclic frames): {100 * nominal:.1f} % nominal, {100 * worst:.1f} % worst-case "
          f"stuffing")
    out = Path(tempfile.mkdtemp(prefix="can_loop_bench_"))
    print(f"runs under {out}")
    if not a.skip_loop:
        traces = [out / "loop_can" / f"{b}_trace.npy" for b in ("hil_bridge", "ecu_bridge")]

        def edit(n):
            n["engine_plant"]["parameters"]["duration_s"] = a.cycle_s
            rt_path(n)
            for b, t in zip(("hil_bridge", "ecu_bridge"), traces):
                if b in n:
                    n[b]["parameters"]["latency_trace"] = str(t)
        res = {}
        for bridged in (False, True):
            path = scenario("can_loop_ece15.yaml", bridged, edit, out)
            with domains.domain() as dom:
                bag, lat, wall, probe = run(path, out / ("loop_can" if bridged else "loop_ros"), dom, True,
                                            a.cycle_s)
            res[bridged] = (metrics(bag, 1.0), lat)
            if bridged:
                per_hop(probe, traces)
            print(f"  ECE-15 {'through CAN' if bridged else 'without bridges'}: {wall:.0f} s wall, latency "
                  f"p50 {np.percentile(lat, 50):.2f} ms p99 {np.percentile(lat, 99):.2f} ms ({lat.size} steps)")
        compare(f"ECE-15 {a.cycle_s:g} s real time, PID then fuzzy PID (live swap at step 7000)", res[False][0],
                res[True][0])
        l0, l1 = res[False][1], res[True][1]
        print(f"  sensor-to-injector latency at the plant: p50 {np.percentile(l0, 50):.2f} -> "
              f"{np.percentile(l1, 50):.2f} ms, p99 {np.percentile(l0, 99):.2f} -> {np.percentile(l1, 99):.2f} ms: "
              f"the bridge pair adds {np.percentile(l1, 99) - np.percentile(l0, 99):.2f} ms at p99")
    if not a.skip_hil:
        pid = {"name": "pid_ctrl", "pkg": "afr_controller_node", "exe": "afr_controller_node",
               "parameters": {"controller": "pid", "autostart": "activate", "desired_afr": 14.7}}

        def edit_hil(n):
            n["engine_plant"]["parameters"]["duration_s"] = a.hil_s
            rt_path(n)
        res = {}
        for bridged in (False, True):
            path = scenario("can_hil_step.yaml", bridged, edit_hil, out, extra_nodes=[pid])
            with domains.domain() as dom:
                bag, _lat, wall, _p = run(path, out / ("hil_can" if bridged else "hil_ros"), dom, False, a.hil_s)
            res[bridged] = metrics(bag, 10.0, 20.0)
        compare(f"5.3.3 step test {a.hil_s:g} s real time, PID", res[False], res[True],
                ("PID ROS node", "virtual ECU on CAN"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
