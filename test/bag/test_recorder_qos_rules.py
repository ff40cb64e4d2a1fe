"""The recorder's QoS request and its dedupe of samples delivered twice (ROS-free).

Success means:
- ``adapt`` is rosbag2's ``adapt_request_to_offers``: reliable / transient-local only if every publisher offers
  it, never more than the contract; ``step_down`` asks for less exactly when some publisher offers less, and
  never asks for more;
- ``SeenSamples`` drops a sample seen before (same topic, source time and payload) and keeps a re-published step
  (same payload, new source time) and the same sample on another topic; it remembers a bounded number per topic;
- ``SeenSamples`` drops a sample of this session behind its key window (recorded when live), keeps one from
  before the session (a late recorder's history), and its memory is bounded by the window;
- ``load_bag_tail`` of a bag (appending to it) finds each topic's newest publish time (as mcap's own stream
  reader does) also when history was logged after newer samples, drops what the bag holds (older than the
  window, or by key inside it) and keeps a sample inside the window that the bag lacks; split indexed files and
  an un-indexed (crashed) one;
- ``CatchUp`` opens a history reader for a publisher id not seen before when every publisher offers
  transient-local (one at a time per topic), and closes it ``settle_s`` after it matched them, or at the timeout.
"""
from __future__ import annotations

import itertools
import sys
from pathlib import Path

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from afr_bench.bag.catch_up import CatchUp
from afr_hil_common.qos_rules import Offer, Request, adapt, step_down
from afr_bench.bag.seen import SeenSamples
from afr_bench.bag.writer import BagWriter, WriterOptions



def _indexed(p) -> bool:
    with open(p, "rb") as f:
        try:
            return make_reader(f).get_summary() is not None
        except McapError:
            return False


HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bagtest_util import DT_NS, T0_NS, injector, sigkill_writer, throttle  # noqa: E402

BOOLS = (False, True)


@pytest.mark.parametrize("contract", [Request(r, t) for r in BOOLS for t in BOOLS])
def test_adapt_is_rosbag2s_rule(contract):
    for n in range(4):
        for offers in itertools.product([Offer(r, t) for r in BOOLS for t in BOOLS], repeat=n):
            got = adapt(contract, offers)
            assert got.reliable == (contract.reliable and all(o.reliable for o in offers))
            assert got.transient_local == (contract.transient_local and all(o.transient_local for o in offers))


def test_step_down_only_when_a_publisher_offers_less():
    tl = Request(reliable=True, transient_local=True)
    assert step_down(tl, []) is None
    assert step_down(tl, [Offer(True, True), Offer(True, True)]) is None
    assert step_down(tl, [Offer(True, True), Offer(True, False)]) == Request(True, False)
    assert step_down(tl, [Offer(False, True)]) == Request(False, True)
    vol = Request(reliable=True, transient_local=False)
    assert step_down(vol, [Offer(True, True)]) is None           # asks less than offered: matches already
    assert step_down(Request(False, False), [Offer(False, False)]) is None


def test_seen_samples_drops_repeats_keeps_republished_steps():
    s = SeenSamples(window_ns=10**9, session_start_ns=0)
    a = throttle(5)
    assert s.add("/t", 100, a) is True
    assert s.add("/t", 100, a) is False        # the writer's history delivering it again
    assert s.add("/t", 101, a) is True         # the plant re-publishing step 5: a new sample
    assert s.add("/u", 100, a) is True         # another topic
    assert s.dropped == 1 and s.dropped_in_bag == 0


def _stream_messages(path):
    """Reference reader for any file, complete or truncated: mcap's StreamReader record by record (chunks broken
    up by mcap itself), stopping at the first record a crash cut short."""
    out = []
    channels = {}
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, emit_chunks=False).records:
                if isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                elif isinstance(rec, Message):
                    out.append((channels[rec.channel_id], rec.publish_time, rec.log_time, rec.data))
        except (McapError, EOFError, ValueError):
            pass
    return out


def _bag(tmp_path):
    """Throttle steps 0..249 (publish = log + 7 ns), injector every 5th step to 115 and then, logged after the
    throttle's last, injector steps 116..119 with older publish times (a catch-up's history arriving late)."""
    bag = tmp_path / "b"
    w = BagWriter(bag, WriterOptions(max_duration_s=1.0, chunk_size_bytes=4096))
    w.add_topic("/plant/throttle_cmd", "afr_hil_msgs/msg/ThrottleCommand")
    w.add_topic("/plant/injector_cmd", "afr_hil_msgs/msg/InjectorCommand")
    for k in range(250):                     # 2.5 s at 100 Hz: three split files, many chunks each
        w.write("/plant/throttle_cmd", throttle(k), T0_NS + k * DT_NS, T0_NS + k * DT_NS + 7)
        if k <= 115 and k % 5 == 0:
            w.write("/plant/injector_cmd", injector(k), T0_NS + k * DT_NS + 1, T0_NS + k * DT_NS + 9)
    for k in range(116, 120):
        w.write("/plant/injector_cmd", injector(k), T0_NS + 250 * DT_NS + k, T0_NS + k * DT_NS + 9)
    w.close()
    return sorted(bag.glob("*.mcap"), key=lambda p: (len(p.name), p.name))


