"""engine_plant_node: the 4G64 plant as a ROS 2 node (thin layer: parameters, messages, timing).

Lockstep mode (simulated time): publish /clock and the state of step k, advance one control period when the
throttle, load and injector commands for step k are in; which answers are in, the timeouts and the re-publishing
are decided by the ROS-free ``core.lockstep.LockstepMachine``, this node only feeds it messages and acts.
Real-time mode: a wall-clock loop at publish_rate_hz using the latest commands, with deadline statistics.
Physics lives in engine_plant_node.core.

Faults (docs/FAULTS.md): ``faults`` / ``faults_file`` parameters and the ``~/inject_fault`` service feed a
``core.faults.FaultSchedule``; each step it is advanced to the step's simulated time (starts/ends go to the latched
/plant/fault_events and the log), transforms the sensors published on /engine/sensors and /engine/lambda (the ECU's
view; /engine/state keeps the true values) and gives the actuator-fault kernel inputs: the order of
``afr_bench.lab.harness.run_closed_loop``, so a lockstep run with a fault schedule is bit-identical to it.
"""
from __future__ import annotations

import math
import sys
import time

import rclpy
import rclpy.executors
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks

from afr_hil_common.rt import apply_from_env
from afr_hil_common.lockstep import CONTROL_RATE_HZ, INJECTOR_TIMEOUT_S, REPUBLISH_S, fallback_fuel_kg_s
from afr_hil_common.ros_qos import FAULT_EVENTS_QOS, LOCKSTEP_QOS, STATUS_QOS, WRITER_QOS
from afr_hil_common.sensors import sensors_to_wire
from afr_hil_common.units import g_s_to_kg_s, rpm_to_rad_s
from afr_hil_msgs.msg import (ControllerStatus, EcuSensors, EngineState, FaultEvent, InjectorCommand,
                              InjectorGrant, LambdaSensor, LoadCommand, PlantDiagnostics, ThrottleCommand)
from afr_hil_msgs.srv import InjectFault
from afr_hil_spin import HotLoop, stopped_by_shutdown

from .core import EngineInputs, EngineSim, load_engine_params, packed, sensors_from_outputs
from .core import layout as L
from .core.abnormal import AbnormalStates, describe
from .core.faults import FaultSchedule, describe_fault, fault_from_request, load_fault_items
from afr_hil_common.injector_arbiter import REASON_NAMES, STRAY, InjectorArbiter
from .core.lockstep import Action, LockstepMachine
from .core.loop_stats import LogHistogram, LoopStats
from .core.steady_torque import steady_speed_rpm
from .core.watchdog import InjectorWatchdog
from .core.wire import outputs_to_wire

try:
    from rosgraph_msgs.msg import Clock
except ImportError:  # pragma: no cover - rosgraph_msgs ships with rclpy
    Clock = None

PROGRESS_EVERY_STEPS = 1000    # lockstep: log the simulated time every 10 s at 100 Hz
GRAPH_CACHE_S = 0.2            # reuse the /plant/injector_cmd publisher list this long (a graph query per poll)
PEERS_SETTLE_S = 0.3           # the peer match must hold unchanged this long before step 0 (discovery is per endpoint)
LOAD_MODE_NAMES = {LoadCommand.MODE_TORQUE: "torque", LoadCommand.MODE_SPEED: "speed",
                   LoadCommand.MODE_VEHICLE: "vehicle"}

PARAMS = {
    # name: (default, description)
    "engine_file": ("", "engine YAML; empty = the packaged Mitsubishi 4G64 (config/4g64.yaml)"),
    "mode": ("lockstep", "lockstep (simulated time, /clock, waits for step-k commands) | realtime (wall clock)"),
    "dyno_mode": ("torque", "load mode until the first LoadCommand arrives: torque | speed | vehicle"),
    "physics_dt_s": (0.0, "physics step [s]; 0 = the engine file's dt_s (1 ms)"),
    "publish_rate_hz": (CONTROL_RATE_HZ, "control / publish rate [Hz]; its period must be a whole number of "
                                         "physics steps"),
    "initial_speed_rpm": (850.0, "initial engine speed [rpm]; 0 = the steady speed for initial_throttle_deg and "
                                 "initial_load_nm (settled start at the first operating point)"),
    "initial_throttle_deg": (8.58, "throttle the initial manifold state is settled for [deg]"),
    "initial_load_nm": (0.0, "load torque until the first LoadCommand [N m]"),
    "watchdog_steps": (10, "control steps without an injector command before open-loop stoichiometric fallback "
                           "(and the silent owner loses the injector grant)"),
    "injector_timeout_s": (INJECTOR_TIMEOUT_S, "lockstep: wall time to wait for the injector command of a step [s]"),
    "republish_s": (REPUBLISH_S, "lockstep: re-publish step k if no command arrived for it within this time [s]"),
    "wait_for_peers_s": (15.0, "wait this long for subscribers/publishers to match before starting [s]"),
    "min_state_readers": (1, "lockstep: start only when /engine/state has this many matched readers (the bench "
                             "counts its recorder, catalyst and input node, so no reader misses step 0)"),
    "min_sensors_readers": (1, "lockstep: the same for /engine/sensors (controllers + recorder)"),
    "duration_s": (0.0, "stop after this simulated time [s]; 0 = run until shut down"),
    "spark_at_mbt": (True, "spark at MBT (Eqs 3.36-3.38); false = use spark_advance_deg"),
    "spark_advance_deg": (15.0, "fixed spark advance when spark_at_mbt is false [deg BTDC]"),
    "diagnostics_every_steps": (100, "publish /plant/diagnostics every N steps"),
    "fail_on": ("", "end the run with exit code 3 when one of these abnormal states begins (comma-separated: "
                    "stall, rev_limit, misfire, fuel_cut, watchdog); empty = never"),
    "misfire_sustain_steps": (10, "misfire is an abnormal state when it lasts this many control steps"),
    "faults": ("", "fault schedule: a YAML/JSON list of {kind, start_s, end_s, magnitude} (simulated time [s]; "
                   "core/faults.py, docs/FAULTS.md), e.g. \"[{kind: maf_bias, start_s: 10.0, magnitude: 0.1}]\""),
    "faults_file": ("", "YAML file holding such a list (added to ``faults``)"),
    "settled_realtime_start": (True, "real time: when the first throttle and dyno load commands arrive (torque or "
                                     "speed mode), restart settled at that operating point, as lockstep runs "
                                     "start (an idling engine under a 130 N m step-test load would stall)"),
}

