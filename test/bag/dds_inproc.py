"""In-process rclpy participant for DDS tests (own Context on the test's ROS domain)."""
from __future__ import annotations

import os
import time


class InProc:
    def __init__(self, domain_id: int, env: dict[str, str], name: str = "bag_test"):
        for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE", "RMW_IMPLEMENTATION"):
            if k in env:
                os.environ[k] = env[k]
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.rclpy = rclpy
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = Node(name, context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    @staticmethod
    def qos(transient: bool = False, reliable: bool = True):
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                          reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)

    def spin_until(self, cond, timeout_s: float, what: str = "condition") -> None:
        t_end = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > t_end:
                raise TimeoutError(f"timed out after {timeout_s} s waiting for {what}")
            self.ex.spin_once(timeout_sec=0.02)

    def spin_for(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.ex.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        try:
            self.node.destroy_node()
        finally:
            self.rclpy.shutdown(context=self.ctx)


def wait_log(proc, text: str, timeout_s: float = 20.0) -> None:
    t_end = time.monotonic() + timeout_s
    while text not in proc.log_text():
        if proc.poll() is not None:
            raise RuntimeError(f"{proc.name} exited ({proc.poll()}) before logging {text!r}:\n{proc.log_text()}")
        if time.monotonic() > t_end:
            raise TimeoutError(f"{proc.name} did not log {text!r} in {timeout_s} s:\n{proc.log_text()}")
        time.sleep(0.05)
