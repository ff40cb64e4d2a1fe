"""Trivial stoichiometric feed-forward injector: answers each plant step with fuel = MAF / AFR_target.

Lockstep role (docs/ARCHITECTURE.md): for every ``/engine/sensors`` (afr_hil_msgs/EcuSensors) of step k it
publishes one ``/plant/injector_cmd`` (afr_hil_msgs/InjectorCommand) with ``step = k``,
``fuel_mass_flow_g_s = mass_air_flow_g_s / afr_target``, ``controller_name = "stoich_ff"`` and ``source_node`` =
its fully qualified name. It publishes no /controller/status, so the plant's injector arbiter grants it the
injector only while no controller node announced itself. No feedback: it is
the reference "controller" for the plant's benchmarks and the demo, and what a closed-loop controller must beat.

No ECU base functions: an ideal reference injector. The overrun fuel cut and the rev limiter are the ECU's
(afr_controller_node.core.ecu_functions) and this node cannot import the controller package (package graph), so
it fuels every step, overruns included; the plant's own protection cut still limits the speed. The in-process
equivalent with the base functions is afr_bench.lab.stoich.StoichController.

Parameters:
- ``afr_target`` (double, default 14.7 [-]): desired air/fuel ratio; must be finite and within 5..30.

Repeated and stale steps (ARCHITECTURE.md lockstep rule 4): a repeated step k is answered with the cached answer
for k (not recomputed), a step older than the last answered one is ignored.

Malformed sensor values (NaN, inf, negative MAF) give a zero fuel command for that step plus a rate-limited
warning, never a NaN on the wire.
"""
from __future__ import annotations

import math
import sys

import rclpy
import rclpy.executors
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node

from afr_hil_common.rt import apply_from_env
from afr_hil_common.ros_qos import LOCKSTEP_QOS, WRITER_QOS   # ARCHITECTURE.md "QoS"
from afr_hil_msgs.msg import EcuSensors, InjectorCommand
from afr_hil_common.fuel import AFR_STOICH_GASOLINE
from afr_hil_spin import HotLoop, stopped_by_shutdown

CONTROLLER_NAME = "stoich_ff"
AFR_STOICH_DEFAULT = AFR_STOICH_GASOLINE   # default afr_target [-]
AFR_TARGET_RANGE = (5.0, 30.0)     # anything outside is a typo, not a mixture an SI engine runs on


def _check_afr_target(value) -> str | None:
    """None if ``value`` is a usable AFR target, else the reason."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"afr_target must be a number, got {value!r}"
    if not math.isfinite(value) or not AFR_TARGET_RANGE[0] <= value <= AFR_TARGET_RANGE[1]:
        return f"afr_target must be within {AFR_TARGET_RANGE[0]}..{AFR_TARGET_RANGE[1]}, got {value!r}"
    return None


def stoich_fuel_g_s(maf_g_s: float, afr_target: float) -> float | None:
    """Fuel mass flow [g/s] that makes ``maf_g_s`` [g/s] of air burn at ``afr_target``; None if MAF is unusable."""
    if not math.isfinite(maf_g_s) or maf_g_s < 0.0:
        return None
    return maf_g_s / afr_target


class StoichInjectorNode(Node):
    def __init__(self) -> None:
        super().__init__("stoich_injector")
        self.declare_parameter(
            "afr_target", AFR_STOICH_DEFAULT,
            ParameterDescriptor(description="desired air/fuel ratio [-]; fuel = MAF / afr_target"))
        reason = _check_afr_target(self.get_parameter("afr_target").value)
        if reason:
            raise ValueError(reason)
        self._afr_target = float(self.get_parameter("afr_target").value)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._pub = self.create_publisher(InjectorCommand, "/plant/injector_cmd", WRITER_QOS)
        self._sub = self.create_subscription(EcuSensors, "/engine/sensors", self._on_sensors, LOCKSTEP_QOS)
        self.answered = 0
        self.bad_inputs = 0
        self.repeats = 0
        self.stale = 0
        self._last_cmd: InjectorCommand | None = None
        self.get_logger().info(f"stoich_ff ready: fuel = MAF / {self._afr_target:g}")

    def _on_set_parameters(self, params) -> SetParametersResult:
        for p in params:
            if p.name == "afr_target":
                reason = _check_afr_target(p.value)
                if reason:
                    return SetParametersResult(successful=False, reason=reason)
        for p in params:
            if p.name == "afr_target":
                self._afr_target = float(p.value)
        return SetParametersResult(successful=True)

    def _on_sensors(self, msg: EcuSensors) -> None:
        last = self._last_cmd
        if last is not None and msg.step == last.step:
            self.repeats += 1           # the plant re-sent step k: answer it again, identically
            self._pub.publish(last)
            return
        if last is not None and msg.step < last.step:
            self.stale += 1
            self.get_logger().warn(f"ignoring stale step {msg.step} (last answered {last.step})",
                                   throttle_duration_sec=1.0)
            return
        fuel = stoich_fuel_g_s(msg.mass_air_flow_g_s, self._afr_target)
        if fuel is None:
            self.bad_inputs += 1
            self.get_logger().warn(
                f"step {msg.step}: unusable MAF {msg.mass_air_flow_g_s!r} g/s, commanding 0 fuel "
                f"({self.bad_inputs} bad inputs so far)", throttle_duration_sec=1.0)
            fuel = 0.0
        cmd = InjectorCommand()
        cmd.header.stamp = msg.header.stamp          # answers that step: same (simulated) time stamp
        cmd.header.frame_id = msg.header.frame_id
        cmd.step = msg.step
        cmd.fuel_mass_flow_g_s = fuel
        cmd.controller_name = CONTROLLER_NAME
        cmd.source_node = self.get_fully_qualified_name()   # identity for the plant's injector arbiter
        self._pub.publish(cmd)
        self._last_cmd = cmd
        self.answered += 1
        if self.answered == 1 or self.answered % 1000 == 0:
            self.get_logger().info(f"answered {self.answered} steps (step {msg.step}: "
                                   f"MAF {msg.mass_air_flow_g_s:.3f} g/s -> fuel {fuel:.4f} g/s)")


def main(args=None) -> int:
    rt = apply_from_env()        # before rclpy starts its threads: they inherit the policy
    rclpy.init(args=args)
    if rt:
        rclpy.logging.get_logger("stoich_injector").info(f"scheduling: {rt}")
    try:
        node = StoichInjectorNode()
    except ValueError as exc:
        print(f"stoich_injector_node: invalid parameter: {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    hot = None
    try:   # a signal may shut the context down at any point from here: the except clauses below
        executor = rclpy.executors.SingleThreadedExecutor()
        executor.add_node(node)
        hot = HotLoop(executor, node, ("/engine/sensors",))   # lean per-step wait (afr_hil_spin: why)
        while rclpy.ok():
            hot.spin_once(0.05)
    except BaseException as exc:  # noqa: BLE001 - a signal inside a take raises RCLError/RuntimeError: clean
        if not stopped_by_shutdown(exc):
            raise
    finally:
        summary = (f"stopping after {node.answered} answered steps, {node.bad_inputs} bad inputs, "
                   f"{node.repeats} repeated, {node.stale} stale")
        if rclpy.ok():
            node.get_logger().info(summary)
        else:  # a signal already shut the context down: /rosout is gone, the console is not
            print(f"[stoich_injector] {summary}", file=sys.stderr, flush=True)
        if hot is not None:
            hot.destroy()   # release the held handles before the node's entities go
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