def test_bag_tail_newest_times_and_keys(tmp_path):
    files = _bag(tmp_path)
    assert len(files) == 3
    ref = {}
    for p in files:
        for topic, pub, _log, _data in _stream_messages(p):
            ref[topic] = max(ref.get(topic, pub), pub)
    s = SeenSamples(window_ns=500_000_000, session_start_ns=T0_NS + 10**12)   # 0.5 s; the session starts later
    assert s.load_bag_tail(files) == ref == {"/plant/throttle_cmd": T0_NS + 249 * DT_NS + 7,
                                             "/plant/injector_cmd": T0_NS + 119 * DT_NS + 9}
    th, inj = "/plant/throttle_cmd", "/plant/injector_cmd"
    assert s.add(th, T0_NS + 249 * DT_NS + 7, throttle(249)) is False      # in the bag's tail: by key
    assert s.add(th, T0_NS + 230 * DT_NS + 7, throttle(230)) is False
    assert s.add(th, T0_NS + 12 * DT_NS + 7, throttle(12)) is False        # older than the window: in the bag
    assert s.add(inj, T0_NS + 118 * DT_NS + 9, injector(118)) is False     # logged late, found by key
    assert s.add(inj, T0_NS + 100 * DT_NS + 9, injector(100)) is False
    assert s.dropped == s.dropped_in_bag == 5
    # inside the window but not in the bag (a restarted publisher's history still on its way at the crash)
    assert s.add(th, T0_NS + 240 * DT_NS + 3, throttle(240, deg=1.0)) is True
    assert s.add(th, T0_NS + 250 * DT_NS + 7, throttle(250)) is True        # newer than the bag
    assert s.add(inj, T0_NS + 101 * DT_NS + 9, injector(101)) is True
    assert s.dropped_in_bag == 5


def test_bag_tail_exact_topics_use_the_newest_time(tmp_path):
    files = _bag(tmp_path)
    s = SeenSamples(window_ns=500_000_000, session_start_ns=T0_NS + 10**12)
    s.load_bag_tail(files, exact_topics={"/plant/injector_cmd"})
    assert s.add("/plant/injector_cmd", T0_NS + 101 * DT_NS + 9, injector(101)) is False   # an old event
    assert s.add("/plant/injector_cmd", T0_NS + 120 * DT_NS + 9, injector(120)) is True


def test_bag_tail_of_an_unindexed_crashed_file(tmp_path):
    bag = tmp_path / "crashed"
    sigkill_writer(bag, ready_at=120, kill_after_s=0.2)
    files = sorted(bag.glob("*.mcap"))
    assert not _indexed(files[0])             # really the un-indexed path
    msgs = _stream_messages(files[0])
    ref = {}
    for topic, pub, _log, _data in msgs:
        ref[topic] = max(ref.get(topic, pub), pub)
    s = SeenSamples(window_ns=10**12, session_start_ns=T0_NS + 10**15)   # the whole file is its tail
    assert s.load_bag_tail(files) == ref and len(ref) >= 4
    assert all(s.add(t, pub, data) is False for t, pub, _log, data in msgs)


def test_samples_of_this_session_behind_the_window_were_recorded():
    s = SeenSamples(window_ns=1_000_000_000, session_start_ns=T0_NS)
    for i in range(200):                      # 20 s of live samples, one every 0.1 s
        assert s.add("/t", T0_NS + i * 100_000_000, throttle(i)) is True
    assert s.add("/t", T0_NS + 2 * 10**9, throttle(20)) is False             # a standby's old history: recorded
    assert s.add("/t", T0_NS + 195 * 100_000_000, throttle(195)) is False    # within the window: by key
    assert s.add("/t", T0_NS + 195 * 100_000_000 + 5, throttle(195)) is True  # re-published: a new sample
    assert s.add("/t", T0_NS - 5 * 10**9, throttle(999)) is True             # from before the session (history)
    assert len(s._keys["/t"]) == 13   # memory bounded by the window: its 11 samples + the 2 just added
    with pytest.raises(ValueError, match="window_ns"):
        SeenSamples(window_ns=0)


def test_catch_up_opens_for_a_new_transient_local_publisher_and_closes_after_settling():
    c = CatchUp(settle_s=3.0, timeout_s=15.0)
    assert c.on_graph("/t", 0.0, [], True) is False              # nobody on the graph yet
    assert c.on_graph("/t", 1.0, ["a"], True) is True            # a new publisher: read its history
    assert c.is_open("/t") and c.on_graph("/t", 1.5, ["a", "b"], True) is False   # one reader at a time
    assert c.on_match_count("/t", 2.0, 0) is False               # not matched yet
    assert c.on_match_count("/t", 2.5, 1) is False               # matched both it was opened for at 2.5
    assert c.on_match_count("/t", 5.4, 1) is False
    assert c.on_match_count("/t", 5.5, 1) is True and not c.is_open("/t")   # 3 s after the match
    assert c.on_graph("/t", 6.0, ["a", "b"], True) is False      # "b" was seen while the reader was open
    assert c.on_graph("/t", 7.0, ["b", "c"], False) is False     # a volatile one: no history to read
    assert c.on_graph("/t", 8.0, ["b", "c", "d"], True) is True  # a restarted node: a new id
    assert c.on_match_count("/t", 22.9, 0) is False
    assert c.on_match_count("/t", 23.0, 0) is True               # never matched: closed after the timeout
    assert c.opened == 2
    with pytest.raises(ValueError, match="settle_s"):
        CatchUp(settle_s=5.0, timeout_s=1.0)
