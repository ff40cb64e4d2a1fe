"""A python-can bus with reconnect and traffic logging: what both the ROS bridge and the CAN-only virtual ECU use.

``interface``/``channel`` are python-can's: ``socketcan``/``can0`` (or ``vcan0``) on Linux with a real adapter,
``pcan``, ``kvaser``, ``vector``, ``slcan`` ... (python-can's docs), or ``serial`` with the path of a
``can_link`` port on a machine without SocketCAN. A send or receive error (bus off, adapter unplugged, link
process gone) closes the bus; it is reopened with back-off (core/backoff.py) while the caller goes on.
``log_path`` ending in .blf or .asc logs every frame sent and received with python-can's loggers."""
from __future__ import annotations

import struct
import threading
import time

import can
import serial   # pyserial: python-can's serial interface (can_link ports); imported here so a missing one fails early

from .core.backoff import Backoff
from .core.codec import Frame

SERIAL_READ_TIMEOUT_S = 0.005   # the serial interface ignores recv's timeout; its own read timeout bounds a recv


def open_bus(interface: str, channel: str, bitrate: int = 500_000) -> can.BusABC:
    if interface == "serial":
        bus = can.Bus(interface="serial", channel=channel, baudrate=115200, timeout=SERIAL_READ_TIMEOUT_S)
        if isinstance(getattr(bus, "_ser", None), serial.Serial):
            bus._ser.reset_input_buffer()   # frames queued in the link while nobody listened are stale
        return bus
    if interface == "virtual":
        return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    return can.Bus(interface=interface, channel=channel, bitrate=bitrate)


class CanPort:
    """Thread-safe send from any thread; ``recv`` from one receive thread."""

    def __init__(self, interface: str, channel: str, bitrate: int = 500_000, log_path: str = "",
                 backoff: Backoff | None = None) -> None:
        self.interface, self.channel, self.bitrate = interface, channel, int(bitrate)
        self.backoff = backoff or Backoff()
        self.bus: can.BusABC | None = None
        self.reconnects = 0
        self.errors = 0
        self.last_error = ""
        self.sent = 0
        self.received = 0
        self.malformed = 0        # undecodable bytes on the link (serial framing errors), not frames
        self._tx_lock = threading.Lock()
        self._log_lock = threading.Lock()
        self.logger = can.Logger(log_path) if log_path else None
        self._connect()

    @property
    def up(self) -> bool:
        return self.bus is not None

    def _connect(self) -> None:
        now = time.monotonic()
        if not self.backoff.due(now):
            return
        try:
            self.bus = open_bus(self.interface, self.channel, self.bitrate)
        except Exception as exc:   # python-can raises CanError subclasses, pyserial SerialException, OSError
            self._down(f"open {self.interface}:{self.channel}: {exc}")
            return
        self.backoff.succeeded()

    def _down(self, why: str) -> None:
        self.errors += 1
        self.last_error = why
        bus, self.bus = self.bus, None
        if bus is not None:
            self.reconnects += 1
            try:
                bus.shutdown()
            except Exception:
                pass
        self.backoff.failed(time.monotonic())

    def _log(self, msg: can.Message, rx: bool) -> None:
        if self.logger is None:
            return
        rec = can.Message(timestamp=time.time(), arbitration_id=msg.arbitration_id, is_extended_id=False,
                          data=msg.data, dlc=msg.dlc, is_rx=rx, channel=0)
        with self._log_lock:
            self.logger(rec)

    def send(self, frame: Frame) -> bool:
        """Send one frame; False when the bus is down (the frame is dropped: a real bus does not queue either)."""
        msg = can.Message(timestamp=0.0, arbitration_id=frame.frame_id, is_extended_id=False, data=frame.data)
        with self._tx_lock:
            if self.bus is None:
                self._connect()
                if self.bus is None:
                    return False
            try:
                self.bus.send(msg)
            except Exception as exc:
                self._down(f"send: {exc}")
                return False
        self.sent += 1
        self._log(msg, rx=False)
        return True

    def recv(self, timeout_s: float = 0.005) -> can.Message | None:
        bus = self.bus
        if bus is None:
            with self._tx_lock:
                self._connect()
            if self.bus is None:
                time.sleep(min(timeout_s, 0.01))
            return None
        try:
            msg = bus.recv(timeout_s)
        except (ValueError, struct.error, TypeError) as exc:
            # serial framing on a working link: DLC > 8, or a frame cut short (struct: fewer than 4 bytes of ID
            # or stamp; TypeError: no DLC or end byte) -- python-can re-synchronises on the next 0xAA
            self.malformed += 1
            self.last_error = f"recv: {exc}"
            return None
        except can.CanOperationError as exc:
            if "delimiter" in str(exc):    # serial framing: a frame without its end byte -- not a link failure
                self.malformed += 1
                self.last_error = f"recv: {exc}"
                return None
            with self._tx_lock:
                if self.bus is bus:
                    self._down(f"recv: {exc}")
            return None
        except Exception as exc:
            with self._tx_lock:
                if self.bus is bus:
                    self._down(f"recv: {exc}")
            return None
        if msg is not None:
            self.received += 1
            self._log(msg, rx=True)
        return msg

    def close(self) -> None:
        with self._tx_lock:
            bus, self.bus = self.bus, None
        if bus is not None:
            bus.shutdown()
        if self.logger is not None:
            with self._log_lock:
                self.logger.stop()
            self.logger = None
