"""afr_controller_node: a managed (lifecycle) node that runs one AFR controller (pid | fuzzy_pid | nn).

Roles
    lifecycle *active*    the one controller that answers every /engine/sensors (step k) with one
                          /plant/injector_cmd (step k) — a LifecyclePublisher, so it can only publish while active;
    lifecycle *inactive*  standby: it receives the same sensors and the applied /plant/injector_cmd and calls
                          ``controller.track`` so that a take-over is bumpless.
Every node publishes /controller/status (reliable, transient-local) on each state change and once a second, and
/controller/diagnosis (afr_hil_msgs/msg/DiagnosisStatus: the active OBD codes of ``ctrl.diagnosis``,
core/diagnosis.py) on every code set or cleared and once a second; standby nodes run the diagnosis too.

Live hand-over (``~/switch_controller``, afr_hil_msgs/srv/SwitchController; ``afr-bench switch``): the protocol,
its races and every decision are in the ROS-free ``core.handover.HandoverMachine``; this node is its adapter: it
feeds it the messages, lifecycle transitions, graph views and the monotonic clock, and carries out the actions it
returns (publish, lifecycle transition, call a peer's service, answer the service). In short: the active node A
answers the steps before the switch step S, releases and confirms on /controller/status; the armed target B
activates on that confirmation (or when A is dead: absent from the graph and silent for PEER_DEAD_AFTER_S) and
answers step S. Never a step with two commands, in lockstep none without one.
Safety: on_activate refuses while another live node reports itself active (also for `ros2 lifecycle set`).
No active node (it died; the plant's watchdog is injecting): a switch request to a standby activates it for the
next step; a restarted node comes up inactive (autostart=configure) and can be activated that way.

Parameters: controller (pid|fuzzy_pid|nn), config ('' = shipped controllers.yaml), autostart
(none|configure|activate), desired_afr (0 = from YAML; 14.664 for the catalyst tests), nn_weights ('' = YAML).
Units: messages carry rpm, kPa, g/s; conversion to SI at this edge with ``afr_hil_common`` (units, sensors): the
same functions as the in-process harness, so lockstep runs are bit-identical. QoS from ``afr_hil_common.ros_qos``.
"""
from __future__ import annotations

import math
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from afr_hil_common.rt import apply_from_env
from afr_hil_common.lockstep import CONTROL_DT_S, fallback_fuel_kg_s
from afr_hil_common.ros_qos import DIAGNOSIS_QOS, LOCKSTEP_QOS, STATUS_QOS, WRITER_QOS
from afr_hil_common.sensors import sensors_from_wire
from afr_hil_common.units import g_s_to_kg_s, kg_s_to_g_s
from afr_hil_msgs.msg import ControllerStatus, DiagnosisStatus, EcuSensors, InjectorCommand
from afr_hil_msgs.srv import SwitchController
from afr_hil_spin import HotLoop, stopped_by_shutdown

from .core import KINDS, load_params, make_controller
from .core.diagnosis import DESCRIPTIONS
from .core.handover import (Activate, CallPeer, Deactivate, HandoverMachine, Log, PeerStatus, PublishCommand,
                            PublishStatus, Reply)

# latched, with a history: a set and its clear in one step (or a reader that lags) lose neither

__all__ = ["AfrControllerNode", "LOCKSTEP_QOS", "STATUS_QOS", "WRITER_QOS", "main", "sensors_from_msg"]


def sensors_from_msg(msg: EcuSensors):
    d = {"engine_speed_rpm": msg.engine_speed_rpm, "manifold_pressure_kpa": msg.manifold_pressure_kpa,
         "manifold_temperature_k": msg.manifold_temperature_k, "mass_air_flow_g_s": msg.mass_air_flow_g_s,
         "throttle_deg": msg.throttle_deg, "lambda_sensor": msg.lambda_sensor}
    t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    return sensors_from_wire(d, t)


