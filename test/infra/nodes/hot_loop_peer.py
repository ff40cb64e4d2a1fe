"""Peer processes for test_hot_loop.py: an echo node spun by afr_hil_spin.HotLoop, and the pinger that drives it.

echo: HotLoop on /hl/ping (hot; echoed on /hl/pong), /hl/other (not hot: served by the executor), a 50 ms timer;
      on SIGINT prints RESULT {pings, other, ticks, elapsed_s} and exits 0.
ping: lockstep ping-pong of --n messages (waits for the echo of k before sending k + 1), then 20 /hl/other
      messages and one call of the echo node's built-in get_parameters service; prints RESULT.
"""
import argparse
import json
import signal
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt32

QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


def echo() -> int:
    from afr_hil_spin import HotLoop

    node = rclpy.create_node("hl_echo")
    node.declare_parameter("answer", 42)
    pub = node.create_publisher(UInt32, "/hl/pong", QOS)
    got = {"pings": [], "other": 0, "ticks": 0}

    def on_ping(m):
        got["pings"].append(m.data)
        pub.publish(m)

    node.create_subscription(UInt32, "/hl/ping", on_ping, QOS)
    node.create_subscription(UInt32, "/hl/other", lambda m: got.__setitem__("other", got["other"] + 1), QOS)
    node.create_timer(0.05, lambda: got.__setitem__("ticks", got["ticks"] + 1))
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    hot = HotLoop(ex, node, ("/hl/ping",))
    t0 = time.monotonic()
    try:
        while rclpy.ok():
            hot.spin_once(0.02)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    hot.destroy()
    p = got["pings"]
    print("RESULT " + json.dumps({"pings": len(p), "in_order": p == sorted(p), "other": got["other"],
                                  "ticks": got["ticks"], "elapsed_s": time.monotonic() - t0,
                                  "hot_taken": hot.taken}), flush=True)
    return 0


def ping(n: int) -> int:
    from rcl_interfaces.srv import GetParameters

    node = rclpy.create_node("hl_ping")
    pub = node.create_publisher(UInt32, "/hl/ping", QOS)
    other = node.create_publisher(UInt32, "/hl/other", QOS)
    last = [-1]
    node.create_subscription(UInt32, "/hl/pong", lambda m: last.__setitem__(0, m.data), QOS)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    end = time.monotonic() + 30
    while (pub.get_subscription_count() < 1 or other.get_subscription_count() < 1) and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    echoed = 0
    for k in range(n):
        m = UInt32()
        m.data = k
        pub.publish(m)
        t_end = time.monotonic() + 5
        while last[0] != k and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        echoed += last[0] == k
    for k in range(20):
        m = UInt32()
        m.data = k
        other.publish(m)
    from rclpy.duration import Duration
    other.wait_for_all_acked(Duration(seconds=10))   # in the echo's reader before this process may exit
    cli = node.create_client(GetParameters, "/hl_echo/get_parameters")
    value = None
    if cli.wait_for_service(timeout_sec=10):
        fut = cli.call_async(GetParameters.Request(names=["answer"]))
        ex.spin_until_future_complete(fut, timeout_sec=10)
        if fut.done() and fut.result() is not None:
            value = fut.result().values[0].integer_value
    print("RESULT " + json.dumps({"echoed": echoed, "param": value}), flush=True)
    return 0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("role", choices=("echo", "ping"))
    ap.add_argument("--n", type=int, default=500)
    a = ap.parse_args()
    rclpy.init()
    if a.role == "echo":
        signal.signal(signal.SIGTERM, lambda *_: rclpy.shutdown())
        return echo()
    return ping(a.n)


if __name__ == "__main__":
    sys.exit(main())
