"""The CAN path's per-hop trace (ecu_bridge_node/core/hop_trace.py). Success: marks keep their event, step and
a monotonic time; a full trace counts instead of growing; the saved file reads back; the first mark of a step
wins (a re-sent sample does not move its time)."""
from __future__ import annotations

import time

import numpy as np
import pytest

from ecu_bridge_node.core import hop_trace as ht


def test_marks_are_stored_in_order_with_the_shared_monotonic_clock(tmp_path):
    tr = ht.HopTrace(tmp_path / "t.npy", capacity=10)
    t0 = time.monotonic_ns()
    tr.mark(ht.SENSORS_IN, 5)
    tr.mark(ht.SYNC_SENT, 5)
    tr.mark(ht.INJ_RECEIVED, 5, t_ns=123)           # a time taken earlier (when the frame was read)
    rows = np.load(tr.save())
    assert rows[:, :2].tolist() == [[ht.SENSORS_IN, 5], [ht.SYNC_SENT, 5], [ht.INJ_RECEIVED, 5]]
    assert t0 <= rows[0, 2] <= rows[1, 2] <= time.monotonic_ns() and rows[2, 2] == 123


def test_a_full_trace_counts_its_overflow_and_keeps_what_it_has(tmp_path):
    tr = ht.HopTrace(tmp_path / "t.npy", capacity=3)
    for k in range(5):
        tr.mark(ht.CMD_IN, k)
    assert tr.overflow == 2 and tr.rows()[:, 1].tolist() == [0, 1, 2]
    with pytest.raises(ValueError, match="capacity"):
        ht.HopTrace(tmp_path / "u.npy", capacity=0)


def test_first_times_keeps_the_first_mark_of_a_step():
    rows = np.array([[ht.CMD_IN, 1, 10], [ht.CMD_IN, 1, 15], [ht.CMD_IN, 2, 20], [ht.INJ_SENT, 1, 30]])
    assert ht.first_times(rows, ht.CMD_IN) == {1: 10, 2: 20}