class AfrControllerNode(LifecycleNode):
    """Adapter: feeds messages, lifecycle transitions, graph views and time to ``HandoverMachine`` and carries
    out the actions it returns (core/handover.py)."""

    def __init__(self, node_name: str = "afr_controller", **kwargs):
        super().__init__(node_name, **kwargs)
        self.declare_parameter("controller", "pid")
        self.declare_parameter("config", "")
        self.declare_parameter("autostart", "configure")
        self.declare_parameter("desired_afr", 0.0)
        self.declare_parameter("nn_weights", "")
        self.declare_parameter("ecu_calibration", "")   # ecu kind: calibration YAML ("" = the shipped one)
        self.declare_parameter("ecu_trims_file", "")    # ecu kind: long-term trims, loaded at start, saved at the end
        self.fqn = self.get_fully_qualified_name()
        self.ctrl = None
        self.machine: HandoverMachine | None = None
        self.kind = str(self.get_parameter("controller").value)
        self.clients_: dict[str, object] = {}
        self.status_pub = None
        self.cmd_pub = None
        self._faults_seen = 0          # lambda sensor faults already warned about
        self._fault_warn_t = -math.inf
        self.diag_pub = None
        self._diag_step = -1           # the last sensor step the diagnosis saw

    # ---------------------------------------------------------------------------- views of the machine's state
    @property
    def is_active(self) -> bool:
        return self.machine is not None and self.machine.active

    @property
    def peers(self) -> dict:
        return self.machine.peers if self.machine is not None else {}

    @property
    def last_step(self) -> int:
        return self.machine.last_step if self.machine is not None else -1

    @property
    def double_publish_seen(self) -> int:
        return self.machine.double_publish_seen if self.machine is not None else 0

    def _alive(self, fqn: str) -> bool:
        self._feed_graph()
        return self.machine is not None and self.machine.alive(fqn)

    def _live_active_peers(self) -> list[str]:
        self._feed_graph()
        return self.machine.live_active_peers() if self.machine is not None else []

    # ------------------------------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.kind = str(self.get_parameter("controller").value)
        if self.kind not in KINDS:
            self.get_logger().error(f"controller: unknown kind {self.kind!r} (expected {', '.join(KINDS)})")
            return TransitionCallbackReturn.FAILURE
        overrides: dict = {}
        afr = float(self.get_parameter("desired_afr").value)
        if afr != 0.0:
            overrides["feedforward"] = {"desired_afr": afr}
        weights = str(self.get_parameter("nn_weights").value)
        if weights:
            overrides["nn"] = {"weights": weights}
        config = str(self.get_parameter("config").value) or None
        trims = str(self.get_parameter("ecu_trims_file").value)
        if trims and self.kind == "ecu":
            overrides["ecu"] = {"trims_path": trims}
        try:
            self.ctrl = make_controller(self.kind, config, overrides,
                                        ecu_calibration=str(self.get_parameter("ecu_calibration").value) or None)
            ff = load_params(config, {k: v for k, v in overrides.items() if k != "ecu"})["feedforward"]
            afr_stoich = ff.afr_stoich   # what this calibration calls stoichiometric (the watchdog's rule)
        except (ValueError, OSError) as exc:
            self.get_logger().error(f"configure failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        self.machine = HandoverMachine(self.fqn, self.kind, self.ctrl, time.monotonic,
                                       watchdog_fuel=lambda s: fallback_fuel_kg_s(s.maf_kg_s, afr_stoich))
        self.cmd_pub = self.create_lifecycle_publisher(InjectorCommand, "/plant/injector_cmd", WRITER_QOS)
        self.status_pub = self.create_publisher(ControllerStatus, "/controller/status", STATUS_QOS)
        self.diag_pub = self.create_publisher(DiagnosisStatus, "/controller/diagnosis", DIAGNOSIS_QOS)
        self.sub_sensors = self.create_subscription(EcuSensors, "/engine/sensors", self._on_sensors, LOCKSTEP_QOS)
        self.sub_cmd = self.create_subscription(InjectorCommand, "/plant/injector_cmd", self._on_cmd, LOCKSTEP_QOS)
        self.sub_status = self.create_subscription(ControllerStatus, "/controller/status", self._on_status,
                                                   STATUS_QOS)
        self.srv = self.create_service(SwitchController, "~/switch_controller", self._on_switch)
        self.timer = self.create_timer(1.0, self._on_timer)
        self.get_logger().info(f"configured: controller={self.kind}")
        self._run([self.machine.status()])
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.machine is None:
            return TransitionCallbackReturn.FAILURE
        self._feed_graph()
        ok, actions = self.machine.on_lifecycle_activate()
        if not ok:
            self._run(actions)
            return TransitionCallbackReturn.FAILURE
        ret = super().on_activate(state)
        self._run(actions)
        return ret

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        ret = super().on_deactivate(state)
        if self.machine is not None:
            self._run(self.machine.on_lifecycle_deactivate())
        return ret

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        for attr in ("sub_sensors", "sub_cmd", "sub_status"):
            if hasattr(self, attr):
                self.destroy_subscription(getattr(self, attr))
                delattr(self, attr)
        if hasattr(self, "srv"):
            self.destroy_service(self.srv)
            del self.srv
        if hasattr(self, "timer"):
            self.destroy_timer(self.timer)
            del self.timer
        if self.cmd_pub is not None:
            self.destroy_lifecycle_publisher(self.cmd_pub) if hasattr(self, "destroy_lifecycle_publisher") \
                else self.destroy_publisher(self.cmd_pub)
            self.cmd_pub = None
        self.ctrl = None
        self.machine = None
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.machine is not None:
            self._run(self.machine.on_shutdown())
        return super().on_shutdown(state)

    # ------------------------------------------------------------------------------------------ actions
    def _run(self, actions: list) -> Reply | None:
        """Carry out the machine's actions in order; returns the switch reply if there is one."""
        reply = None
        for i, a in enumerate(actions):
            if isinstance(a, PublishCommand):
                # the node's last command before it releases the injector says so (the plant's arbiter hands
                # the grant over after this step; the status that follows says the same on another topic)
                release = any(isinstance(b, Deactivate) for b in actions[i + 1:])
                self._publish_cmd(a.step, a.fuel_kg_s, release)
            elif isinstance(a, PublishStatus):
                self._publish_status(a)
            elif isinstance(a, Activate):
                if not self._transition(self.trigger_activate) or not self.cmd_pub.is_activated:
                    # answering now would publish into a disabled publisher: drop the rest of this batch
                    self._run(self.machine.activation_failed())
                    replied = any(isinstance(r, Reply) for r in actions[i + 1:])
                    return Reply(False, "activation refused") if replied else None
            elif isinstance(a, Deactivate):
                self._transition(self.trigger_deactivate)
            elif isinstance(a, CallPeer):
                self._call_switch(a.node, a.target, a.at_step)
            elif isinstance(a, Log):
                if a.level == "error":   # one call site per severity: rclpy's logger insists
                    self.get_logger().error(a.text)
                else:
                    self.get_logger().info(a.text)
            elif isinstance(a, Reply):
                reply = a
        return reply

    def _transition(self, trigger) -> bool:
        try:
            return trigger() == TransitionCallbackReturn.SUCCESS
        except Exception as exc:  # noqa: BLE001 - RCLError: not possible from the current lifecycle state
            self.get_logger().error(f"lifecycle transition failed: {exc}")
            return False

    def _feed_graph(self) -> None:
        if self.machine is not None:
            names = {(ns.rstrip("/") + "/" + n) for n, ns in self.get_node_names_and_namespaces()}
            self.machine.on_graph(names)

    def _publish_status(self, st: PublishStatus) -> None:
        if self.status_pub is None:
            return
        m = ControllerStatus()
        m.header.stamp = self.get_clock().now().to_msg()
        m.node_name = self.fqn
        m.controller = self.kind
        m.active = st.active
        m.last_step = int(st.last_step)
        m.last_command_g_s = float(kg_s_to_g_s(st.last_command_kg_s))
        self.status_pub.publish(m)

    def _publish_cmd(self, k: int, fuel_kg_s: float, release: bool = False) -> None:
        m = InjectorCommand()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = self.fqn  # kept for bags and tools that read the source there
        m.step = int(k)
        m.fuel_mass_flow_g_s = float(kg_s_to_g_s(fuel_kg_s))
        m.controller_name = self.kind
        m.source_node = self.fqn      # the plant's arbiter applies only the granted node's commands
        m.release = bool(release)
        self.cmd_pub.publish(m)

    def _client(self, node: str):
        cli = self.clients_.get(node)
        if cli is None:
            cli = self.create_client(SwitchController, node + "/switch_controller")
            self.clients_[node] = cli
        return cli

    def _call_switch(self, node: str, target: str, at_step: int) -> None:
        cli = self._client(node)
        req = SwitchController.Request()
        req.target = target
        req.at_step = int(max(at_step, 0))
        cli.call_async(req)  # fire and forget: the outcome is visible on /controller/status

    # ------------------------------------------------------------------------------------------ callbacks
    def _on_sensors(self, msg: EcuSensors) -> None:
        if self.machine is None:
            return
        dt = float(msg.dt_s) if math.isfinite(msg.dt_s) and msg.dt_s > 0 else CONTROL_DT_S
        self._run(self.machine.on_sensors(int(msg.step), sensors_from_msg(msg), dt))
        self._check_faults(int(msg.step))
        self._diag_step = int(msg.step)
        self._publish_dtc_events()

    def _diagnosis(self):
        return getattr(self.ctrl, "diagnosis", None) if self.ctrl is not None else None

    def _publish_dtc_events(self) -> None:
        """One DiagnosisStatus per code set or cleared since the last call (``Diagnosis.take_new_events``), logged
        too."""
        d = self._diagnosis()
        if d is None:
            return
        for ev in d.take_new_events():
            text = f"{ev.edge} {ev.code} at {ev.time_s:.2f} s"
            if ev.edge == "set":   # one call site per severity: rclpy's logger insists
                self.get_logger().warning(f"step {self._diag_step}: diagnosis: {text} "
                                          f"({DESCRIPTIONS.get(ev.code, 'unknown code')})")
            else:
                self.get_logger().info(f"step {self._diag_step}: diagnosis: {text}")
            self._publish_diagnosis(text)

    def _publish_diagnosis(self, event: str = "") -> None:
        d = self._diagnosis()
        if self.diag_pub is None or d is None:
            return
        m = DiagnosisStatus()
        m.header.stamp = self.get_clock().now().to_msg()
        m.node_name, m.controller, m.step = self.fqn, self.kind, max(self._diag_step, 0)
        m.active_codes = d.active_codes()
        m.descriptions = [DESCRIPTIONS.get(c, "") for c in m.active_codes]
        m.event = event
        m.codes_set_total = sum(1 for e in d.events if e.edge == "set")
        m.degraded_modes = bool(d.p.degraded_modes)
        m.lambda_degraded = bool(d.lambda_degraded)
        m.air_mode = str(d.air_mode)
        self.diag_pub.publish(m)

    def _check_faults(self, step: int) -> None:
        """Warn (at most every 2 s) while the core reports lambda sensor faults; ControllerStatus has no field
        for them, so the count is also in the summary logged at the end (``log_summary``)."""
        n = self.ctrl.diagnostics.faults.get("lambda_sensor", 0) if self.ctrl is not None else 0
        if n > self._faults_seen:
            now = time.monotonic()
            if now - self._fault_warn_t > 2.0:
                self._fault_warn_t = now
                self.get_logger().warning(
                    f"step {step}: lambda sensor fault (non-finite or outside the sensor range): closed-loop trim "
                    f"held, fuel from the feedforward (fault steps so far: {n})")
        self._faults_seen = n

    def log_summary(self) -> None:
        if self.ctrl is None:
            return
        d = self.ctrl.diagnostics
        faults = ", ".join(f"{k} {v}" for k, v in d.faults.items()) or "none"
        clamped = ", ".join(f"{k} {v}" for k, v in d.clamped.items()) or "none"
        self.get_logger().info(f"{self.kind}: sensor fault steps (closed-loop trim held): {faults}; "
                               f"readings clamped or replaced: {clamped}")
        dg = self._diagnosis()
        if dg is not None:
            sets = [e for e in dg.events if e.edge == "set"]
            self.get_logger().info(f"{self.kind}: diagnosis: {len(sets)} code(s) set ("
                                   f"{', '.join(f'{e.code} at {e.time_s:.2f} s' for e in sets[:10]) or 'none'}); "
                                   f"active now: {', '.join(dg.active_codes()) or 'none'}")
        status = getattr(self.ctrl, "status", None)
        if status is not None:   # ECU base functions (core/ecu_functions.py)
            e = status()
            self.get_logger().info(f"{self.kind}: overrun fuel cut {e.fuel_cut_entries} entries, "
                                   f"{e.fuel_cut_time_s:.2f} s cut; rev limiter {e.rev_limit_steps} steps")
        trims = str(self.get_parameter("ecu_trims_file").value)
        if self.kind == "ecu" and trims:   # the ECU's non-volatile memory: the learnt trims outlive the run
            try:
                self.get_logger().info(f"ecu: long-term trims saved to {self.ctrl.save_trims(trims)}")
            except (OSError, ValueError) as exc:
                self.get_logger().error(f"ecu: long-term trims not saved: {exc}")

    def _on_cmd(self, msg: InjectorCommand) -> None:
        if self.machine is None:
            return
        self._run(self.machine.on_command(int(msg.step), g_s_to_kg_s(msg.fuel_mass_flow_g_s),
                                          msg.source_node or msg.header.frame_id))

    def _on_status(self, msg: ControllerStatus) -> None:
        if self.machine is None:
            return
        st = PeerStatus(msg.node_name, msg.controller, bool(msg.active), int(msg.last_step))
        if msg.node_name != self.fqn and msg.node_name not in self.clients_:
            # matched long before a switch: a client made at switch time waited ~0.1 s for discovery under
            # load, and real-time steps went unanswered meanwhile
            self._client(msg.node_name)
        self._run(self.machine.on_status(st))

    def _on_timer(self) -> None:
        if self.machine is None:
            return
        self._feed_graph()
        self._run(self.machine.on_tick())
        self._publish_diagnosis()

    def _on_switch(self, req, resp):
        resp.switched_at_step = 0
        if self.machine is None:
            resp.success, resp.message = False, "not configured"
            return resp
        self._feed_graph()
        reply = self._run(self.machine.on_switch(req.target, int(req.at_step)))
        if reply is not None:
            resp.success, resp.message, resp.switched_at_step = reply.success, reply.message, reply.switched_at_step
        return resp


