"""drive_cycle_node: publishes throttle and load commands (and the vehicle state) for a scenario.

Thin rclpy wrapper around ``drive_cycle_node.core`` (scenario -> profile; see core/scenarios.py).

Parameters
- ``scenario`` (string, default "ece15"): cycle name, dyno profile name, ``random:seed=..``,
  ``constant:throttle=..,load=..`` or a CSV path.
- ``vehicle_yaml`` (string, default "" = packaged config/vehicle.yaml); ``gear_strategy`` (string, "" = the
  cycle's default: regulation / nedc / ftp75 / japan_10_15mode / default).
- ``mode`` ("lockstep" | "realtime"); ``rate_hz`` (double, 100): control rate (must match the plant's control
  period: each answered plant step advances the profile one period); ``exit_on_finish`` (bool, true);
  ``plant_wait_s`` (double, 10; real time: how long to wait for a plant when no ``/engine/state`` publisher
  exists before running on the node's own clock; while one exists the node waits for its first state);
  ``plant_silence_s`` (double, 0.5; real time: no state for this long after the last -> the node's own clock).
- ``journal`` (string, default "" = none; lockstep only): a file, one per run, where each answered step's
  inputs are appended before the answer goes out (core/journal.py). A node whose first state is step 0 starts
  the journal afresh; a node that starts while the plant is at step k > 0 (it was killed and restarted,
  bench/chaos.py) replays the journal and resumes exactly where its predecessor stopped, or, when the journal
  cannot cover step k, logs why and exits with code 4 (EXIT_CANNOT_RESUME) without answering. Without a journal
  a start at step k > 0 only warns (a drive cycle then starts with a vehicle at rest, not the plant's vehicle).

Lockstep: each ``/engine/state`` with step k is answered by ``/plant/throttle_cmd`` and ``/plant/load_cmd``
with step = k (a repeated step gets the same answer again, the profile is not advanced twice), plus
``/vehicle/state``. Realtime: each new ``/engine/state`` step k is answered once, as it arrives, with step = k,
and the profile advances one period per plant step; before the first state nothing is published; the wall clock
takes over when no plant appears within ``plant_wait_s`` or its states stop for ``plant_silence_s`` (the protocol
and why: core/realtime_clock.py, a ROS-free state machine this node feeds with states, checks and ticks).
At the end of the scenario a final VehicleState with cycle_finished = true is published, a summary is
logged and the process exits 0.
"""
from __future__ import annotations

import math
import sys
import time

import rclpy
import rclpy.executors
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node

from afr_hil_common.rt import apply_from_env
from afr_hil_common.ros_qos import LOCKSTEP_QOS, WRITER_QOS
from afr_hil_spin import HotLoop, stopped_by_shutdown
from afr_hil_msgs.msg import EngineState, LoadCommand, ThrottleCommand, VehicleState

from .core.commands import InputCommand, PlantOutputs
from .core.drive_cycle import DriveCycleProfile
from .core.journal import CannotResume, InputJournal, JournalRecord, outputs_from_state, resume
from .core.realtime_clock import RealtimeClock
from .core.scenarios import make_scenario

RPM_TO_RAD_S = math.pi / 30.0
EXIT_CANNOT_RESUME = 4   # started mid-run (plant step > 0) and the journal cannot rebuild the state
_MODES = {"torque": LoadCommand.MODE_TORQUE, "speed": LoadCommand.MODE_SPEED, "vehicle": LoadCommand.MODE_VEHICLE}


