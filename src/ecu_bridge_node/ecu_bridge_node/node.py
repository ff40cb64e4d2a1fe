"""ecu_bridge_node: the bench's ROS topics on a CAN bus, in one of two directions (parameter ``direction``).

- ``engine_on_can`` ("controller on the bench"): an engine, or a real ECU in bypass, on CAN. Sensor frames ->
  ``/engine/sensors`` + ``/engine/lambda``; ``/plant/injector_cmd`` -> ECU_INJ frames (only the granted
  controller's: the same ``InjectorArbiter`` as the plant's, fed by ``/controller/status``), ECU_STATUS every
  100 ms. The controller nodes run unchanged against it.
- ``ecu_on_can`` ("HIL"): a hardware ECU on CAN. The plant's ``/engine/sensors`` -> sensor frames; the ECU's
  ECU_INJ frames -> ``/plant/injector_cmd`` (``source_node`` = this node). The plant runs unchanged.

Both publish ``/can_bridge/status`` (CanBridgeStatus). Real time only: the bridge forwards what arrives when it
arrives (a real ECU has no lockstep). Frames come and go through core/ (cantools + DBC, E2E checks,
supervision) and can_io.py (python-can, reconnect, BLF/ASC log); this module only translates and times.

Parameters: ``direction``, ``interface`` (socketcan), ``channel`` (can0), ``bitrate`` (500000), ``can_log`` (""
or a .blf/.asc path), ``timeout_cycles`` (3), ``max_delta_counter`` (1), ``coolant_temperature_k`` (ecu_on_can:
the value sent as coolant temperature, 363.15 K: the plant models a warm engine and has no coolant state),
``control_period_s`` (engine_on_can: dt_s of the published sensors, 0.01), ``stale_steps`` (ecu_on_can: an
injector frame answering a sample more than this many samples old is rejected as stale, 50), ``watchdog_steps``
(engine_on_can: the arbiter's silence limit, 10), ``latency_trace`` ("" or a .npy path: per-hop times of each
sample, core/hop_trace.py, written at exit; bench/can_loop_bench.py).
"""
from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections import Counter

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from afr_hil_common.injector_arbiter import InjectorArbiter
from afr_hil_common.fuel import AFR_STOICH_GASOLINE
from afr_hil_common.lambda_sensor_model import LAMBDA_MAX, LAMBDA_MIN   # the bench sensor's clip range
from afr_hil_common.ros_qos import LOCKSTEP_QOS, STATUS_QOS, WRITER_QOS
from afr_hil_msgs.msg import (CanBridgeStatus, ControllerStatus, EcuSensors, InjectorCommand, InjectorGrant,
                              LambdaSensor)
from afr_hil_spin import until_shutdown

from .can_io import CanPort
from .core import hop_trace as ht
from .core.codec import Decoded, FrameDecoder
from .core.database import ECU_FRAMES, ENGINE_FRAMES, frame_specs, load_database
from .core.samples import (KIND_NAMES, EngineFrameSender, EngineSample, InjectorFrameSender, InjectorSample,
                           SensorAssembler, injector_from_frame)
from afr_hil_common.rt import apply_from_env
from .core.supervision import FrameSupervisor

DIRECTIONS = ("engine_on_can", "ecu_on_can")
AFR_STOICH = AFR_STOICH_GASOLINE        # /engine/lambda's afr field only (the controllers read lambda)