EXIT_FAILED = 3     # the run ended on a fail_on state


class ParameterError(ValueError):
    pass


class EnginePlantNode(Node):
    def __init__(self, **overrides) -> None:
        super().__init__("engine_plant")
        for name, (default, desc) in PARAMS.items():
            try:
                self.declare_parameter(name, overrides.get(name, default), ParameterDescriptor(description=desc, read_only=True))
            except ParameterException as e:      # a wrong type (e.g. 5 for a float): name it, exit 2
                raise ParameterError(f"{name}: {e}") from None
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        for name, (default, _) in PARAMS.items():
            # a NaN start value (spark, initial load, ...) would otherwise reach the first physics step
            if isinstance(default, float) and not math.isfinite(float(g(name))):
                raise ParameterError(f"{name}: must be a finite number, got {g(name)}")
        try:
            self.engine = load_engine_params(g("engine_file") or None)
        except (OSError, ValueError) as e:
            raise ParameterError(f"engine_file: {e}") from None
        self.mode = g("mode")
        if self.mode not in ("lockstep", "realtime"):
            raise ParameterError(f"mode: must be 'lockstep' or 'realtime', got {self.mode!r}")
        if g("dyno_mode") not in ("torque", "speed", "vehicle"):
            raise ParameterError(f"dyno_mode: must be torque | speed | vehicle, got {g('dyno_mode')!r}")
        dt = float(g("physics_dt_s")) or self.engine.dt_s
        rate = float(g("publish_rate_hz"))
        if not (math.isfinite(rate) and 1.0 <= rate <= 1000.0):
            raise ParameterError(f"publish_rate_hz: must be within 1..1000, got {rate}")
        if not (1e-5 <= dt <= 0.01):
            raise ParameterError(f"physics_dt_s: must be within 1e-5..0.01 s, got {dt}")
        self.period_s = 1.0 / rate
        self.n_phys = round(self.period_s / dt)
        if self.n_phys < 1 or abs(self.n_phys * dt - self.period_s) > 1e-9:
            raise ParameterError(f"publish_rate_hz: period {self.period_s} s is not a whole number of "
                                 f"{dt} s physics steps")
        for n in ("watchdog_steps", "diagnostics_every_steps", "min_state_readers", "min_sensors_readers"):
            if int(g(n)) < 1:
                raise ParameterError(f"{n}: must be >= 1, got {g(n)}")
        for n in ("injector_timeout_s", "republish_s", "wait_for_peers_s", "duration_s"):
            if not (math.isfinite(float(g(n))) and float(g(n)) >= 0.0):
                raise ParameterError(f"{n}: must be a finite number >= 0, got {g(n)}")
        speed0 = float(g("initial_speed_rpm"))
        if speed0 == 0.0:
            try:
                speed0 = steady_speed_rpm(packed(self.engine), float(g("initial_throttle_deg")),
                                          float(g("initial_load_nm")))
            except ValueError as e:
                raise ParameterError(str(e)) from None
        try:
            self.sim = EngineSim(self.engine, dt_s=dt, speed_rpm=speed0,
                                 throttle_deg=float(g("initial_throttle_deg")))
        except ValueError as e:
            raise ParameterError(f"initial state: {e}") from None
        self.watchdog = InjectorWatchdog(int(g("watchdog_steps")))
        self.spark = None if g("spark_at_mbt") else float(g("spark_advance_deg"))
        self.duration_s = float(g("duration_s"))
        self.injector_timeout_s = float(g("injector_timeout_s"))
        self.republish_s = float(g("republish_s"))
        self.wait_for_peers_s = float(g("wait_for_peers_s"))
        self.diag_every = int(g("diagnostics_every_steps"))
        self.min_state_readers = int(g("min_state_readers"))
        self.min_sensors_readers = int(g("min_sensors_readers"))
        fail_on = tuple(x.strip() for x in str(g("fail_on")).split(",") if x.strip())
        try:
            self.abnormal = AbnormalStates(self.period_s, int(g("misfire_sustain_steps")), fail_on)
        except ValueError as e:
            raise ParameterError(str(e)) from None
        self.settled_realtime_start = bool(g("settled_realtime_start"))
        try:
            items = load_fault_items(str(g("faults")), str(g("faults_file")))
        except ValueError as e:
            raise ParameterError(str(e)) from None
        self.faults = FaultSchedule(items, sensor_tau_s=self.engine.delays.sensor_tau_s)
        self._fault_k = -1                 # the step the schedule was last advanced for
        self._ecu_view = None              # that step's faulted sensors (a re-published step sends the same)
        self._clear_pending = False        # `afr-bench fault clear`: end every active fault at the next step
        self.physics_dt_s = dt
        self._first_cmd = {"throttle": False, "load": False}

        # latest commands (real time) and per-step commands (lockstep)
        self.throttle_deg = float(g("initial_throttle_deg"))
        self.load = {"mode": g("dyno_mode"), "torque": float(g("initial_load_nm")),
                     "speed_rad_s": self.sim.x[L.S_OMEGA], "inertia": 0.0, "clutch": True}
        self.fuel_new: tuple[float, str] | None = None
        # one owner for the injector (afr_hil_common.injector_arbiter); only the owner (or, without one, a node that
        # may claim it) is waited for; without one the watchdog's fallback fuel applies at once
        self.arbiter = InjectorArbiter(int(g("watchdog_steps")))
        self._strays_seen: dict[str, int] = {}
        self._strays_published = 0
        self._pubs_cache: tuple[float, set[str]] = (-1e9, set())
        self.grant_log: list[str] = []      # grant changes, for the summary
        self.lockstep = LockstepMachine(self.injector_timeout_s, self.republish_s, duration_s=self.duration_s,
                                        controller_present=self._injector_expected,
                                        initial_inputs={"throttle": self.throttle_deg, "load": dict(self.load)})
        self.substituted_flag = False   # the state published next came from a substituted throttle/load
        self.k = 0
        self.rejected = 0
        self.clamped = 0
        self.stats = LoopStats(self.period_s)
        self.answer_s = {w: LogHistogram() for w in ("throttle", "load", "injector")}   # constant memory
        self._warn_t: dict[str, float] = {}

        # No QoS-event handlers: each one is a waitable the executor re-adds on every spin (measured: a third
        # of the lockstep step time went into rebuilding the wait set). Writers keep 20 s of history so a reader
        # that does not gate the lockstep (recorder, catalyst) may stall without loss.
        pub = lambda t, n: self.create_publisher(  # noqa: E731
            t, n, WRITER_QOS, event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        sub = lambda t, n, cb: self.create_subscription(  # noqa: E731
            t, n, cb, LOCKSTEP_QOS, event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        self.pub_state = pub(EngineState, "/engine/state")
        self.pub_sensors = pub(EcuSensors, "/engine/sensors")
        self.pub_lambda = pub(LambdaSensor, "/engine/lambda")
        self.pub_diag = pub(PlantDiagnostics, "/plant/diagnostics")
        self.pub_grant = self.create_publisher(   # latched: a late reader still learns who owns the injector
            InjectorGrant, "/plant/injector_grant", STATUS_QOS,
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        self.pub_clock = pub(Clock, "/clock") if Clock is not None and self.mode == "lockstep" else None
        self.pub_fault = self.create_publisher(
            FaultEvent, "/plant/fault_events", FAULT_EVENTS_QOS,
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        self.srv_fault = self.create_service(InjectFault, "~/inject_fault", self._on_inject_fault)
        self.sub_thr = sub(ThrottleCommand, "/plant/throttle_cmd", self._on_throttle)
        self.sub_load = sub(LoadCommand, "/plant/load_cmd", self._on_load)
        self.sub_inj = sub(InjectorCommand, "/plant/injector_cmd", self._on_injector)
        self.sub_status = self.create_subscription(
            ControllerStatus, "/controller/status", self._on_status, STATUS_QOS,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        self.get_logger().info(
            f"{self.engine.name}: {self.mode}, {rate:g} Hz control, {dt * 1e3:g} ms physics, start at "
            f"{speed0:.0f} rpm / {float(g('initial_throttle_deg')):g} deg, "
            f"({self.n_phys} steps/period), watchdog {self.watchdog.timeout_steps} steps")
        for f in self.faults.faults:
            self.get_logger().info(f"fault scheduled: {describe_fault(f)}")

    # ---------------------------------------------------------------- input callbacks (validation only)
    def _warn(self, key: str, text: str) -> None:
        now = time.monotonic()
        if now - self._warn_t.get(key, -1e9) > 2.0:       # rate-limited: once per 2 s per kind
            self._warn_t[key] = now
            self.get_logger().warning(text)

    def _reject(self, what: str, why: str) -> None:
        self.rejected += 1
        self._warn(what, f"rejected {what}: {why} (rejected so far: {self.rejected})")

    def _reject_input(self, kind: str, step: int, why: str) -> None:
        """A rejected throttle/load command still answers its step in lockstep (the machine applies the last
        valid one): the peer only repeats it on a re-publish, so waiting would stop the run."""
        self._reject(f"{kind} command", why)
        if self.mode == "lockstep":
            self.lockstep.rejected(kind, step)

    def _on_throttle(self, msg: ThrottleCommand) -> None:
        if not math.isfinite(msg.throttle_deg):
            return self._reject_input("throttle", msg.step, f"throttle_deg = {msg.throttle_deg}")
        self.throttle_deg = msg.throttle_deg
        self._first_cmd["throttle"] = True
        self._answered("throttle", msg.step, msg.throttle_deg)

    def _on_load(self, msg: LoadCommand) -> None:
        mode = LOAD_MODE_NAMES.get(msg.mode)
        if mode is None:
            return self._reject_input("load", msg.step, f"unknown mode {msg.mode}")
        for f in ("load_torque_nm", "speed_rpm", "extra_inertia_kg_m2"):
            if not math.isfinite(getattr(msg, f)):
                return self._reject_input("load", msg.step, f"{f} = {getattr(msg, f)}")
        load = {"mode": mode, "torque": msg.load_torque_nm, "speed_rad_s": rpm_to_rad_s(msg.speed_rpm),
                "inertia": msg.extra_inertia_kg_m2, "clutch": bool(msg.clutch_closed)}
        self.load = load
        self._first_cmd["load"] = True
        self._answered("load", msg.step, load)

    def _on_injector(self, msg: InjectorCommand) -> None:
        if not math.isfinite(msg.fuel_mass_flow_g_s):
            return self._reject("injector command", f"fuel_mass_flow_g_s = {msg.fuel_mass_flow_g_s}")
        cmd = (g_s_to_kg_s(msg.fuel_mass_flow_g_s), msg.controller_name or "?")
        self._apply_injector(self.arbiter.command(msg.source_node, int(msg.step), cmd, bool(msg.release)))

    def _on_status(self, msg: ControllerStatus) -> None:
        self._apply_injector(self.arbiter.status(msg.node_name, bool(msg.active), int(msg.last_step)))

    def _apply_injector(self, commands: list) -> None:
        """The commands the arbiter lets through (only the owner's), then its news: grant changes, strays."""
        for step, cmd in commands:
            self.fuel_new = cmd
            self._answered("injector", step, cmd)
        self._report_arbiter()

    def _report_arbiter(self) -> None:
        a = self.arbiter
        for ch in a.pop_changes():
            self._publish_grant(ch.owner, ch.since_step, ch.previous_owner, ch.reason)
            if ch.reason != STRAY:
                text = (f"injector grant: {ch.owner or 'nobody'} from step {ch.since_step} "
                        f"({REASON_NAMES[ch.reason]}; before: {ch.previous_owner or 'nobody'})")
                self.grant_log.append(text)
                self.get_logger().info(text)
        if a.stray_total != sum(self._strays_seen.values()):
            for src, n in a.strays.items():
                if n != self._strays_seen.get(src, 0):
                    self._warn(f"stray {src}", f"ignored {n} injector command(s) from {src or '(no source_node)'}: "
                                               f"the injector is granted to {a.owner or 'nobody'}")
            self._strays_seen = dict(a.strays)

    def _publish_grant(self, owner, since_step: int, previous, reason: int) -> None:
        g = InjectorGrant()
        self._stamp(g)
        g.owner, g.since_step, g.previous_owner = owner or "", max(int(since_step), 0), previous or ""
        g.reason = int(reason)
        strays = sorted(self.arbiter.strays.items())
        g.stray_commands = self._strays_published = self.arbiter.stray_total
        g.stray_sources, g.stray_counts = [s for s, _ in strays], [n for _, n in strays]
        self.pub_grant.publish(g)

    def _injector_publishers(self, fresh: bool) -> set[str]:
        t, pubs = self._pubs_cache
        now = time.monotonic()
        if fresh or now - t > GRAPH_CACHE_S:
            pubs = {(i.node_namespace.rstrip("/") + "/" + i.node_name)
                    for i in self.get_publishers_info_by_topic("/plant/injector_cmd")}
            self._pubs_cache = (now, pubs)
        return pubs

    def _injector_expected(self) -> bool:
        """The lockstep question: is an injector command for step k coming? Only from the owner or, without
        one, a node that may claim (standby controllers do not count). A 'no' is checked on a fresh graph view:
        it advances the step without a command."""
        pubs = self._injector_publishers(False)
        owner = self.arbiter.owner
        fresh = owner is not None and owner not in pubs   # 'gone' is decided on a fresh view only
        if fresh:
            pubs = self._injector_publishers(True)
        expected = self.arbiter.expects_command(self.k, pubs)
        if not expected and not fresh:
            expected = self.arbiter.expects_command(self.k, self._injector_publishers(True))
        self._report_arbiter()
        return expected

    def _answered(self, what: str, step: int, payload) -> None:
        if self.mode != "lockstep":     # real time applies the latest command, whatever its step
            return
        latency_s = self.lockstep.answer(what, step, payload)
        if latency_s is not None:
            self.answer_s[what].add(latency_s)

    # ---------------------------------------------------------------- stepping
    def _advance(self, throttle_deg: float, load: dict, fuel: tuple[float, str] | None) -> None:
        fb = fallback_fuel_kg_s(float(self.sim.outputs[L.O_MDOT_TH]), self.engine.fuel.afr_stoich)
        fuel_kg_s, source = self.watchdog.update(None if fuel is None else fuel[0],
                                                 "" if fuel is None else fuel[1], fb, hold=self.arbiter.holds)
        inp = EngineInputs(throttle_deg=throttle_deg, fuel_inj_kg_s=fuel_kg_s, load_mode=load["mode"],
                           load_torque_nm=load["torque"], speed_setpoint_rad_s=load["speed_rad_s"],
                           extra_inertia_kg_m2=load["inertia"], clutch_closed=load["clutch"],
                           spark_advance_deg=self.spark)
        clog, leak_m2 = self.faults.actuators()
        o = self.sim.advance_inputs(inp, self.n_phys, injector_clog=clog, air_leak_m2=leak_m2)
        if int(o[L.O_FLAGS]) & L.FLAG_INPUT_CLAMPED:
            self.clamped += 1
            self._warn("clamp", f"step {self.k}: input out of range, clamped (clamped so far: {self.clamped})")
        self.source = source
        self.arbiter.advanced(self.k)
        self._report_arbiter()
        self.k += 1

    def _stamp(self, msg) -> None:
        if self.mode == "lockstep":
            t = float(self.sim.outputs[L.O_TIME])
            msg.header.stamp.sec = int(t)
            msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9)) % 1_000_000_000
        else:
            msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = "engine"

    def _publish_state(self) -> None:
        """Publish step k: the messages the peers answer first (sensors, state), then lambda and /clock."""
        o = self.sim.outputs
        flags = (int(o[L.O_FLAGS]) | (L.FLAG_WATCHDOG if self.watchdog.active else 0)
                 | (L.FLAG_INPUT_CLAMPED if self.substituted_flag else 0))
        s = EcuSensors()
        self._stamp(s)
        s.step, s.dt_s = self.k, self.period_s
        for key, val in sensors_to_wire(self._sensors_with_faults(o)).items():
            setattr(s, key, val)
        self.pub_sensors.publish(s)
        st = EngineState()
        st.header = s.header
        st.step = self.k
        for key, val in outputs_to_wire(o, self.engine.fuel.afr_stoich).items():
            setattr(st, key, val)
        st.flags = flags
        st.fuel_source = getattr(self, "source", "initial")
        self.pub_state.publish(st)
        self._last_state_msg = st
        self._watch_states(flags, float(o[L.O_TIME]))
        lam = LambdaSensor()
        lam.header = s.header
        lam.step, lam.lambda_value = self.k, s.lambda_sensor
        lam.afr = s.lambda_sensor * self.engine.fuel.afr_stoich
        lam.saturated = bool(int(o[L.O_FLAGS]) & L.FLAG_SENSOR_SATURATED)
        self.pub_lambda.publish(lam)
        if self.pub_clock is not None:
            c = Clock()
            c.clock = s.header.stamp
            self.pub_clock.publish(c)
        if self.k % self.diag_every == 0:
            self._publish_diagnostics()
        if self.mode == "lockstep":
            self.lockstep.published(float(self.sim.x[L.S_TIME]))

    def _sensors_with_faults(self, o):
        """The ECU's view of step k: the schedule advanced to the step's time (once per step: a re-published
        step sends the same values and the slow-sensor lag does not run twice), its events published."""
        if self._fault_k != self.k:
            self._fault_k = self.k
            t = float(o[L.O_TIME])
            events = self.faults.clear(t) if self._clear_pending else self.faults.update(t)
            self._clear_pending = False
            for ev in events:
                self._publish_fault_event(ev)
            self._ecu_view = self.faults.apply_sensors(sensors_from_outputs(o, self.engine), self.period_s)
            if events and self.k % self.diag_every != 0:
                self._publish_diagnostics()
        return self._ecu_view

    def _publish_fault_event(self, ev) -> None:
        m = FaultEvent()
        self._stamp(m)
        m.step, m.time_s, m.kind, m.edge = self.k, float(ev.time_s), ev.kind, ev.edge
        m.magnitude = math.nan if ev.magnitude is None else float(ev.magnitude)
        self.pub_fault.publish(m)
        mag = "" if ev.magnitude is None else f" (magnitude {ev.magnitude:g})"
        verb = "begins" if ev.edge == "start" else "ends"
        self.get_logger().warning(f"step {self.k}: injected fault {ev.kind}{mag} {verb} at t = {ev.time_s:.3f} s")

    def _next_fault_time_s(self) -> float:
        """Earliest start of a fault added now [s]: the time of the step the schedule sees next (when it has seen
        this one, half a period after it: the simulated clock is a float sum of physics steps)."""
        t = float(self.sim.outputs[L.O_TIME])
        return t + 0.5 * self.period_s if self._fault_k == self.k else t

    def _on_inject_fault(self, req, resp):
        """~/inject_fault: schedule a fault (or "clear"); a bad request is refused with the reason, unchanged run."""
        resp.accepted, resp.message = self._inject(req)
        t = self._next_fault_time_s()
        resp.active = [f.kind for f in self.faults.faults if f.end_s > t and not (self._clear_pending and f.start_s
                                                                                  <= t)]
        if resp.accepted:   # one call site per severity: rclpy's logger insists
            self.get_logger().info(f"inject_fault {req.kind!r}: accepted: {resp.message}")
        else:
            self.get_logger().warning(f"inject_fault {req.kind!r}: refused: {resp.message}")
        return resp

    def _inject(self, req) -> tuple[bool, str]:
        if req.kind == "clear":
            self._clear_pending = True
            return True, (f"every active fault ends at the next step (the plant is at t = "
                          f"{float(self.sim.outputs[L.O_TIME]):.3f} s)")
        try:
            f = fault_from_request(req.kind, req.start_s, req.duration_s,
                                   float(req.magnitude) if req.has_magnitude else None, self._next_fault_time_s())
        except ValueError as e:
            return False, str(e)
        self.faults.add(f)
        return True, f"scheduled: {describe_fault(f)}"

    def _watch_states(self, flags: int, time_s: float) -> None:
        """Log abnormal-state episodes as they begin and end; publish diagnostics at once; note a fail_on."""
        events = self.abnormal.update(flags, time_s)
        for ev in events:
            text = f"step {self.k}: {describe(ev)}"
            if ev.state == "fuel_cut":     # an ECU's normal overrun behaviour: said, not warned
                self.get_logger().info(text)
            else:
                self.get_logger().warning(text)
        if events and self.k % self.diag_every != 0:
            self._publish_diagnostics()
        if self.abnormal.failed is not None and not getattr(self, "_fail_logged", False):
            self._fail_logged = True
            self.get_logger().error(f"run failed: {describe(self.abnormal.failed)} (fail_on: "
                                    f"{', '.join(self.abnormal.fail_on)}); stopping")

    @property
    def failed(self) -> bool:
        return self.abnormal.failed is not None

    def _publish_diagnostics(self) -> None:
        d = PlantDiagnostics()
        self._stamp(d)
        d.step, d.mode = self.k, self.mode
        d.rejected_inputs, d.clamped_inputs = self.rejected, self.clamped
        d.watchdog_activations = self.watchdog.activations
        d.stray_injector_commands = self.arbiter.stray_total
        d.injector_owner = self.arbiter.owner or ""
        for state, (n, total_s) in self.abnormal.totals(float(self.sim.x[L.S_TIME])).items():
            setattr(d, f"{state}_episodes", n)
            setattr(d, f"{state}_s", float(total_s))
        d.abnormal_active = ",".join(self.abnormal.active())
        d.faults_active = ",".join(f.kind for f in self.faults.active())
        d.fault_events = len(self.faults.events)
        sm = self.stats.summary()
        d.missed_deadlines = sm["missed_deadlines"]
        d.loop_time_p50_ms, d.loop_time_p99_ms = sm["compute_p50_ms"], sm["compute_p99_ms"]
        d.loop_time_max_ms, d.period_jitter_p99_ms = sm["compute_max_ms"], sm["lateness_p99_ms"]
        self.pub_diag.publish(d)
        if self.arbiter.stray_total != self._strays_published:   # the grant topic's stray counts, rate-limited
            a = self.arbiter
            self._publish_grant(a.owner, a.since_step, a.previous_owner, STRAY)

    def _finished(self) -> bool:
        return self.duration_s > 0.0 and self.sim.x[L.S_TIME] >= self.duration_s - 1e-9

    # ---------------------------------------------------------------- loops
    def _count_pub(self, topic: str) -> int:
        return self.count_publishers(topic)

    def wait_for_peers(self, executor) -> None:
        """Block until the state/sensor readers and command writers are matched (or the timeout), and the match
        has held unchanged for ``PEERS_SETTLE_S``: DDS discovers a node's endpoints one by one, so a stray
        injector writer can show before a controller's status writer (seen in CI: the stray claimed 3 steps)."""
        t0 = time.monotonic()
        settled_since, last = None, None
        while rclpy.ok():
            counts = (self.pub_state.get_subscription_count(), self._count_pub("/plant/throttle_cmd"),
                      self.pub_sensors.get_subscription_count(), self._count_pub("/plant/injector_cmd"),
                      self._count_pub("/controller/status"), len(self.arbiter.active))
            have_inputs = counts[0] >= self.min_state_readers and counts[1] > 0
            # ... and the latched status of every controller node is in: no unannounced publisher claims the
            # injector because a controller's 'active' had not arrived yet (afr_hil_common.injector_arbiter)
            have_ctrl = counts[2] >= self.min_sensors_readers and counts[3] > 0 and counts[5] >= counts[4]
            now = time.monotonic()
            if have_inputs and have_ctrl:
                if counts != last:
                    settled_since = now
                elif now - settled_since >= PEERS_SETTLE_S:
                    return
            else:
                settled_since = None
            last = counts
            if now - t0 > self.wait_for_peers_s:
                self.get_logger().warning(
                    f"starting without {'an input node' if not have_inputs else ''}"
                    f"{' and ' if not (have_inputs or have_ctrl) else ''}"
                    f"{'an injector controller' if not have_ctrl else ''}"
                    f"{'a settled graph' if have_inputs and have_ctrl else ''} after {self.wait_for_peers_s:g} s")
                return
            executor.spin_once(timeout_sec=0.05)

    def _hot_loop(self, executor) -> HotLoop:
        """The per-step inputs through a lean wait set; the rest (parameters, services) through the executor.

        rclpy's executor rebuilds its wait set for every message (afr_hil_spin: ~0.45 ms a lockstep hop here)."""
        self._hot = HotLoop(executor, self, ("/plant/throttle_cmd", "/plant/load_cmd", "/plant/injector_cmd",
                                             "/controller/status"))   # a release by status hands over a step
        return self._hot

    def run_lockstep(self, executor) -> None:
        """Publish step 0, then act on the lockstep machine's decisions until the duration or shutdown."""
        self.wait_for_peers(executor)
        hot = self._hot_loop(executor)
        self.t_run = time.monotonic()
        self._publish_state()
        machine = self.lockstep
        while rclpy.ok() and not machine.done and not self.failed:
            hot.spin_once(0.02)   # bounded wait: the machine's timeouts are still checked
            d = machine.poll()
            if d.action is Action.REPUBLISH:
                self._warn("wait", f"step {d.step}: still waiting for the throttle/load commands; re-publishing")
                self._publish_state()
            if d.action is not Action.ADVANCE:
                continue
            if d.held:
                self._warn("held", f"step {d.step}: no injector command within {d.timeout_s:g} s: the injector "
                                   f"watchdog holds the last command (then falls back); the run is no longer "
                                   f"deterministic (injector_timeout_s)")
            for kind in d.substituted:
                self._warn(f"substituted {kind}", f"step {d.step}: rejected {kind} command replaced by the last "
                           f"valid one (substituted {kind} steps so far: {machine.substituted[kind]})")
            t0 = time.monotonic()
            self._advance(d.throttle, d.load, d.injector)
            self.substituted_flag = bool(d.substituted)
            self._publish_state()
            self.stats.record(t0, t0, time.monotonic())
            if self.k % PROGRESS_EVERY_STEPS == 0:   # a line a run's supervisor can follow (afr-bench experiments)
                self.get_logger().info(f"lockstep progress: t = {self.sim.x[L.S_TIME]:.1f} s simulated")

    def _settle_at_first_commands(self, executor, timeout_s: float = 2.0) -> None:
        """Real time: wait (bounded) for the first throttle and dyno load commands and restart settled at that
        operating point, as a lockstep run starts (experiments: initial_speed_rpm 0 = steady speed)."""
        t0 = last = time.monotonic()
        while rclpy.ok() and not all(self._first_cmd.values()) and time.monotonic() - t0 < timeout_s:
            executor.spin_once(timeout_sec=0.02)
            if time.monotonic() - last > 0.25:   # the input node answers states: one it missed is sent again
                self.pub_state.publish(self._last_state_msg)
                last = time.monotonic()
        if not all(self._first_cmd.values()) or self.load["mode"] not in ("torque", "speed"):
            return
        thr, ld = float(self.throttle_deg), self.load
        try:
            rpm = (ld["speed_rad_s"] * 30.0 / math.pi if ld["mode"] == "speed"
                   else steady_speed_rpm(packed(self.engine), thr, float(ld["torque"])))
            self.sim = EngineSim(self.engine, dt_s=self.physics_dt_s, speed_rpm=rpm, throttle_deg=thr)
        except ValueError as e:
            self.get_logger().warning(f"settled start at the first command ({thr:g} deg, {ld['mode']}) not "
                                      f"possible: {e}; starting from the parameters' state")
            return
        self.get_logger().info(f"real time: settled start at the first operating point: {thr:g} deg, "
                               f"{ld['mode']} {ld['torque'] if ld['mode'] == 'torque' else ''} -> {rpm:.0f} rpm")

    def run_realtime(self, executor) -> None:
        self.wait_for_peers(executor)
        hot = self._hot_loop(executor)
        self._publish_state()
        if self.settled_realtime_start:   # the next state published (step 1) comes from the settled point
            self._settle_at_first_commands(executor)
        self.t_run = time.monotonic()
        next_t = time.monotonic() + self.period_s
        while rclpy.ok() and not self._finished() and not self.failed:
            rem = next_t - time.monotonic()
            if rem > 0.0:
                hot.spin_once(min(rem, 0.005))
                continue
            t0 = time.monotonic()
            fuel, self.fuel_new = self.fuel_new, None
            self._advance(self.throttle_deg, self.load, fuel)
            self._publish_state()
            t1 = time.monotonic()
            self.stats.record(next_t, t0, t1)
            next_t += self.period_s
            if t1 > next_t + self.period_s:          # far behind: re-anchor instead of bursting to catch up
                next_t = t1 + self.period_s

    def flush_writers(self, timeout_s: float) -> bool:
        """Wait until every reliable reader acknowledged every sample of this node's writers (bounded).

        A reader that lags (the recorder under load) would otherwise lose the history still held by the writer
        when this process exits. Returns False if ``timeout_s`` [s] passed first."""
        from rclpy.duration import Duration

        end = time.monotonic() + timeout_s
        ok = True
        for p in (self.pub_sensors, self.pub_state, self.pub_lambda, self.pub_diag, self.pub_grant, self.pub_clock,
                  self.pub_fault):
            if p is not None:
                ok &= p.wait_for_all_acked(Duration(seconds=max(0.0, end - time.monotonic())))
        if not ok:
            self.get_logger().warn(f"a reader did not acknowledge the last samples within {timeout_s:g} s")
        return ok

    def log_summary(self) -> None:
        sm = self.stats.summary()
        wall = time.monotonic() - getattr(self, "t_run", time.monotonic())
        sim_t = float(self.sim.x[L.S_TIME])
        ratio = sim_t / wall if wall > 0 else 0.0
        self.get_logger().info(
            f"finished at step {self.k} (t = {sim_t:.2f} s simulated in {wall:.2f} s wall = {ratio:.2f}x real "
            f"time): rejected {self.rejected}, clamped "
            f"{self.clamped}, watchdog activations {self.watchdog.activations}, held injector steps "
            f"{self.watchdog.held}, missed deadlines "
            f"{sm['missed_deadlines']}, step compute p50 {sm['compute_p50_ms']:.3f} ms p99 "
            f"{sm['compute_p99_ms']:.3f} ms, lateness p99 {sm['lateness_p99_ms']:.3f} ms")
        if self.mode == "lockstep":
            lat = ", ".join(f"{w} {h.percentile(50) * 1e3:.2f}/{h.percentile(99) * 1e3:.2f}"
                            for w, h in self.answer_s.items() if h.n)
            self.get_logger().info(f"answer latency after publishing a step, p50/p99 [ms]: {lat or 'none'}")
            # no PlantDiagnostics field for these (rejected_inputs counts the messages): the summary says it
            m = self.lockstep
            sub = "; ".join(f"{kind} {n} (at steps {', '.join(map(str, m.substituted_steps[kind]))}"
                            f"{', ...' if n > len(m.substituted_steps[kind]) else ''})"
                            for kind, n in m.substituted.items() if n)
            self.get_logger().info(f"substituted steps (rejected command, last valid one applied): {sub or 'none'}")
        self.get_logger().info(f"abnormal states (episodes, total time): {self.abnormal.summary(sim_t)}")
        evs = self.faults.events
        self.get_logger().info(f"injected faults: {len(evs)} event(s)" + "".join(
            f"; {e.kind} {e.edge} at {e.time_s:.3f} s" for e in evs[:20]) + ("; ..." if len(evs) > 20 else ""))
        a = self.arbiter
        strays = ", ".join(f"{s or '(no source_node)'} {n}" for s, n in sorted(a.strays.items())) or "none"
        self.get_logger().info(f"injector grant: owner {a.owner or 'nobody'}, {len(self.grant_log)} change(s); "
                               f"stray injector commands ignored: {strays}")
        if rclpy.ok():
            self._publish_diagnostics()


def main(argv: list[str] | None = None) -> int:
    rt = apply_from_env()        # before rclpy starts its threads: they inherit the policy
    rclpy.init(args=sys.argv if argv is None else argv)
    if rt:
        rclpy.logging.get_logger("engine_plant").info(f"scheduling: {rt}")
    node = None
    summarised = False   # a signal during flush_writers must not log the summary a second time
    try:
        try:
            node = EnginePlantNode()
        except ParameterError as e:
            rclpy.logging.get_logger("engine_plant").error(f"invalid parameter: {e}")
            return 2
        executor = rclpy.executors.SingleThreadedExecutor()
        executor.add_node(node)
        (node.run_lockstep if node.mode == "lockstep" else node.run_realtime)(executor)
        node.log_summary()
        summarised = True
        node.flush_writers(10.0)   # every reader (recorder, catalyst) has the last steps before the participant goes
        return EXIT_FAILED if node.failed else 0
    except BaseException as exc:  # noqa: BLE001 - a signal inside a take/wait raises RCLError or RuntimeError
        if not stopped_by_shutdown(exc):   # only a real error while the context is alive is a crash
            raise
        if node is not None and not summarised:
            try:
                node.log_summary()
            except Exception:  # noqa: BLE001 - the context may already be gone; the summary is best effort
                pass
        return EXIT_FAILED if node is not None and node.failed else 0   # a stop does not hide a failed run
    finally:
        if node is not None:
            if getattr(node, "_hot", None) is not None:
                node._hot.destroy()   # release the held handles before the node's entities go
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
