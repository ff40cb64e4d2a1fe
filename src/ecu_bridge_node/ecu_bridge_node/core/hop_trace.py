"""Per-hop timing of the CAN path (ROS-free): where the bridge pair's sensor-to-injector latency goes.

A bridge started with ``latency_trace:=PATH`` marks each sample as it passes its stages (``mark(event, step)``,
CLOCK_MONOTONIC, which every process on a host shares) and writes them to PATH (.npy: rows of event, step,
t_ns) when it closes; bench/can_loop_bench.py joins both bridges' traces with its probe's arrival times at the
plant. Preallocated rows: a mark is a clock read, a lock and one row store (about 1 µs), and never grows memory.
"""
from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

# ecu_on_can (the plant's side)
SENSORS_IN = 1       # /engine/sensors step k taken by the bridge
SYNC_SENT = 2        # its frames written to the bus (ENG_SYNC last)
INJ_RECEIVED = 3     # ECU_INJ for step k read from the bus
CMD_PUBLISHED = 4    # /plant/injector_cmd step k published
# engine_on_can (the controllers' side)
SYNC_RECEIVED = 11   # ENG_SYNC for step k read from the bus
SENSORS_PUBLISHED = 12   # /engine/sensors and /engine/lambda step k published to the controllers
CMD_IN = 13          # a controller's /plant/injector_cmd step k taken by the bridge
INJ_SENT = 14        # ECU_INJ for step k written to the bus
NAMES = {SENSORS_IN: "sensors_in", SYNC_SENT: "sync_sent", INJ_RECEIVED: "inj_received",
         CMD_PUBLISHED: "cmd_published", SYNC_RECEIVED: "sync_received", SENSORS_PUBLISHED: "sensors_published",
         CMD_IN: "cmd_in", INJ_SENT: "inj_sent"}


class HopTrace:
    """Up to ``capacity`` marks (a bridge marks 4 a step: 3 000 000 = 2 h at 100 Hz, 69 MiB, paged in as used);
    marks beyond it are counted, not stored."""

    def __init__(self, path: str | Path, capacity: int = 3_000_000) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity: must be > 0, got {capacity}")
        self.path = Path(path)
        self._rows = np.zeros((capacity, 3), dtype=np.int64)
        self._n = 0
        self.overflow = 0
        self._lock = threading.Lock()   # the receive thread and the executor both mark

    def mark(self, event: int, step: int, t_ns: int | None = None) -> None:
        """``event`` for ``step`` now, or at ``t_ns`` (a time taken earlier, e.g. when the frame was read)."""
        t = time.monotonic_ns() if t_ns is None else t_ns
        with self._lock:
            n = self._n
            if n >= len(self._rows):
                self.overflow += 1
                return
            self._rows[n] = (event, step, t)
            self._n = n + 1

    def rows(self) -> np.ndarray:
        return self._rows[: self._n]

    def save(self) -> Path:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        np.save(self.path, self.rows())
        return self.path


def first_times(rows: np.ndarray, event: int) -> dict[int, int]:
    """step -> the first t_ns of ``event`` (a step marked twice, e.g. a re-sent sample, counts once)."""
    out: dict[int, int] = {}
    for _e, step, t in rows[rows[:, 0] == event]:
        out.setdefault(int(step), int(t))
    return out
