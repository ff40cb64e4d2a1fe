"""Repair of a cut-short MCAP file by its layout (bag/salvage.py, ``reindex``'s default for a file a SIGKILL cut
short): the complete chunks are kept byte for byte and a summary is written after them.

Success means: the repaired file starts with the crashed file's complete records unchanged; it holds exactly the
messages (bytes, log and publish times, sequence numbers, order) that the message-by-message rewrite yields from
the same crashed file; mcap's indexed reader, rosbags and the interop check read it; the summary's statistics
count every message per channel; the recomputed step-gap sidecar is the rewrite's; a file cut anywhere (inside a
chunk, inside the message indexes after a chunk, between records) or with a corrupt chunk is repaired up to its
last complete record; a file already complete is left alone."""
from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from afr_bench.bag import gaps, reindex as RX, salvage as SV
from afr_bench.bag.writer import BagWriter, WriterOptions

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bagtest_util import DT_NS, T0_NS, TOPIC_MAKERS, sigkill_writer  # noqa: E402
from interop_check import check  # noqa: E402


def _messages(path: Path) -> list[tuple]:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data))
                for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


def _both(crashed: Path, tmp: Path) -> tuple[Path, Path, list[str]]:
    """The crashed bag reindexed by salvage (default) and by rewrite, each a copy."""
    a, b = tmp / "salvaged" / crashed.name, tmp / "rewritten" / crashed.name
    shutil.copytree(crashed, a)
    shutil.copytree(crashed, b)
    logs: list[str] = []
    RX.reindex(a, log=logs.append)
    RX.reindex(b, log=lambda s: None, salvage=False)
    return a, b, logs


def test_a_sigkilled_recording_is_repaired_keeping_its_chunks(tmp_path):
    crashed = tmp_path / "crash"
    sigkill_writer(crashed, ready_at=400, kill_after_s=0.3)   # killed while writing
    a, b, logs = _both(crashed, tmp_path)
    assert any("repairing" in s and "complete chunks kept as written" in s for s in logs), logs
    name = "crash_0.mcap"
    fs, lay = SV.scan(crashed / name)
    assert not fs.complete and fs.truncated and lay.unsupported is None
    assert (a / name).read_bytes()[:lay.cut] == (crashed / name).read_bytes()[:lay.cut]   # every complete record
    got, want = _messages(a / name), _messages(b / name)
    assert len(got) > 400 * len(TOPIC_MAKERS) and got == want           # the same messages, in the same order
    with open(a / name, "rb") as f:
        st = make_reader(f).get_summary().statistics
    assert st.message_count == len(got) and st.chunk_count == len(lay.chunks)
    per_topic = {}
    for t, *_ in got:
        per_topic[t] = per_topic.get(t, 0) + 1
    chans = {c.id: c.topic for c in fs.channels.values()}
    assert {chans[k]: v for k, v in st.channel_message_counts.items()} == per_topic
    assert check(a)["Reader"] == per_topic                                # rosbags, AnyReader, mcap agree
    side_a, side_b = (json.loads((x / gaps.SIDECAR_NAME).read_text()) for x in (a, b))
    assert side_a == side_b and side_a["recovered"] and side_a["lossless"]
    before = (a / name).read_bytes()
    assert RX.reindex(a, log=lambda s: None)["rosbag2_bagfile_information"]["message_count"] == len(got)
    assert (a / name).read_bytes() == before                              # complete now: left alone


def _bag_bytes(tmp: Path, steps: int = 60) -> tuple[Path, bytes]:
    """A closed one-file bag with small chunks; returns its file and the bytes of its data section."""
    bag = tmp / "whole"
    w = BagWriter(bag, WriterOptions(chunk_size_bytes=2048, flush_interval_s=0.0))
    for t, (typ, _) in TOPIC_MAKERS.items():
        w.add_topic(t, typ)
    for k in range(steps):
        for j, (t, (_, make)) in enumerate(TOPIC_MAKERS.items()):
            w.write(t, make(k), T0_NS + k * DT_NS + j * 1000)
    w.close()
    f = bag / "whole_0.mcap"
    return f, f.read_bytes()


