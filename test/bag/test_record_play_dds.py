"""Recorder and player over real DDS (marked dds).

Success means:
- a bag recorded by `afr_bench.bag.recorder` from a publisher in another process holds every published message
  (no gaps reported, counts equal), byte-identical for raw-published messages and field-equal for messages
  published as rclpy objects, and rosbags and mcap-ros2-support read the same contents;
- after SIGKILL of the recorder mid-run, the .mcap is readable up to its last complete chunk and reindex
  restores a complete bag with a contiguous prefix of the published steps;
- the player in lockstep mode answers each /engine/state step k with exactly the recorded command bytes of
  step k (throttle + load); in timed mode it publishes every message in order, byte-identical, not faster than
  the recording scaled by --rate, and publishes /clock.
"""
import json
import re
import signal
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from afr_bench.bag import gaps, reindex as RX, typestore as T
from afr_bench.bag.reader import read_messages
from bagtest_util import load, throttle, write_small_bag
from dds_inproc import InProc, wait_log

pytestmark = pytest.mark.dds
pytest.importorskip("afr_hil_msgs.msg")


def dds_pad(b: bytes) -> bytes:
    """What a subscriber receives for a raw-published payload: Fast DDS pads the serialized payload to a
    multiple of 4 bytes. Recorded bytes (which came over DDS) are already padded, so a replay of a recording
    is byte-identical; only synthetic payloads need this."""
    return b + b"\0" * (-len(b) % 4)


def _ours(cdr: bytes) -> bool:
    """Messages of this test carry frame_id "plant" (guards against a foreign node on the same domain)."""
    try:
        return T.decode("afr_hil_msgs/msg/ThrottleCommand", cdr).header.frame_id == "plant"
    except Exception:
        return False


def recorder_cmd(bag: Path, *args: str):
    return [sys.executable, "-m", "afr_bench.bag.recorder", str(bag), *args]


def player_cmd(bag: Path, *args: str):
    return [sys.executable, "-m", "afr_bench.bag.player", str(bag), *args]


def _state_obj(k: int):
    from afr_hil_msgs.msg import EngineState

    m = EngineState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 10_000_000, 10**9)
    m.header.frame_id = "plant"
    m.step = k
    m.time_s = k * 0.01
    m.engine_speed_rpm = 2000.0 + k
    m.afr_cylinder = 14.7 + 0.001 * (k % 50)
    m.fuel_source = "pid"
    return m


def _publishers(p: InProc):
    from afr_hil_msgs.msg import EngineState, LoadCommand, ThrottleCommand

    return {"/engine/state": p.node.create_publisher(EngineState, "/engine/state", p.qos()),
            "/plant/throttle_cmd": p.node.create_publisher(ThrottleCommand, "/plant/throttle_cmd", p.qos()),
            "/plant/load_cmd": p.node.create_publisher(LoadCommand, "/plant/load_cmd", p.qos())}


def _publish_steps(p: InProc, pubs, steps, period_s=0.01):
    t0 = time.monotonic()
    for k in steps:
        pubs["/engine/state"].publish(_state_obj(k))
        pubs["/plant/throttle_cmd"].publish(throttle(k))  # raw CDR bytes
        pubs["/plant/load_cmd"].publish(load(k))
        due = t0 + (k - steps[0] + 1) * period_s
        while time.monotonic() < due:
            p.ex.spin_once(timeout_sec=max(0.0, due - time.monotonic()))


