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


def test_can_loop_bench_hop_table_joins_stages_by_step():
    """bench/can_loop_bench.py's per-hop table on synthetic marks. Success: hop i of step k takes (i + 1) ms,
    plus 5 ms at step 150 on the CAN link; the table gives those as p50 / max, the sum 45 ms (+5 at step 150);
    steps a stage did not see and the settled start are left out; a stage without marks gives no table."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    import can_loop_bench as clb

    stages = {}
    for k in range(0, 300):
        t = 10**9 * k
        for i, (a, b, _name) in enumerate(clb.HOPS):
            stages.setdefault(a, {})[k] = t
            t += (i + 1 + (5 if (k == 150 and b == ht.SYNC_RECEIVED) else 0)) * 10**6
            stages.setdefault(b, {})[k] = t
    del stages[ht.CMD_IN][200]                   # one stage missed step 200: the step is left out
    rows, n = clb.hop_table(stages, skip_steps=100)
    assert n == 199                              # steps 100..299 without 200
    by = {name: (p50, p99, mx) for name, p50, p99, mx in rows}
    for i, (_a, _b, name) in enumerate(clb.HOPS):
        assert by[name][0] == pytest.approx(i + 1)
    link = next(name for a, b, name in clb.HOPS if b == ht.SYNC_RECEIVED)
    assert by[link][2] == pytest.approx(3 + 5)
    total = by["sum (= sensors to injector at the probe)"]
    assert total[0] == pytest.approx(45) and total[2] == pytest.approx(50)
    del stages[ht.INJ_SENT]
    rows, why = clb.hop_table(stages)
    assert rows is None and "inj_sent" in why
