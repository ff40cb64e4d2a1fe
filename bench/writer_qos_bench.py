"""What a transient-local history costs a per-step writer (not a test).

Run: .venv/bin/python bench/writer_qos_bench.py [--messages 5000] [--rounds 9]
One publisher (this process) writes ``EngineState`` as fast as a lockstep plant does (one message, then a short
spin) to two readers in another process (a volatile reliable depth-100 one, as a controller, and a depth-10000 one, as
the recorder: volatile, or transient-local as its catch-up reader is). The variants alternate within the run:
the writer volatile or transient-local (``WRITER_QOS``) at depth 2000, or transient-local at 200. Prints the publisher's CPU time per message
and the readers' process CPU per message for each, rounds interleaved so machine drift hits all alike.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

READER = r"""
import sys, time, rclpy
from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy, DurabilityPolicy
from afr_hil_msgs.msg import EngineState
rclpy.init()
n = rclpy.create_node("qos_bench_reader")
got = [0]
def cb(m): got[0] += 1
for depth, tl in ((100, False), (10000, sys.argv[1] == "tl")):
    n.create_subscription(EngineState, "/qos_bench", cb, QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL if tl else DurabilityPolicy.VOLATILE))
print("ready", flush=True)
try:
    while rclpy.ok():
        rclpy.spin_once(n, timeout_sec=0.1)
except Exception:   # SIGTERM at the end: rclpy's handler shuts the context down
    pass
"""


def variants():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    def q(depth, dur):
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                          durability=dur)
    # name: (writer QoS, the deep reader transient-local)
    return {"volatile 2000": (q(2000, DurabilityPolicy.VOLATILE), False),
            "transient-local 2000": (q(2000, DurabilityPolicy.TRANSIENT_LOCAL), False),
            "TL 2000 + TL reader": (q(2000, DurabilityPolicy.TRANSIENT_LOCAL), True),
            "TL 200 + TL reader": (q(200, DurabilityPolicy.TRANSIENT_LOCAL), True)}


def proc_cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        parts = f.read().rsplit(")", 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=5000)
    ap.add_argument("--rounds", type=int, default=9)
    a = ap.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
    import rclpy
    from afr_hil_msgs.msg import EngineState
    reader = None
    try:
        rclpy.init()
        node = rclpy.create_node("qos_bench_writer")
        results: dict[str, list[tuple[float, float]]] = {}
        for _ in range(a.rounds):
            for name, (qos, tl_reader) in variants().items():
                reader = subprocess.Popen([sys.executable, "-c", READER, "tl" if tl_reader else "vol"],
                                          stdout=subprocess.PIPE, text=True)
                assert reader.stdout.readline().strip() == "ready"
                pub = node.create_publisher(EngineState, "/qos_bench", qos)
                t_end = time.monotonic() + 20
                while pub.get_subscription_count() < 2 and time.monotonic() < t_end:
                    rclpy.spin_once(node, timeout_sec=0.05)
                m = EngineState()
                m.header.frame_id = "plant"
                for k in range(200):      # warm-up: the history fills as in a running plant
                    m.step = k
                    pub.publish(m)
                time.sleep(0.5)
                c0, r0 = time.process_time(), proc_cpu_s(reader.pid)
                for k in range(a.messages):
                    m.step = k
                    pub.publish(m)
                    if k % 10 == 0:
                        time.sleep(0.0005)   # the plant's other work between steps; lets the readers ack
                time.sleep(1.0)
                c1, r1 = time.process_time(), proc_cpu_s(reader.pid)
                results.setdefault(name, []).append((1e6 * (c1 - c0) / a.messages, 1e6 * (r1 - r0) / a.messages))
                node.destroy_publisher(pub)
                reader.terminate()
                reader.wait(10)
        base = statistics.median(x[0] for x in results["volatile 2000"])
        print(f"{a.messages} messages x {a.rounds} rounds; CPU per message [us], median over rounds "
              "(publisher, its ratio to volatile 2000; the readers' process)")
        for name, rows in results.items():
            pub_us = statistics.median(x[0] for x in rows)
            rd_us = statistics.median(x[1] for x in rows)
            lo, hi = min(x[0] for x in rows), max(x[0] for x in rows)
            print(f"  {name:22s} publisher {pub_us:6.1f} [{lo:.1f}-{hi:.1f}]  ratio {pub_us / base:4.2f}   "
                  f"readers {rd_us:6.1f}")
    finally:
        if reader is not None and reader.poll() is None:
            reader.terminate()
            reader.wait(10)
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
