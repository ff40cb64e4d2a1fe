"""Lockstep hop cost (not a test): a ping-pong between two processes, rclpy executor vs afr_hil_spin.HotLoop.

Run: .venv/bin/python bench/spin_bench.py [--n 5000]
Process A publishes std_msgs/UInt32 k and waits for B's echo of k before sending k + 1 (the shape of one lockstep
hop: plant -> peer -> plant). Prints wall time per round trip and A's CPU per round trip, for both ways of
waiting. Each process has a 50 ms timer and the node's standard services, as the bench nodes do.
"""
import argparse
import os
import subprocess
import sys
import time

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def side(role: str, mode: str, n: int) -> None:
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import UInt32

    rclpy.init()
    node = rclpy.create_node(f"spin_bench_{role}")
    q = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    pub = node.create_publisher(UInt32, "/ping" if role == "a" else "/pong", q)
    last = [-1]

    def cb(m):
        last[0] = m.data
        if role == "b":
            pub.publish(m)

    sub = node.create_subscription(UInt32, "/pong" if role == "a" else "/ping", cb, q)
    ex = rclpy.executors.SingleThreadedExecutor()
    ex.add_node(node)
    node.create_timer(0.05, lambda: None)   # wake-up bound (the bench nodes' pattern)
    if mode == "hot":
        from afr_hil_spin import HotLoop
        hot = HotLoop(ex, node)
        spin = lambda: hot.spin_once(0.05)  # noqa: E731
    else:
        spin = ex.spin_once
    if role == "b":
        t_end = time.time() + 120
        while time.time() < t_end and last[0] < n - 1:
            spin()
        return
    while pub.get_subscription_count() < 1 or sub.handle.get_publisher_count() < 1:
        spin()
    time.sleep(1.0)
    c0, t0 = time.process_time(), time.perf_counter()
    for k in range(n):
        m = UInt32()
        m.data = k
        pub.publish(m)
        while last[0] != k:
            spin()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"{mode:8s}: {wall / n * 1e6:6.0f} us wall per round trip, A's CPU {cpu / n * 1e6:5.0f} us per round trip")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=5000)
    ap.add_argument("--side", nargs=2, metavar=("ROLE", "MODE"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.side:
        side(a.side[0], a.side[1], a.n)
        return 0
    from afr_bench import procs
    from afr_bench.domains import acquire

    dom, _lock = acquire()
    env = procs.ros_env(domain_id=dom)
    for mode in ("executor", "hot"):
        b = subprocess.Popen([sys.executable, __file__, "--n", str(a.n), "--side", "b", mode], env=env)
        try:
            subprocess.run([sys.executable, __file__, "--n", str(a.n), "--side", "a", mode], env=env, check=True,
                           timeout=300)
        finally:
            b.wait(timeout=30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