class EcuBridgeNode(Node):
    def __init__(self, node_name: str = "ecu_bridge") -> None:
        super().__init__(node_name)
        p = lambda n, d: self.declare_parameter(n, d).value  # noqa: E731
        self.direction = p("direction", "engine_on_can")
        if self.direction not in DIRECTIONS:
            raise ValueError(f"direction: {self.direction!r} must be one of {DIRECTIONS}")
        self.interface, self.channel = str(p("interface", "socketcan")), str(p("channel", "can0"))
        bitrate, log = int(p("bitrate", 500000)), str(p("can_log", ""))
        timeout_cycles, max_delta = float(p("timeout_cycles", 3.0)), int(p("max_delta_counter", 1))
        self.coolant_k = float(p("coolant_temperature_k", 363.15))
        self.dt_s = float(p("control_period_s", 0.01))
        self.stale_steps = int(p("stale_steps", 50))
        watchdog_steps = int(p("watchdog_steps", 10))
        trace_path = str(p("latency_trace", ""))
        for name, v in (("timeout_cycles", timeout_cycles), ("coolant_temperature_k", self.coolant_k),
                        ("control_period_s", self.dt_s)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be finite and > 0, got {v}")
        if log and not log.endswith((".blf", ".asc")):
            raise ValueError(f"can_log: {log!r} must end in .blf or .asc (python-can's loggers)")
        self.fqn = self.get_namespace().rstrip("/") + "/" + self.get_name()
        db = load_database()
        engine_side = self.direction == "ecu_on_can"     # this bridge speaks for the engine (the plant)
        rx_names = ECU_FRAMES if engine_side else ENGINE_FRAMES
        self.decoder = FrameDecoder(rx_names, db, max_delta)
        self.extra_rejects: Counter = Counter()
        if trace_path and not trace_path.endswith(".npy"):
            raise ValueError(f"latency_trace: {trace_path!r} must end in .npy")
        self.trace = ht.HopTrace(trace_path) if trace_path else None
        self._t_rx_ns = 0                 # when the frame being handled was read (receive thread)
        self.port = CanPort(self.interface, self.channel, bitrate, log)
        self.lock = threading.Lock()
        self._valid_seen: tuple = ()
        self.status_pub = self.create_publisher(CanBridgeStatus, "/can_bridge/status", WRITER_QOS)
        if engine_side:
            self.sender = EngineFrameSender(db)
            self.sup = FrameSupervisor(frame_specs(db), rx_names, timeout_cycles)
            self.newest_step: int | None = None
            self.ecu_kind = "can_ecu"
            self.cmd_pub = self.create_publisher(InjectorCommand, "/plant/injector_cmd", WRITER_QOS)
            self.create_subscription(EcuSensors, "/engine/sensors", self._on_plant_sensors, LOCKSTEP_QOS)
        else:
            self.inj = InjectorFrameSender(db)
            self.assembler = SensorAssembler(db, timeout_cycles)
            self.sup = self.assembler.sup
            self.arbiter = InjectorArbiter(watchdog_steps)
            self.kinds: dict[str, str] = {}      # controller kind per node (from /controller/status)
            self.sensors_pub = self.create_publisher(EcuSensors, "/engine/sensors", WRITER_QOS)
            self.lambda_pub = self.create_publisher(LambdaSensor, "/engine/lambda", WRITER_QOS)
            self.create_subscription(InjectorCommand, "/plant/injector_cmd", self._on_controller_cmd, LOCKSTEP_QOS)
            self.create_subscription(ControllerStatus, "/controller/status", self._on_controller_status, STATUS_QOS)
            # the bridge grants the injector on this side, as the plant does on its own: same topic, same message
            self.grant_pub = self.create_publisher(InjectorGrant, "/plant/injector_grant", STATUS_QOS)
            self.create_timer(0.1, self._heartbeat)
        self.create_timer(0.1, self._publish_status)
        self._running = True
        self.rx = threading.Thread(target=self._rx_loop, name="can_rx", daemon=True)
        self.rx.start()
        self.get_logger().info(f"{self.direction}: {self.interface}:{self.channel} at {bitrate} bit/s"
                               + (f", logging to {log}" if log else ""))

    # ------------------------------------------------------------------ CAN receive (own thread)
    def _rx_loop(self) -> None:
        while self._running:
            msg = self.port.recv(0.005)
            if msg is None:
                continue
            self._t_rx_ns = time.monotonic_ns()
            d = self.decoder.decode_message(msg)
            if not isinstance(d, Decoded):
                continue
            try:
                if self.direction == "ecu_on_can":
                    self._on_ecu_frame(d)
                else:
                    self._on_engine_frame(d)
            except Exception as exc:      # a bad frame must never end the bridge
                self.extra_rejects["handler_error"] += 1
                self.get_logger().error(f"frame {d.name}: {exc!r}", throttle_duration_sec=2.0)

    # ------------------------------------------------------------------ ecu_on_can (HIL)
    def _on_plant_sensors(self, m: EcuSensors) -> None:
        if self.trace is not None:
            self.trace.mark(ht.SENSORS_IN, int(m.step))
        lam = float(m.lambda_sensor)
        clipped = math.isfinite(lam) and (lam <= LAMBDA_MIN + 1e-9 or lam >= LAMBDA_MAX - 1e-9)
        s = EngineSample(step=int(m.step), speed_rpm=m.engine_speed_rpm, map_kpa=m.manifold_pressure_kpa,
                         maf_g_s=m.mass_air_flow_g_s, throttle_deg=m.throttle_deg, iat_k=m.manifold_temperature_k,
                         coolant_k=self.coolant_k, lambda_value=lam, lambda_clipped=clipped)
        with self.lock:
            frames = self.sender.frames(s)
            self.newest_step = s.step
        for f in frames:
            self.port.send(f)
        if self.trace is not None:
            self.trace.mark(ht.SYNC_SENT, s.step)

    def _on_ecu_frame(self, d: Decoded) -> None:
        now = time.monotonic()
        self.sup.accepted(d.name, now)
        if d.name == "ECU_STATUS":
            self.ecu_kind = KIND_NAMES.get(int(d.values["ControllerKind"]), "other")
            return
        with self.lock:
            newest = self.newest_step
        if newest is None:
            self.extra_rejects["stale"] += 1
            return
        c = injector_from_frame(d, newest)
        if c.step < newest - self.stale_steps or c.step > newest:
            self.extra_rejects["stale"] += 1    # answers a sample long gone (e.g. queued while the link was down)
            return
        m = InjectorCommand()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = self.fqn
        m.step, m.fuel_mass_flow_g_s, m.release = int(c.step), float(c.fuel_g_s), bool(c.release)
        m.controller_name, m.source_node = f"can:{self.ecu_kind}", self.fqn
        self.cmd_pub.publish(m)
        if self.trace is not None:
            self.trace.mark(ht.INJ_RECEIVED, m.step, self._t_rx_ns)
            self.trace.mark(ht.CMD_PUBLISHED, m.step)

    # ------------------------------------------------------------------ engine_on_can
    def _on_engine_frame(self, d: Decoded) -> None:
        s = self.assembler.on_frame(d, time.monotonic())
        if s is None:
            return
        m = EcuSensors()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = self.fqn
        m.step, m.dt_s = int(s.step), self.dt_s
        m.engine_speed_rpm, m.manifold_pressure_kpa = s.speed_rpm, s.map_kpa
        m.manifold_temperature_k, m.mass_air_flow_g_s = s.iat_k, s.maf_g_s
        m.throttle_deg, m.lambda_sensor = s.throttle_deg, s.lambda_value
        self.sensors_pub.publish(m)
        lam = LambdaSensor()
        lam.header, lam.step = m.header, m.step
        lam.lambda_value, lam.afr, lam.saturated = s.lambda_value, s.lambda_value * AFR_STOICH, s.lambda_clipped
        self.lambda_pub.publish(lam)
        if self.trace is not None:
            self.trace.mark(ht.SYNC_RECEIVED, m.step, self._t_rx_ns)
            self.trace.mark(ht.SENSORS_PUBLISHED, m.step)
        with self.lock:
            if s.step > 0:
                self.arbiter.advanced(s.step - 1)
            self.newest_step = s.step
            changes = self.arbiter.pop_changes()
        self._publish_grants(changes)
        if s.valid and not all(s.valid.values()):
            bad = sorted(n for n, ok in s.valid.items() if not ok)
            self.get_logger().warn(f"sample {s.step}: frame(s) {', '.join(bad)} timed out: held / lambda invalid",
                                   throttle_duration_sec=2.0)

    def _forward(self, commands) -> None:
        for step, (fuel_g_s, release) in commands:
            f = self.inj.injector(InjectorSample(step=step, fuel_g_s=fuel_g_s, release=release))
            if f is not None:
                self.port.send(f)
                if self.trace is not None:
                    self.trace.mark(ht.INJ_SENT, step)

    def _on_controller_cmd(self, m: InjectorCommand) -> None:
        if self.trace is not None:
            self.trace.mark(ht.CMD_IN, int(m.step))
        if not math.isfinite(m.fuel_mass_flow_g_s):
            self.extra_rejects["non_finite_command"] += 1
            return
        with self.lock:
            cmds = self.arbiter.command(m.source_node, int(m.step), (m.fuel_mass_flow_g_s, bool(m.release)),
                                        bool(m.release))
            changes = self.arbiter.pop_changes()
        self._forward(cmds)
        self._publish_grants(changes)

    def _on_controller_status(self, m: ControllerStatus) -> None:
        with self.lock:
            cmds = self.arbiter.status(m.node_name, bool(m.active), int(m.last_step))
            self.kinds[m.node_name] = m.controller
            changes = self.arbiter.pop_changes()
        self._forward(cmds)
        self._publish_grants(changes)

    def _publish_grants(self, changes) -> None:
        for ch in changes:
            g = InjectorGrant()
            g.header.stamp = self.get_clock().now().to_msg()
            g.owner, g.since_step, g.previous_owner = ch.owner or "", max(int(ch.since_step), 0), ch.previous_owner or ""
            g.reason = int(ch.reason)
            strays = sorted(self.arbiter.strays.items())
            g.stray_commands = self.arbiter.stray_total
            g.stray_sources, g.stray_counts = [s for s, _ in strays], [n for _, n in strays]
            self.grant_pub.publish(g)

    def _heartbeat(self) -> None:
        now = time.monotonic()
        timeout = not all(self.sup.valid(n, now) for n in ("ENG_SYNC", "ENG_AIR", "ENG_LAMBDA"))
        with self.lock:
            owner = self.arbiter.owner
            kind = self.kinds.get(owner, "other") if owner else "none"
        f = self.inj.status(kind, owner is not None, sensor_timeout=timeout)
        self.port.send(f)

    # ------------------------------------------------------------------ diagnostics
    def _publish_status(self) -> None:
        now = time.monotonic()
        valid = self.sup.all_valid(now)
        st = CanBridgeStatus()
        st.header.stamp = self.get_clock().now().to_msg()
        st.direction, st.interface, st.channel = self.direction, self.interface, self.channel
        p = self.port
        st.link_up, st.reconnects, st.frames_sent, st.frames_received = p.up, p.reconnects, p.sent, p.received
        st.frames_accepted = sum(self.decoder.accepted.values())
        st.frame_names = list(valid)
        st.frame_valid = list(valid.values())
        st.frame_timeouts = [self.sup.timeouts[n] for n in valid]
        rej = self.decoder.rejected + self.extra_rejects
        st.reject_reasons, st.reject_counts = list(rej), [int(v) for v in rej.values()]
        st.link_malformed, st.last_error = p.malformed, p.last_error
        if self.direction == "ecu_on_can":
            st.values_clipped = sum(self.sender.clipped.values())
            st.frames_skipped = sum(self.sender.skipped.values())
        else:
            st.values_clipped = self.inj.clipped
            st.injector_strays = self.arbiter.stray_total
        self.status_pub.publish(st)
        key = tuple(valid.values())
        if key != self._valid_seen and self._valid_seen:
            bad = [n for n, ok in valid.items() if not ok]
            self.get_logger().warn(f"frames invalid (timed out): {bad}" if bad else "all supervised frames valid")
        self._valid_seen = key

    def summary(self) -> str:
        rej = dict(self.decoder.rejected + self.extra_rejects)
        return (f"{self.direction}: sent {self.port.sent}, received {self.port.received}, accepted "
                f"{sum(self.decoder.accepted.values())}, rejected {rej or 0}, timeouts {self.sup.timeouts}, "
                f"reconnects {self.port.reconnects}, link bytes malformed {self.port.malformed}")

    def close(self) -> None:
        self._running = False
        self.rx.join(timeout=1.0)
        self.port.close()
        if self.trace is not None:
            try:
                self.get_logger().info(f"latency trace: {len(self.trace.rows())} marks to {self.trace.save()}"
                                       + (f", {self.trace.overflow} beyond its capacity" if self.trace.overflow
                                          else ""))
            except OSError as exc:            # an unwritable path must not stop the node's shutdown
                self.get_logger().error(f"latency trace not written: {exc}")


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    # two busy threads (CAN receive, executor): hand the GIL over after 0.5 ms, not Python's default 5 ms, which
    # would sit in the sensor-to-injector path
    sys.setswitchinterval(0.0005)
    rt = apply_from_env()        # before rclpy starts its threads: they inherit the policy
    rclpy.init(args=argv if argv is not None else sys.argv)
    try:
        node = EcuBridgeNode()
    except ValueError as exc:
        print(f"ecu_bridge_node: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    if rt:
        node.get_logger().info(f"scheduling: {rt}")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        with until_shutdown(node.context):   # a signal inside a take raises RuntimeError, not a clean exception
            ex.spin()
    finally:
        node.get_logger().info(node.summary())
        node.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