class DriveCycleNode(Node):
    def __init__(self) -> None:
        super().__init__("drive_cycle_node")
        self.declare_parameter("scenario", "ece15")
        self.declare_parameter("vehicle_yaml", "")
        self.declare_parameter("gear_strategy", "")
        self.declare_parameter("mode", "lockstep")
        self.declare_parameter("rate_hz", 100.0)
        self.declare_parameter("exit_on_finish", True)
        self.declare_parameter("journal", "")
        self.declare_parameter("plant_wait_s", 10.0)
        self.declare_parameter("plant_silence_s", 0.5)
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        self.mode = str(gp("mode"))
        if self.mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode: must be 'lockstep' or 'realtime', got {self.mode!r}")
        rate = float(gp("rate_hz"))
        if not (math.isfinite(rate) and rate > 0.0):
            raise ValueError(f"rate_hz: must be > 0, got {rate}")
        self.dt_s = 1.0 / rate
        self.exit_on_finish = bool(gp("exit_on_finish"))
        self.scenario = str(gp("scenario"))
        self.profile = make_scenario(self.scenario, vehicle_yaml=gp("vehicle_yaml") or None,
                                     gear_strategy=gp("gear_strategy") or None, control_dt_s=self.dt_s)
        self.is_cycle = isinstance(self.profile, DriveCycleProfile)
        self.failed = 0   # exit code when the node must stop without finishing (EXIT_CANNOT_RESUME)
        self._owed_vehicle: int | None = None
        jpath = str(gp("journal"))
        if jpath and self.mode != "lockstep":
            raise ValueError("journal: lockstep only (a real-time run has no step sequence to replay)")
        self.journal = InputJournal(jpath, {"scenario": self.scenario, "rate_hz": rate,
                                            "vehicle_yaml": str(gp("vehicle_yaml")),
                                            "gear_strategy": str(gp("gear_strategy"))}) if jpath else None
        qos = LOCKSTEP_QOS    # the state reader gates the lockstep
        wqos = WRITER_QOS     # writers keep 20 s of history for readers that do not gate the lockstep (the recorder)
        # no QoS-event waitables: the executor re-adds each one on every spin (lockstep latency)
        pev = PublisherEventCallbacks(use_default_callbacks=False)
        self.pub_throttle = self.create_publisher(ThrottleCommand, "/plant/throttle_cmd", wqos, event_callbacks=pev)
        self.pub_load = self.create_publisher(LoadCommand, "/plant/load_cmd", wqos, event_callbacks=pev)
        self.pub_vehicle = self.create_publisher(VehicleState, "/vehicle/state", wqos, event_callbacks=pev)
        self.sub_state = self.create_subscription(
            EngineState, "/engine/state", self._on_state, qos,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        self.latest: EngineState | None = None
        self.last_step: int | None = None
        self.last_cmd: InputCommand | None = None
        self.done = False
        # real time: which state or wall-clock tick is answered (raises ValueError naming a bad parameter)
        self.clock = RealtimeClock(self.dt_s, float(gp("plant_wait_s")), float(gp("plant_silence_s")),
                                   time.monotonic())
        if self.mode == "realtime":
            self.timer = self.create_timer(self.dt_s, self._on_timer, autostart=False)   # free-running only
            self.create_timer(0.05, self._on_silence_check)
        self.get_logger().info(f"scenario {self.scenario!r} ({type(self.profile).__name__}, "
                               f"{self.profile.duration_s:g} s), mode {self.mode}, {rate:g} Hz")

    # ------------------------------------------------------------------------------------------
    def _stamp(self, state: EngineState | None):
        """Lockstep: the answered step's simulated time (the plant's stamp); real time: the node's clock."""
        if self.mode == "lockstep" and state is not None:
            return state.header.stamp
        return self.get_clock().now().to_msg()

    def _publish(self, step: int, cmd: InputCommand, stamp) -> None:
        t = ThrottleCommand()
        t.header.stamp = stamp
        t.step = step
        t.throttle_deg = float(cmd.throttle_deg)
        ld = LoadCommand()
        ld.header.stamp = stamp
        ld.step = step
        ld.mode = _MODES[cmd.load_mode]
        ld.load_torque_nm = float(cmd.load_torque_nm)
        ld.speed_rpm = float(cmd.speed_setpoint_rpm)
        ld.extra_inertia_kg_m2 = float(cmd.extra_inertia_kg_m2)
        ld.clutch_closed = bool(cmd.clutch_closed)
        self.pub_throttle.publish(t)
        self.pub_load.publish(ld)

    def _vehicle_msg(self, step: int, time_s: float, cmd: InputCommand | None, finished: bool,
                     stamp) -> VehicleState:
        m = VehicleState()
        m.header.stamp = stamp
        m.step = step
        m.time_s = float(time_s)
        m.cycle_finished = finished
        if self.is_cycle:
            s = self.profile.status()
            m.target_speed_kmh = s.target_speed_kmh
            m.vehicle_speed_kmh = s.vehicle_speed_kmh
            m.distance_m = s.distance_m
            m.gear = s.gear
            m.clutch_closed = s.clutch_closed
            m.brake_force_n = s.brake_force_n
            m.throttle_deg = s.throttle_deg
            m.band_violations = s.band_violations
        elif cmd is not None:
            m.throttle_deg = float(cmd.throttle_deg)
            m.clutch_closed = bool(cmd.clutch_closed)
        return m

    def _answer(self, step: int, time_s: float, state: EngineState | None) -> None:
        outputs = outputs_from_state(state) if state is not None else None
        if outputs is None:
            outputs = PlantOutputs(omega_rad_s=850.0 * RPM_TO_RAD_S, torque_brake_nm=None)
        cmd = self.profile.command(step, time_s, None, outputs)
        self.last_cmd = cmd
        stamp = self._stamp(state)
        self._publish(step, cmd, stamp)
        finished = time_s + 0.5 * self.dt_s >= self.profile.duration_s
        self.pub_vehicle.publish(self._vehicle_msg(step, time_s, cmd, finished, stamp))
        if finished:
            self._finish(step, time_s)

    def _resume(self, k: int) -> bool:
        """First state is step ``k``: start afresh (k = 0) or rebuild the state its predecessor had (k > 0)."""
        if k > 0 and self.journal is None and self.is_cycle:
            self.get_logger().warning(f"first state is plant step {k} and no journal is set: the vehicle, "
                                      f"driver and gear start afresh, not as the plant's vehicle")
        try:
            r = resume(k, self.journal, self.profile)
        except CannotResume as exc:
            return self._cannot_resume(k, str(exc))
        if r.replayed:
            self.last_step, self.last_cmd, self._owed_vehicle = r.last_step, r.last_cmd, r.owed_vehicle
            self.get_logger().info(f"resumed at plant step {k}: replayed {r.replayed} journaled steps "
                                   f"(t = {r.time_s:.2f} s)")
        return True

    def _cannot_resume(self, k: int, why: str) -> bool:
        self.get_logger().error(f"cannot resume at plant step {k}: {why}; exiting (code {EXIT_CANNOT_RESUME}) "
                                f"without answering: the plant waits for its input node, stop the run")
        self.failed, self.done = EXIT_CANNOT_RESUME, True
        return False

    def _on_state(self, msg: EngineState) -> None:
        self.latest = msg
        if self.done:
            return
        if self.mode == "realtime":
            return self._on_state_realtime(msg)
        k = int(msg.step)
        if self.last_step is None and not self._resume(k):
            return
        if self.last_step is not None and k <= self.last_step:
            if k == self.last_step and self.last_cmd is not None:
                self._publish(k, self.last_cmd, self._stamp(msg))   # repeated step: same answer, not advanced
                if self._owed_vehicle == k:
                    self._owed_vehicle = None
                    self.pub_vehicle.publish(self._vehicle_msg(k, float(msg.time_s), self.last_cmd,
                                                               float(msg.time_s) + 0.5 * self.dt_s >=
                                                               self.profile.duration_s, self._stamp(msg)))
            return
        self.last_step = k
        if self.journal is not None:   # before the answer goes out: a published step is always journaled
            self.journal.append(JournalRecord(k, float(msg.time_s), float(msg.engine_speed_rpm),
                                              float(msg.brake_torque_nm), int(msg.flags)))
        self._answer(k, float(msg.time_s), msg)

    def _on_state_realtime(self, msg: EngineState) -> None:
        was_free = self.clock.free_running
        ans = self.clock.on_state(int(msg.step), time.monotonic())
        if was_free:
            self.timer.cancel()            # the plant's steps clock the node from now on
            self.get_logger().info(f"plant state {msg.step} arrived: the plant clocks the node again")
        if ans is None:
            return                         # answered already (a re-sent or late state)
        log = self.get_logger()
        if ans.restarted_after is not None:
            log.warning(f"plant state {ans.step} after {ans.restarted_after}: a restarted plant, answered afresh "
                        f"(the scenario goes on at {ans.time_s:.2f} s)")
        if ans.dropped_unseen:
            log.warning(f"plant state {ans.step} after {ans.previous}: {ans.dropped_unseen} steps not replayed")
        if ans.replay is not None:
            outputs = outputs_from_state(msg)
            for step, t_s in ans.replay.periods(self.dt_s):   # the profile stays on the plant's time
                self.profile.command(step, t_s, None, outputs)
            log.warning(f"plant steps {ans.replay.first_step}..{ans.step - 1} never arrived: the profile "
                        f"advanced over them", throttle_duration_sec=5.0)
        self._answer(ans.step, ans.time_s, msg)

    def _on_silence_check(self) -> None:
        """Real time: the wall clock takes over when no plant appeared within ``plant_wait_s`` or the plant went
        quiet for ``plant_silence_s`` (core/realtime_clock.py decides)."""
        if self.done:
            return
        plant = self.clock.waiting_for_plant and self.sub_state.get_publisher_count() > 0
        fr = self.clock.on_check(time.monotonic(), plant)
        if fr is None:
            return
        log = self.get_logger().info if fr.expected else self.get_logger().warning
        log(f"{fr.why}: publishing from the wall clock at {1.0 / self.dt_s:g} Hz until the plant's states come")
        self.timer.reset()
        self._on_timer()

    def _on_timer(self) -> None:
        if self.done:
            return
        ans = self.clock.on_tick()
        if ans is not None:
            self._answer(ans.step, ans.time_s, self.latest)

    def _finish(self, step: int, time_s: float) -> None:
        self.done = True
        if self.is_cycle:
            s = self.profile.summary()
            self.get_logger().info(
                f"cycle {s['cycle']} finished at {time_s:.2f} s: distance {s['distance_m']:.1f} m "
                f"(trace {s['trace_distance_m']:.1f} m), band violations {s['band_violations']} "
                f"({s['band_violation_time_s']:.2f} s, max error {s['max_speed_error_kmh']:.2f} km/h), "
                f"overrun {s['overrun_time_s']:.1f} s, over-speed events {len(s['overspeed_events_s'])}, "
                f"gear strategy {s['gear_strategy']}")
        else:
            self.get_logger().info(f"scenario {self.scenario} finished at {time_s:.2f} s (step {step})")


def main(args=None) -> int:
    rt = apply_from_env()        # before rclpy starts its threads: they inherit the policy
    rclpy.init(args=args)
    if rt:
        rclpy.logging.get_logger("drive_cycle_node").info(f"scheduling: {rt}")
    node = None
    hot = None
    rc = 0
    try:
        node = DriveCycleNode()
        executor = rclpy.executors.SingleThreadedExecutor()   # one executor: rclpy.spin_once(node) re-adds the
        executor.add_node(node)                               # node on every call (measured: ~0.5 ms a step)
        hot = HotLoop(executor, node, ("/engine/state",))    # lean per-step wait (afr_hil_spin: why)
        while rclpy.ok() and not (node.done and (node.exit_on_finish or node.failed)):
            hot.spin_once(0.05)
        rc = node.failed
        if node.done and not node.failed:
            # let the reliable final messages go out before the participant disappears
            for _ in range(5):
                executor.spin_once(timeout_sec=0.05)
    except ValueError as exc:
        print(f"drive_cycle_node: {exc}", file=sys.stderr)
        rc = 2
    except BaseException as exc:  # noqa: BLE001 - a signal inside a take raises RCLError/RuntimeError: clean
        if not stopped_by_shutdown(exc):
            raise
        rc = 0
    finally:
        if hot is not None:
            hot.destroy()   # release the held handles before the node's entities go
        if node is not None:
            if node.journal is not None:
                node.journal.close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return rc


if __name__ == "__main__":
    sys.exit(main())