def test_record_lossless_and_both_readers(launch, ros_env, ros_domain_id, tmp_path):
    bag = tmp_path / "rec"
    topics = ["/engine/state", "/plant/throttle_cmd", "/plant/load_cmd"]
    rec = launch(recorder_cmd(bag, "--topics", *topics, "--compression", "lz4"), name="recorder")
    wait_log(rec, "[record] recording")
    p = InProc(ros_domain_id, ros_env)
    try:
        pubs = _publishers(p)
        p.spin_until(lambda: all(x.get_subscription_count() > 0 for x in pubs.values()), 20, "recorder match")
        n = 400
        _publish_steps(p, pubs, list(range(n)))
        p.spin_for(0.5)
    finally:
        p.close()
    rec.signal(signal.SIGINT)
    assert rec.wait(20) == 0, rec.log_text()
    assert "no gaps" in rec.log_text()
    side = json.loads((bag / gaps.SIDECAR_NAME).read_text())
    assert side["lossless"]
    for t in topics:
        assert side["topics"][t]["messages"] == n and side["topics"][t]["first_step"] == 0

    with Reader(bag) as r:
        rb = {}
        for con, _, raw in r.messages():
            rb.setdefault(con.topic, []).append(bytes(raw))
        assert {c.topic: c.msgcount for c in r.connections} == {t: n for t in topics}
    mc = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        for _, ch, msg, ros in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            mc.setdefault(ch.topic, []).append((bytes(msg.data), ros))
    for t in topics:
        assert rb[t] == [d for d, _ in mc[t]]  # the two libraries agree on every payload
    assert rb["/plant/throttle_cmd"] == [dds_pad(throttle(k)) for k in range(n)]  # raw-published: same bytes
    assert rb["/plant/load_cmd"] == [dds_pad(load(k)) for k in range(n)]
    states = [ros for _, ros in mc["/engine/state"]]
    assert [s.step for s in states] == list(range(n))
    assert all(s.afr_cylinder == pytest.approx(14.7 + 0.001 * (s.step % 50)) for s in states)
    assert states[123].fuel_source == "pid" and states[123].engine_speed_rpm == pytest.approx(2123.0)


def test_recorder_sigkill_then_reindex(launch, ros_env, ros_domain_id, tmp_path):
    bag = tmp_path / "killed"
    rec = launch(recorder_cmd(bag, "--topics", "/engine/state", "/plant/throttle_cmd", "/plant/load_cmd",
                              "--flush-interval-s", "0.2", "--chunk-size", "16384"), name="recorder")
    wait_log(rec, "[record] recording")
    p = InProc(ros_domain_id, ros_env)
    try:
        pubs = _publishers(p)
        p.spin_until(lambda: all(x.get_subscription_count() > 0 for x in pubs.values()), 20, "recorder match")
        _publish_steps(p, pubs, list(range(300)))
        p.spin_for(0.6)  # > flush interval: everything so far is in complete chunks
        rec.signal(signal.SIGKILL)
        rec.wait(10)
        _publish_steps(p, pubs, list(range(300, 320)))
    finally:
        p.close()
    assert not (bag / "metadata.yaml").exists()
    before = list(read_messages(bag))
    assert len(before) >= 3 * 300
    RX.reindex(bag, log=lambda *_: None)
    with Reader(bag) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        steps = {}
        for con, _, raw in r.messages():
            steps.setdefault(con.topic, []).append(T.step_of(con.msgtype, raw))
    for t, s in steps.items():
        assert s == list(range(len(s))) and len(s) >= 300 and counts[t] == len(s)
    assert json.loads((bag / gaps.SIDECAR_NAME).read_text())["lossless"]


