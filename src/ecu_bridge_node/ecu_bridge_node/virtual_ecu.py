"""A virtual ECU: any controller kind of afr_controller_node.core running as a CAN-only process (issue 14 item 3)
-- no rclpy, only python-can, cantools and the bench DBC, so the bridge's HIL direction (``ecu_on_can``) can be
tested with an ECU that knows nothing of ROS.

Per accepted ENG_SYNC (the end of a 10 ms sample) it steps the controller on the sample's sensors and answers with
ECU_INJ (the sample's sync counter echoed), and sends ECU_STATUS every 100 ms. Sensor frames are supervised like
the bridge's (core/samples.SensorAssembler): a timed-out air frame holds its last good values, a timed-out or
faulty lambda reaches the controller as NaN (its lambda-fault path). It stops after ``--duration-s`` of wall time
or on SIGINT/SIGTERM and prints a JSON summary line (``--summary`` also writes it to a file).

    python -m ecu_bridge_node.virtual_ecu --interface serial --channel /tmp/can/port1 --controller pid
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time

from afr_controller_node.core import KINDS, make_controller
from afr_hil_common.sensors import Sensors, sensors_from_wire
from afr_hil_common.units import kg_s_to_g_s

from .can_io import CanPort
from .core.argv import own_args
from afr_hil_common.rt import apply_from_env
from .core.codec import Decoded, FrameDecoder
from .core.database import ENGINE_FRAMES, load_database
from .core.samples import EngineSample, InjectorFrameSender, InjectorSample, SensorAssembler

STATUS_PERIOD_S = 0.1


def sensors_of(s: EngineSample, t_s: float) -> Sensors:
    """The controller's view of a CAN sample (the wire units the DBC carries, as /engine/sensors does)."""
    return sensors_from_wire({"engine_speed_rpm": s.speed_rpm, "manifold_pressure_kpa": s.map_kpa,
                              "manifold_temperature_k": s.iat_k, "mass_air_flow_g_s": s.maf_g_s,
                              "throttle_deg": s.throttle_deg, "lambda_sensor": s.lambda_value}, t_s)


class VirtualEcu:
    def __init__(self, controller, port: CanPort, kind: str, dt_s: float = 0.01, timeout_cycles: float = 3.0,
                 max_delta_counter: int = 1) -> None:
        db = load_database()
        self.ctrl, self.port, self.kind, self.dt_s = controller, port, kind, dt_s
        self.decoder = FrameDecoder(ENGINE_FRAMES, db, max_delta_counter)
        self.assembler = SensorAssembler(db, timeout_cycles)
        self.sender = InjectorFrameSender(db)
        self.steps = 0
        self.lambda_invalid = 0
        self.held = 0
        self.compute_us: list[float] = []
        self._next_status = 0.0
        self.running = True

    def poll(self) -> None:
        """One receive (bounded wait) and, when it closes a sample, one controller step and its answer."""
        now = time.monotonic()
        if now >= self._next_status:
            self._next_status = now + STATUS_PERIOD_S
            to = not all(self.assembler.sup.valid(n, now) for n in ("ENG_SYNC", "ENG_AIR", "ENG_LAMBDA"))
            diag = getattr(self.ctrl, "diagnosis", None)
            degraded = bool(diag is not None and diag.lambda_degraded)
            self.port.send(self.sender.status(self.kind, True, lambda_fault=degraded, sensor_timeout=to))
        msg = self.port.recv(0.005)
        if msg is None:
            return
        d = self.decoder.decode_message(msg)
        if not isinstance(d, Decoded):
            return
        s = self.assembler.on_frame(d, time.monotonic())
        if s is None:
            return
        t0 = time.perf_counter()
        if not math.isfinite(s.lambda_value):
            self.lambda_invalid += 1
        if not all(s.valid.values()):
            self.held += 1
        fuel_kg_s = self.ctrl.step(sensors_of(s, s.step * self.dt_s), self.dt_s)
        f = self.sender.injector(InjectorSample(step=s.step, fuel_g_s=kg_s_to_g_s(fuel_kg_s)))
        if f is not None:
            self.port.send(f)
        self.steps += 1
        if len(self.compute_us) < 1_000_000:
            self.compute_us.append((time.perf_counter() - t0) * 1e6)

    def summary(self) -> dict:
        us = sorted(self.compute_us)
        return {"controller": self.kind, "steps": self.steps, "accepted": dict(self.decoder.accepted),
                "rejected": dict(self.decoder.rejected), "timeouts": dict(self.assembler.sup.timeouts),
                "samples_lambda_invalid": self.lambda_invalid, "samples_with_held_signals": self.held,
                "reconnects": self.port.reconnects, "frames_sent": self.port.sent,
                "step_us_p50": us[len(us) // 2] if us else None, "step_us_p99": us[int(0.99 * len(us))] if us else None,
                "codes": [f"{e.edge} {e.code} at {e.time_s:.2f} s" for e in getattr(
                    getattr(self.ctrl, "diagnosis", None), "events", [])],
                "rclpy_loaded": "rclpy" in sys.modules}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="virtual_ecu", description=__doc__.split("\n\n")[0])
    ap.add_argument("--interface", default="socketcan")
    ap.add_argument("--channel", default="can0")
    ap.add_argument("--bitrate", type=int, default=500000)
    ap.add_argument("--controller", default="pid", choices=KINDS)
    ap.add_argument("--config", default=None, help="controllers YAML (default: the shipped one)")
    ap.add_argument("--desired-afr", type=float, default=0.0, help="0 = the config's")
    ap.add_argument("--can-log", default="", help=".blf or .asc: log every frame (python-can)")
    ap.add_argument("--duration-s", type=float, default=0.0, help="stop after this wall time (0 = until a signal)")
    ap.add_argument("--timeout-cycles", type=float, default=3.0)
    ap.add_argument("--summary", default="", help="also write the JSON summary to this file")
    a = ap.parse_args(own_args(argv))
    rt = apply_from_env()
    if rt:
        print(f"virtual_ecu: scheduling: {rt}", flush=True)
    overrides = {"feedforward": {"desired_afr": a.desired_afr}} if a.desired_afr else {}
    try:
        ctrl = make_controller(a.controller, a.config, overrides)
    except (ValueError, OSError) as exc:
        print(f"virtual_ecu: {exc}", file=sys.stderr)
        return 2
    port = CanPort(a.interface, a.channel, a.bitrate, a.can_log)
    ecu = VirtualEcu(ctrl, port, a.controller, timeout_cycles=a.timeout_cycles)

    def stop(*_a):
        ecu.running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print(f"virtual_ecu: {a.controller} on {a.interface}:{a.channel} ready", flush=True)
    t_end = time.monotonic() + a.duration_s if a.duration_s > 0 else math.inf
    try:
        while ecu.running and time.monotonic() < t_end:
            ecu.poll()
    finally:
        port.close()
        line = json.dumps(ecu.summary())
        print("virtual_ecu summary " + line, flush=True)
        if a.summary:
            with open(a.summary, "w") as fh:
                fh.write(line + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