def test_a_file_cut_anywhere_is_repaired_to_its_last_complete_record(tmp_path):
    f, data = _bag_bytes(tmp_path)
    fs, lay = SV.scan(f)
    assert fs.complete and len(lay.chunks) >= 8
    c = lay.chunks[4]
    cuts = {
        "inside a chunk": c.offset + c.length // 2,
        "after the chunk, before its message indexes": c.offset + c.length,
        "inside its message indexes": c.offset + c.length + c.index_length // 2 + 3,
        "after its message indexes": c.offset + c.length + c.index_length,
        "in a record header": c.offset + 4,
    }
    for why, at in cuts.items():
        bag = tmp_path / f"cut_{at}"
        bag.mkdir()
        (bag / "cut_0.mcap").write_bytes(data[:at])
        RX.reindex(bag, log=lambda s: None)
        msgs = _messages(bag / "cut_0.mcap")
        whole_chunks = 5 if at >= c.offset + c.length else 4
        n = sum(ch.messages for ch in lay.chunks[:whole_chunks])
        assert n > 0 and len(msgs) == n, why
        assert msgs == _messages(f)[:n], why                                  # a prefix of the whole file
        if whole_chunks == 5:   # its message indexes, kept or written anew, are the byte-identical ones
            kept = c.offset + c.length + c.index_length
            assert (bag / "cut_0.mcap").read_bytes()[:kept] == data[:kept], why
        assert check(bag)["Reader"]["/plant/throttle_cmd"] == sum(1 for m in msgs if m[0] == "/plant/throttle_cmd")


def test_a_corrupt_chunk_ends_the_data_before_it(tmp_path):
    f, data = _bag_bytes(tmp_path)
    fs, lay = SV.scan(f)
    c = lay.chunks[3]
    bad = bytearray(data)
    bad[c.offset + c.length - 5] ^= 0xFF          # a byte of its compressed records: CRC or decompression fails
    bag = tmp_path / "bad"
    bag.mkdir()
    (bag / "bad_0.mcap").write_bytes(bytes(bad[:lay.chunks[6].offset]))   # and the file cut later
    fs2, lay2 = SV.scan(bag / "bad_0.mcap")
    assert fs2.truncated and "opcode 0x06 at byte" in fs2.truncated and len(lay2.chunks) == 3
    RX.reindex(bag, log=lambda s: None)
    n = sum(lay2.counts.values())
    assert _messages(bag / "bad_0.mcap") == _messages(f)[:n]


def test_a_layout_it_does_not_know_is_rewritten_instead(tmp_path):
    """A message outside any chunk (not what the bench writes): the scan says so and reindex rewrites."""
    from mcap.writer import Writer
    bag = tmp_path / "flat"
    bag.mkdir()
    typ, make = TOPIC_MAKERS["/plant/throttle_cmd"]
    from afr_bench.bag import metadata as md, typestore as T
    with open(bag / "flat_0.mcap", "wb") as fh:
        w = Writer(fh, use_chunking=False)
        w.start(profile="ros2", library="test")
        cid = w.register_channel("/plant/throttle_cmd", "cdr", w.register_schema(typ, "ros2msg",
                                 T.msg_definition(typ).encode()),
                                 {"offered_qos_profiles": md.qos_yaml([md.qos_profile()]),
                                  "topic_type_hash": T.type_hash(typ)})
        for k in range(20):
            w.add_message(cid, log_time=T0_NS + k * DT_NS, data=make(k), publish_time=T0_NS + k * DT_NS)
    fs, lay = SV.scan(bag / "flat_0.mcap")
    assert lay.unsupported and "message outside a chunk" in lay.unsupported
    logs = []
    RX.reindex(bag, log=logs.append)
    assert any("rewriting 20 messages" in s for s in logs), logs
    assert len(_messages(bag / "flat_0.mcap")) == 20


def test_write_repaired_refuses_what_it_cannot_do(tmp_path):
    f, data = _bag_bytes(tmp_path)
    fs, lay = SV.scan(f)
    lay.unsupported = "test"
    with pytest.raises(ValueError, match="cannot repair by layout"):
        SV.write_repaired(f, tmp_path / "x.mcap", fs, lay, [])