def test_player_lockstep_replays_recorded_commands_exactly(launch, ros_env, ros_domain_id, tmp_path):
    # 1. Record a run's inputs over DDS (as `afr-bench record` does during a bench run).
    bag = tmp_path / "run_a"
    n, n_extra = 150, 5
    rec = launch(recorder_cmd(bag, "--topics", "/engine/state", "/plant/throttle_cmd", "/plant/load_cmd"),
                 name="recorder")
    wait_log(rec, "[record] recording")
    p = InProc(ros_domain_id, ros_env, "run_a")
    try:
        pubs = _publishers(p)
        p.spin_until(lambda: all(x.get_subscription_count() > 0 for x in pubs.values()), 20, "recorder match")
        _publish_steps(p, pubs, list(range(n)))
        p.spin_for(0.5)
    finally:
        p.close()
    rec.signal(signal.SIGINT)
    assert rec.wait(20) == 0 and "no gaps" in rec.log_text(), rec.log_text()
    recorded = {t: {T.step_of(m.typename, m.data): m.data for m in read_messages(bag, [t])}
                for t in ("/plant/throttle_cmd", "/plant/load_cmd")}
    assert all(sorted(v) == list(range(n)) for v in recorded.values())

    # 2. Replay in lockstep against a fake plant that publishes step k and waits for both commands of step k.
    ply = launch(player_cmd(bag, "--lockstep"), name="player")
    wait_log(ply, "[play] lockstep")
    p = InProc(ros_domain_id, ros_env, "fake_plant")
    got = {"/plant/throttle_cmd": {}, "/plant/load_cmd": {}}
    try:
        from afr_hil_msgs.msg import EngineState, LoadCommand, ThrottleCommand

        pub = p.node.create_publisher(EngineState, "/engine/state", p.qos())
        for topic, cls in (("/plant/throttle_cmd", ThrottleCommand), ("/plant/load_cmd", LoadCommand)):
            p.node.create_subscription(
                cls, topic, lambda d, t=topic: got[t].setdefault(
                    T.step_of(T.BENCH_TOPICS[t], d), bytes(d)), p.qos(), raw=True)
        p.spin_until(lambda: pub.get_subscription_count() > 0 and p.node.count_publishers("/plant/load_cmd") > 0
                     and p.node.count_publishers("/plant/throttle_cmd") > 0, 20, "player match")
        p.spin_for(0.5)
        for k in range(n + n_extra):
            pub.publish(_state_obj(k))
            p.spin_until(lambda: all(k in g for g in got.values()), 10, f"commands of step {k}")
        # Contract (lockstep rule 4): a re-published step is answered again, an older step is ignored.
        count = {"n": 0}
        p.node.create_subscription(ThrottleCommand, "/plant/throttle_cmd",
                                   lambda d: count.__setitem__("n", count["n"] + 1), p.qos(), raw=True)
        p.spin_for(0.3)
        pub.publish(_state_obj(n + n_extra - 1))
        p.spin_until(lambda: count["n"] == 1, 10, "answer to the repeated step")
        pub.publish(_state_obj(3))
        p.spin_for(1.0)
        assert count["n"] == 1
    finally:
        p.close()
    for topic in got:
        assert [got[topic][k] for k in range(n)] == [recorded[topic][k] for k in range(n)]  # byte-for-byte
        for k in range(n, n + n_extra):  # beyond the recording: last command held, re-stamped with step k
            assert T.decode(T.BENCH_TOPICS[topic], got[topic][k]).step == k
    last = T.decode("afr_hil_msgs/msg/ThrottleCommand", recorded["/plant/throttle_cmd"][n - 1])
    held = T.decode("afr_hil_msgs/msg/ThrottleCommand", got["/plant/throttle_cmd"][n + 2])
    assert held.throttle_deg == last.throttle_deg


def test_player_timed_rate_order_and_clock(launch, ros_env, ros_domain_id, tmp_path):
    bag = tmp_path / "timed"
    written = write_small_bag(bag, steps=100)  # 1 s of bag time at 100 Hz
    p = InProc(ros_domain_id, ros_env)
    got, arrivals, clocks = [], [], []
    try:
        from afr_hil_msgs.msg import ThrottleCommand
        from rosgraph_msgs.msg import Clock

        p.node.create_subscription(ThrottleCommand, "/plant/throttle_cmd",
                                   lambda d, info: _ours(d) and (got.append(bytes(d)),
                                                                 arrivals.append(info["source_timestamp"] * 1e-9)),
                                   p.qos(), raw=True)
        p.node.create_subscription(Clock, "/clock", lambda c: clocks.append(c.clock.sec * 10**9 + c.clock.nanosec),
                                   p.qos(reliable=False))
        ply = launch(player_cmd(bag, "--topics", "/plant/throttle_cmd", "--rate", "2.0", "--clock", "50",
                                "--wait-subscribers-s", "20"), name="player")
        p.spin_until(lambda: len(got) == 100, 40, "100 replayed messages")
        p.spin_for(0.3)
        assert ply.wait(20) == 0, ply.log_text()
    finally:
        p.close()
    assert got == [dds_pad(b) for b in written["/plant/throttle_cmd"]]
    # The player's publish times (source timestamps, so delivery jitter does not count) are never ahead of the
    # schedule: 99 periods of 10 ms at rate 2 span at least 0.495 s minus how late the first publish was (at
    # most the max lateness the player reports). Exact timing: test_playback_core.py (virtual clock).
    late_ms = float(re.search(r"max lateness ([0-9.]+) ms", ply.log_text()).group(1))
    assert arrivals[-1] - arrivals[0] >= 0.495 - late_ms * 1e-3 - 1e-4
    assert clocks and clocks == sorted(clocks)
    t0 = 1_700_000_000_000_000_000
    assert t0 <= clocks[0] and clocks[-1] <= t0 + 1_000_000_000
