"""afr_hil_spin.HotLoop between two real processes (the nodes' per-step wait; Fast DDS on a unique domain).

Success means: a lockstep ping-pong of 500 messages through the hot subscription is echoed 500 of 500 times, in
order, at least 90 % of them dispatched by the lean loop (the executor's housekeeping may take a few, and calls
the same callback); the entities it does not wait on itself still work through the executor
housekeeping -- a non-hot subscription gets 20 of 20, the 50 ms timer keeps firing (at least half its nominal
count over the node's lifetime: housekeeping runs whenever a timer is due), the node's built-in parameter service
answers; and SIGINT stops the loop (exit 0 within the fixture's 5 s).
"""
from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import pytest
from proc_result import result_of as _result

NODES = Path(__file__).resolve().parent / "nodes"


@pytest.mark.dds
def test_hot_loop_dispatches_every_hot_message_and_keeps_timers_services_and_other_topics_alive(launch):
    echo = launch([sys.executable, NODES / "hot_loop_peer.py", "echo"], name="echo")
    pinger = launch([sys.executable, NODES / "hot_loop_peer.py", "ping", "--n", "500"], name="ping")
    assert pinger.wait(timeout=120) == 0, pinger.log_text()
    p = _result(pinger)
    assert p == {"echoed": 500, "param": 42}
    time.sleep(0.5)   # the echo's idle waits (20 ms) serve what it holds
    echo.popen.send_signal(signal.SIGINT)
    assert echo.wait(timeout=10) == 0, echo.log_text()
    e = _result(echo)
    assert e["pings"] == 500 and e["in_order"]
    assert e["hot_taken"] >= 450, e   # the lean path took them (housekeeping may take a few, same callback)
    assert e["other"] == 20
    assert e["ticks"] >= 0.5 * e["elapsed_s"] / 0.05, e
