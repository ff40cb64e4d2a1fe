"""Test subscriber: counts afr_hil_msgs/EcuSensors on /engine/sensors until ``--expect`` arrived or timeout.

Prints ``RESULT {"received": n, "steps": [...]}`` and exits 0 if exactly the steps 0..expect-1 arrived in
order (reliable, keep-last 100 — nothing may be lost), 1 otherwise.
"""
import argparse
import json
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy

from afr_hil_msgs.msg import EcuSensors

QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--expect", type=int, default=50)
    ap.add_argument("--timeout", type=float, default=30.0)
    args, ros_args = ap.parse_known_args()
    rclpy.init(args=[sys.argv[0]] + ros_args)
    node = rclpy.create_node("sensor_counter")
    steps = []
    node.create_subscription(EcuSensors, "/engine/sensors", lambda m: steps.append(int(m.step)), QOS)
    print("subscribed", flush=True)
    end = time.monotonic() + args.timeout
    while len(steps) < args.expect and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    # A little longer: duplicates or extra messages would show up here.
    t = time.monotonic() + 0.3
    while time.monotonic() < t:
        rclpy.spin_once(node, timeout_sec=0.05)
    print("RESULT " + json.dumps({"received": len(steps), "steps": steps}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0 if steps == list(range(args.expect)) else 1


if __name__ == "__main__":
    sys.exit(main())
