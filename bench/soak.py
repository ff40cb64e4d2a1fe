"""Soak (issue 15 item 7; not a test): a long real-time run with RSS sampled every minute.

Run: .venv/bin/python bench/soak.py [--minutes 60] [--controller pid] [--sample-s 60] [--minimal] [--rt-priority N]

Full bench: plant (real time), the controller, the input node (NEDC with the vehicle, repeated back to back for
as long as the run: a speed-trace CSV written here), catalyst and recorder, each its own process on an exclusive ROS domain (`afr-bench up`). ``--minimal``:
plant + stoich injector + input node only (issue 16's real-time check). Prints per process the resident memory
(VmRSS) after the warm-up (the first sample at or after 5 min, or the second sample of shorter runs) and at the end
with the growth in %, and the plant's own figures: watchdog activations, held injector steps, missed deadlines,
step compute p50/p99, lateness p99. The bag is deleted at the end unless --keep. ``--rt-priority N`` runs the
real-time path (plant, input node, controller or stoich injector) under SCHED_FIFO N (``AFR_HIL_RT_PRIORITY``,
afr_hil_common/rt.py), as a HIL rig runs it; the recorder and catalyst stay at normal priority.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
REPO = Path(__file__).resolve().parents[1]


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def repeated_nedc(duration_s: float, out: Path) -> Path:
    """NEDC speed trace (time_s, speed_kmh) repeated until ``duration_s``: a drive cycle the driver follows for ever."""
    from drive_cycle_node.core.cycles import load_cycle
    c = load_cycle("nedc")
    rows, t0 = [], 0.0
    while t0 < duration_s + 60.0:
        for t, v in zip(c.time_s, c.speed_mps):
            if rows and t0 + t <= rows[-1][0]:
                continue
            rows.append((t0 + float(t), float(v) * 3.6))
        t0 = rows[-1][0] + 1.0
    p = out / "nedc_repeated.csv"
    p.write_text("time_s,speed_kmh\n" + "".join(f"{t:.2f},{v:.3f}\n" for t, v in rows))
    return p


RT_PATH = ("drive_cycle", "engine_plant", "stoich", "ctrl")   # the nodes between a sensor sample and its command


def scenario(minutes: float, controller: str, minimal: bool, out: Path, rt_priority: int = 0) -> Path:
    dur = minutes * 60.0
    nodes = [
        {"name": "drive_cycle", "pkg": "drive_cycle_node", "exe": "drive_cycle_node",
         "parameters": {"scenario": str(repeated_nedc(dur, out)), "mode": "realtime"}},
        {"name": "engine_plant", "pkg": "engine_plant_node", "exe": "engine_plant_node",
         "parameters": {"mode": "realtime", "duration_s": dur}, "start_delay_s": 3.0},
    ]
    if minimal:
        nodes.insert(0, {"name": "stoich", "pkg": "engine_plant_node", "exe": "stoich_injector_node",
                         "parameters": {"afr_target": 14.7}})
    else:
        nodes[0:0] = [
            {"name": "recorder", "cmd": ["python", "-m", "afr_bench.bag.recorder", str(out / "bag")]},
            {"name": "catalyst", "pkg": "catalyst_node", "exe": "catalyst_node"},
            {"name": "ctrl", "pkg": "afr_controller_node", "exe": "afr_controller_node",
             "parameters": {"controller": controller, "autostart": "activate", "desired_afr": 14.7}},
        ]
    # the plant starts once every reader of its state and sensors is matched, as the experiment bench's does:
    # the recorder too (with 1, session 11's soak bag began at step 13 on /engine/state and /engine/sensors)
    readers = ({"min_state_readers": 1, "min_sensors_readers": 1} if minimal
               else {"min_state_readers": 3, "min_sensors_readers": 2})   # input, recorder, catalyst / ctrl, recorder
    nodes[-1]["parameters"].update(readers)
    if rt_priority:
        for n in nodes:
            if n["name"] in RT_PATH:
                n["env"] = {"AFR_HIL_RT_PRIORITY": str(rt_priority)}
    doc = {"name": "soak", "nodes": nodes, "end": {"node": "engine_plant", "timeout_s": dur + 300,
                                                    "shutdown_timeout_s": 20}}
    p = out / "soak.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--controller", default="pid")
    ap.add_argument("--sample-s", type=float, default=60.0)
    ap.add_argument("--minimal", action="store_true")
    ap.add_argument("--keep", action="store_true")
    ap.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of the real-time path (0 = off)")
    a = ap.parse_args()
    if not 0 <= a.rt_priority <= 99:
        ap.error(f"--rt-priority: {a.rt_priority} outside 0..99")
    from afr_bench import domains

    out = Path(tempfile.mkdtemp(prefix="soak_"))
    sc = scenario(a.minutes, a.controller, a.minimal, out, a.rt_priority)
    pids: dict[str, int] = {}
    samples: list[tuple[float, dict[str, int | None]]] = []
    lines: list[str] = []
    with domains.domain() as dom:
        env = dict(os.environ, ROS_DOMAIN_ID=str(dom), PYTHONUNBUFFERED="1")
        p = subprocess.Popen([sys.executable, "-m", "afr_bench.cli", "up", str(sc), "--log-dir", str(out / "logs")],
                             env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

        def reader():
            for line in p.stdout:
                lines.append(line)
                m = re.search(r"started (\w+) \(pid (\d+)\)", line)
                if m:
                    pids[m.group(1)] = int(m.group(2))
        t = threading.Thread(target=reader, daemon=True)
        t.start()
        t0 = time.monotonic()
        next_s = 0.0
        interrupted = False
        try:
            while p.poll() is None:
                el = time.monotonic() - t0
                if el >= next_s:
                    samples.append((el, {n: rss_kb(pid) for n, pid in pids.items()}))
                    next_s += a.sample_s
                time.sleep(0.5)
        except KeyboardInterrupt:   # a Ctrl-C sent to this process alone: stop the bench too, then report
            interrupted = True
            signal.signal(signal.SIGINT, signal.SIG_IGN)   # a second one must not leave the bench running
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        t.join(timeout=5)
    rc = p.returncode
    print(f"soak {a.minutes:g} min ({'minimal' if a.minimal else 'full bench, ' + a.controller}"
          f"{f', SCHED_FIFO {a.rt_priority}' if a.rt_priority else ''}), exit {rc}"
          f"{', interrupted (Ctrl-C)' if interrupted else ''}, "
          f"logs {out / 'logs'}")
    if not samples:   # ended (or stopped) before the first sample
        print("no RSS sample was taken")
        return 130 if interrupted else 1
    warm_t = 300.0 if a.minutes * 60 > 600 else a.sample_s
    warm = next((s for s in samples if s[0] >= warm_t), samples[min(1, len(samples) - 1)])
    print(f"{'process':<14}{'RSS warm [MB]':>15}{'RSS end [MB]':>15}{'growth %':>10}{'end at [min]':>14}   (warm-up "
          f"sample at {warm[0] / 60:.1f} min)")
    for n in pids:
        w = warm[1].get(n)
        last = next((s for s in reversed(samples) if s[1].get(n)), None)   # its last sample while it ran
        if w and last:
            e = last[1][n]
            print(f"{n:<14}{w / 1024:>15.1f}{e / 1024:>15.1f}{100 * (e - w) / w:>10.2f}{last[0] / 60:>14.1f}")
    for line in lines:
        if "finished at step" in line or "abnormal states" in line:
            print(line.rstrip())
    if not a.keep:
        shutil.rmtree(out / "bag", ignore_errors=True)
    return 130 if interrupted else 0 if rc == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
