"""A recorder that matches a bench writer late still records what the writer published before (marked dds).

The bench's per-step writers keep 20 s of transient-local history (``afr_hil_common.ros_qos.WRITER_QOS``), and the
recorder reads it through a catch-up reader for a publisher new to it (``afr_bench.bag.catch_up``). Success means:
- a recorder started after a writer published steps 0..199 records steps 0..299, each once, and reports the bag
  lossless (before: a volatile writer and reader, the bag began at the step the recorder matched); its
  catch-up reader is opened for the new publisher once the topic is live;
- a recorder SIGKILLed, the bag reindexed and a new recorder appending (``--append``, chaos runs) gets the
  writer's history again: the samples the crashed part already holds are dropped (counted), those published
  while no recorder ran fill the gap, and the whole bag holds every step once.
"""
from __future__ import annotations

import json
import signal
import sys
from pathlib import Path

import pytest

from afr_bench.bag import reindex as RX
from afr_bench.bag import typestore as T
from afr_bench.bag.reader import read_messages
from dds_inproc import InProc, wait_log

pytestmark = pytest.mark.dds
pytest.importorskip("afr_hil_msgs.msg")

TOPIC = "/plant/throttle_cmd"


def _throttle(k: int):
    from afr_hil_msgs.msg import ThrottleCommand

    m = ThrottleCommand()
    m.header.frame_id = "plant"
    m.step = k
    m.throttle_deg = 10.0 + 0.01 * k
    return m


def _publish(p, pub, steps) -> None:
    for k in steps:
        pub.publish(_throttle(k))
        p.spin_for(0.005)


def _publish_until_caught_up(p, pub, rec, steps) -> None:
    """Publish ``steps`` live, then keep the writer (its history) until the recorder's catch-up reader opened
    and had a second to take the history."""
    _publish(p, pub, steps)
    wait_log(rec, "reading their writers' history", 30.0)
    p.spin_for(1.0)


def _recorder(launch, bag: Path, *args: str):
    rec = launch([sys.executable, "-m", "afr_bench.bag.recorder", str(bag), "--topics", TOPIC,
                  "--flush-interval-s", "0.2", *args], name="recorder")
    wait_log(rec, "[record] recording")
    return rec


def _steps(bag: Path) -> list[int]:
    """The recorded steps, sorted: the history arrives through the catch-up reader, after live samples the
    volatile reader already took, so the bag holds them in arrival order."""
    return sorted(T.decode(m.typename, m.data).step for m in read_messages(bag) if m.topic == TOPIC)


def test_late_recorder_gets_the_writers_history(launch, ros_env, ros_domain_id, tmp_path):
    from afr_hil_common.ros_qos import WRITER_QOS

    bag = tmp_path / "late"
    p = InProc(ros_domain_id, ros_env)
    try:
        pub = p.node.create_publisher(type(_throttle(0)), TOPIC, WRITER_QOS)
        _publish(p, pub, range(200))          # nobody listening yet
        rec = _recorder(launch, bag)
        p.spin_until(lambda: pub.get_subscription_count() > 0, 30, "recorder match")
        _publish_until_caught_up(p, pub, rec, range(200, 300))
    finally:
        p.close()
    rec.signal(signal.SIGINT)
    assert rec.wait(20) == 0, rec.log_text()
    assert _steps(bag) == list(range(300))
    rep = json.loads((bag / "recording.json").read_text())
    assert rep["lossless"] is True


def test_appending_recorder_fills_the_crash_gap_without_duplicates(launch, ros_env, ros_domain_id, tmp_path):
    from afr_hil_common.ros_qos import WRITER_QOS

    bag = tmp_path / "crashed"
    p = InProc(ros_domain_id, ros_env)
    try:
        pub = p.node.create_publisher(type(_throttle(0)), TOPIC, WRITER_QOS)
        first = _recorder(launch, bag)
        p.spin_until(lambda: pub.get_subscription_count() > 0, 30, "recorder match")
        _publish(p, pub, range(150))
        p.spin_for(1.0)                       # > flush interval: steps 0..149 are in complete chunks
        first.signal(signal.SIGKILL)
        first.wait(10)
        RX.reindex(bag, log=lambda *_: None)
        assert _steps(bag) == list(range(150))
        _publish(p, pub, range(150, 250))     # no recorder running
        second = _recorder(launch, bag, "--append")
        # (the writer still counts the SIGKILLed reader as matched until its lease ends: wait for the recorder)
        wait_log(second, "reading their writers' history", 30.0)
        _publish_until_caught_up(p, pub, second, range(250, 300))
    finally:
        p.close()
    second.signal(signal.SIGINT)
    assert second.wait(20) == 0, second.log_text()
    assert "appending: the bag's last 10 s of 1 topics loaded" in second.log_text(), second.log_text()
    assert _steps(bag) == list(range(300))
    rep = json.loads((bag / "recording.json").read_text())
    assert rep["appended"] is True and rep["lossless"] is True
    assert rep["duplicates_in_appended_bag"] == 150   # the history's 0..149, already in the crashed part