def test_malformed_records_end_the_data_never_the_reindex(tmp_path):
    """Records whose body is shorter than their fields (an empty message index, a 3-byte schema, a 4-byte message),
    zero bytes, or a file cut inside its header: the scan stops at the last good record (flagged), and reindex
    repairs or rewrites; a file without a Header record is not repaired by layout."""
    import struct
    f, data = _bag_bytes(tmp_path)
    fs, lay = SV.scan(f)
    head = data[:lay.chunks[2].offset]
    n_head = sum(c.messages for c in lay.chunks[:2])
    for name, extra in {"empty message index": bytes([0x07]) + struct.pack("<Q", 0),
                        "short schema": bytes([0x03]) + struct.pack("<Q", 3) + b"abc",
                        "short message": bytes([0x05]) + struct.pack("<Q", 4) + b"\x01\x00\x00\x00",
                        "zeros": bytes(40)}.items():
        bag = tmp_path / name.replace(" ", "_")
        bag.mkdir()
        (bag / "x_0.mcap").write_bytes(head + extra)
        fs2, lay2 = SV.scan(bag / "x_0.mcap")
        assert fs2.truncated and not fs2.complete, name
        RX.reindex(bag, log=lambda s: None)
        assert len(_messages(bag / "x_0.mcap")) == n_head, name
    fs3, lay3 = SV.scan(_write(tmp_path / "h.mcap", data[:12]))
    assert lay3.unsupported == "no Header record" and fs3.truncated


def _write(path: Path, b: bytes) -> Path:
    path.write_bytes(b)
    return path


def test_orphan_messages_and_time_zero(tmp_path):
    """A message on a channel never defined is passed over, as mcap's stream reader does (and the file is
    rewritten, not repaired by layout); a log time of 0 is a start time like any other."""
    from mcap.writer import Writer
    typ, make = TOPIC_MAKERS["/plant/throttle_cmd"]
    from afr_bench.bag import metadata as md, typestore as T
    bag = tmp_path / "o"
    bag.mkdir()
    with open(bag / "o_0.mcap", "wb") as fh:
        w = Writer(fh, chunk_size=512)
        w.start(profile="ros2", library="test")
        cid = w.register_channel("/plant/throttle_cmd", "cdr", w.register_schema(
            typ, "ros2msg", T.msg_definition(typ).encode()), {
            "offered_qos_profiles": md.qos_yaml([md.qos_profile()]), "topic_type_hash": T.type_hash(typ)})
        for k in range(30):
            w.add_message(cid, log_time=k, data=make(k), publish_time=k)
        w.add_message(9, log_time=30, data=make(30), publish_time=30)   # channel 9 does not exist
        w.finish()
    fs, lay = SV.scan(bag / "o_0.mcap")
    assert fs.complete and lay.orphans == 1 and fs.message_count == 30
    assert (lay.start_ns, lay.end_ns) == (0, 29)
    (bag / "o_0.mcap").write_bytes((bag / "o_0.mcap").read_bytes()[:lay.cut])   # cut before its DataEnd
    logs = []
    RX.reindex(bag, log=logs.append)
    assert any("rewriting" in s for s in logs), logs
    msgs = _messages(bag / "o_0.mcap")
    assert [m[1] for m in msgs] == list(range(len(msgs))) and msgs[0][1] == 0


def test_the_step_report_of_files_is_the_readers(tmp_path):
    """gaps.report_of_files (records scanned) equals a StepTracker fed by the message reader (iter_file) on a
    crashed bag with gaps, and reindex(gap_report=False) leaves a missing recording.json missing."""
    from afr_bench.bag import typestore as T
    from afr_bench.bag.reader import iter_file
    crashed = tmp_path / "crash"
    sigkill_writer(crashed, ready_at=300, kill_after_s=0.2)
    RX.reindex(crashed, log=lambda s: None, gap_report=False)
    assert not (crashed / gaps.SIDECAR_NAME).exists()
    files = sorted(crashed.glob("*.mcap"))
    ref = gaps.StepTracker()
    for p in files:
        for m in iter_file(p):
            ref.add(m.topic, T.step_of(m.typename, m.data) if T.known_type(m.typename) else None)
    got = gaps.report_of_files(files)
    assert got == ref.report() and got["topics"]["/plant/throttle_cmd"]["messages"] > 300
    # a bag with a hole: both see the same missing range
    bag = tmp_path / "holes"
    from bagtest_util import write_small_bag
    write_small_bag(bag, steps=120, skip={("/engine/state", k) for k in range(40, 50)})
    rep = gaps.report_of_files(sorted(bag.glob("*.mcap")))
    assert rep["topics"]["/engine/state"]["missing_ranges"] == [[40, 49]] and not rep["lossless"]