def main(argv: list[str] | None = None) -> int:
    import os

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rt = apply_from_env()        # before rclpy starts its threads: they inherit the policy
    rclpy.init(args=argv if argv is not None else sys.argv)
    if rt:
        rclpy.logging.get_logger("afr_controller").info(f"scheduling: {rt}")
    node = hot = None
    try:   # a signal may shut the context down at any point from here, start-up included (then rclpy calls raise)
        node = AfrControllerNode()
        autostart = str(node.get_parameter("autostart").value)
        if autostart in ("configure", "activate"):
            node.trigger_configure()
        if autostart == "activate":
            def _try_activate():
                node.destroy_timer(t_once)
                if node.machine is not None and not node.machine.shut_down and not node._live_active_peers():
                    node.trigger_activate()
            t_once = node.create_timer(1.0, _try_activate)  # let discovery deliver the latched peer statuses
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        # the per-step topics and the hand-over status through a lean wait set, services and timers through the
        # executor every 20 ms (afr_hil_spin); a late status or switch request left real-time steps unanswered
        hot = HotLoop(executor, node, ("/engine/sensors", "/plant/injector_cmd", "/controller/status"),
                      housekeeping_s=0.02)
        while rclpy.ok():
            hot.spin_once(0.02)
    except BaseException as exc:  # noqa: BLE001 - RCLError/RuntimeError from a call a signal interrupted: clean
        if not stopped_by_shutdown(exc):
            raise
    finally:
        try:
            if node is not None and node.machine is not None:
                node.machine.on_shutdown()   # nothing more is answered, whatever is still queued
                try:
                    node.log_summary()
                except Exception:  # noqa: BLE001 - the context may already be gone; the summary is best effort
                    pass
            if hot is not None:
                hot.destroy()   # release the held handles before the node's entities go
            if node is not None:
                node.destroy_node()
        finally:
            if rclpy.ok():
                rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
