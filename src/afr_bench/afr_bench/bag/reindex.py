"""``afr-bench reindex``: restore a bag after a crash and make its records agree (like ``ros2 bag reindex``,
plus MCAP repair).

Pass 1 scans every .mcap file of the bag directory by its records (bag/salvage.py: a truncated file is read up to
its last complete record; messages are only counted, and decoded for their step only when the sidecar must be
recomputed) and takes each topic's record from the storage files, as rosbag2's reindexer.cpp does: type,
type hash and offered QoS of the topic's first channel in file order (a channel whose QoS does not parse is passed over;
if none parses, the old metadata.yaml's list, else the bench default -- flagged in the log and in
``custom_data.reindex_qos_fallback``).

Pass 2 repairs a file when it is truncated (recorder killed; the partly written last chunk is lost -- at most
the recorder's flush interval of data) and otherwise agrees with the topic records: its complete chunks are
kept byte for byte and a summary is written after them (``salvage``, seconds for a long run). It rewrites a file
message by message when one of its records disagrees with the topic record: a channel with another QoS list or
type hash, two channels for one topic, or a ``rosbag2`` metadata record in the pre-fix wrapped form or listing
another QoS (also a truncated file with ``--rewrite`` or a ``--compression`` of its own). Either keeps every
message (times, sequence numbers, bytes, order); the original is kept as ``<file>.mcap.orig`` unless
``--no-backup``. Then ``metadata.yaml`` is rebuilt (custom_data kept, ``reindexed`` added), and the step-gap
sidecar ``recording.json`` is recomputed from the recorded step counters (``"recovered": true``) if it is
missing. A second run finds nothing to rewrite.
"""
from __future__ import annotations

import argparse
import os
import sys
from collections import Counter
from pathlib import Path

import yaml
from mcap.reader import make_reader
from mcap.writer import Writer

from . import gaps
from . import salvage as sv
from . import metadata as md
from . import typestore as ts
from .reader import FileScan, iter_file
from .writer import COMPRESSIONS, LIBRARY, _WriteThrough

_COMPRESSION_NAMES = {"": "none", "zstd": "zstd", "lz4": "lz4"}


def _channel_qos(ch) -> list[dict] | None:
    """The channel's offered QoS in v9 form; None if it is missing or does not parse."""
    text = ch.metadata.get("offered_qos_profiles")
    if text is None:
        return None
    try:
        q = md.normalize_qos(text)
    except ValueError:
        return None
    return q or None


def _record_problem(scan: FileScan, topics: dict[str, md.TopicInfo]) -> str | None:
    """Why the file's ``rosbag2`` metadata record disagrees with the topic records (None: it agrees)."""
    rec = scan.metadata.get("rosbag2")
    if rec is None:
        return "no rosbag2 metadata record"
    try:
        doc = yaml.safe_load(rec.get("serialized_metadata", "")) or {}
    except yaml.YAMLError:
        return "rosbag2 record is not YAML"
    if not isinstance(doc, dict) or "rosbag2_bagfile_information" in doc:
        return "rosbag2 record wrapped in rosbag2_bagfile_information"
    if doc.get("version") != md.BAG_VERSION:
        return f"rosbag2 record version {doc.get('version')!r}"
    listed = md.topic_qos(doc)
    for t in doc.get("topics_with_message_count") or []:
        name = (t.get("topic_metadata") or {}).get("name")
        if name not in topics or listed.get(name) != topics[name].qos:
            return f"rosbag2 record QoS of {name}"
    return None


def _channel_problem(scan: FileScan, topics: dict[str, md.TopicInfo]) -> str | None:
    """Why the file's channels disagree with the topic records (None: they agree)."""
    per_topic = Counter(ch.topic for ch in scan.channels.values())
    for ch in scan.channels.values():
        t = topics[ch.topic]
        if per_topic[ch.topic] > 1:
            return f"{per_topic[ch.topic]} channels for {ch.topic}"
        if _channel_qos(ch) != t.qos:
            return f"channel QoS of {ch.topic} differs from the topic record"
        if ch.metadata.get("topic_type_hash", "") != t.type_hash:
            return f"channel type hash of {ch.topic} differs"
    return None


def _file_problem(scan: FileScan, topics: dict[str, md.TopicInfo]) -> str | None:
    """Why a file must be rewritten (None: complete and every record agrees)."""
    if not scan.complete:
        return f"incomplete ({scan.truncated or 'no footer'})"
    return _channel_problem(scan, topics) or _record_problem(scan, topics)


def _repairable(scan: FileScan, lay: sv.Layout, topics: dict[str, md.TopicInfo]) -> bool:
    """Only cut short: every channel agrees and no rosbag2 record yet (it is written at close)."""
    return (not scan.complete and lay.unsupported is None and "rosbag2" not in scan.metadata
            and _channel_problem(scan, topics) is None)


def _replace(path: Path, tmp: Path, backup: bool, log) -> None:
    if backup:
        orig = path.with_suffix(".mcap.orig")
        if orig.exists():   # an earlier reindex kept the original: keep that one
            log(f"{path.name}: {orig.name} exists, kept as the original")
        else:
            os.replace(path, orig)
    os.replace(tmp, path)


def _repair(path: Path, scan: FileScan, lay: sv.Layout, doc: dict, backup: bool, log) -> int:
    """The complete chunks of a cut-short file kept as written, a summary after them; returns the message count,
    read back from the new file: its records scanned again (a footer whose summary CRC matches) and its summary
    parsed by mcap's reader, which must agree."""
    tmp = path.with_suffix(".mcap.tmp")
    sv.write_repaired(path, tmp, scan, lay, [("rosbag2", {"serialized_metadata": md.serialized_record(doc)})])
    again, _ = sv.scan(tmp)
    with open(tmp, "rb") as f:
        stated = make_reader(f).get_summary().statistics.message_count
    if not again.complete or again.message_count != stated:
        raise RuntimeError(f"{path.name}: the repaired file reads back wrong (complete {again.complete}, "
                           f"{again.message_count} messages scanned, {stated} in its summary)")
    _replace(path, tmp, backup, log)
    return stated


def _rewrite(path: Path, topics: dict[str, md.TopicInfo], doc: dict, compression: str, backup: bool,
             log=print) -> int:
    """Rewrite ``path`` with one channel per topic carrying the topic record; returns the message count."""
    tmp = path.with_suffix(".mcap.tmp")
    scan = FileScan(path)
    stream = _WriteThrough(tmp)
    w = Writer(stream, compression=COMPRESSIONS[compression])
    w.start(profile="ros2", library=LIBRARY + " reindex")
    schema_ids: dict[str, int] = {}
    chan_ids: dict[str, int] = {}

    def register(topic: str) -> int:
        t = topics[topic]
        if t.type not in schema_ids:
            sch = next((s for s in scan.schemas.values() if s.name == t.type), None)
            if sch is not None:
                schema_ids[t.type] = w.register_schema(sch.name, sch.encoding, sch.data)
            else:  # schema record lost with the torn tail: the bench typestore knows the definition
                data = ts.msg_definition(t.type).encode() if ts.known_type(t.type) else b""
                schema_ids[t.type] = w.register_schema(t.type, "ros2msg" if data else "", data)
        chan_ids[topic] = w.register_channel(topic, "cdr", schema_ids[t.type], {
            "offered_qos_profiles": md.qos_yaml(t.qos), "topic_type_hash": t.type_hash})
        return chan_ids[topic]

    n = 0
    for m in iter_file(path, scan):
        cid = chan_ids.get(m.topic) or register(m.topic)
        w.add_message(cid, log_time=m.log_time_ns, data=m.data, publish_time=m.publish_time_ns, sequence=m.sequence)
        n += 1
    for ch in scan.channels.values():   # channels without messages in this file stay listed
        if ch.topic not in chan_ids:
            register(ch.topic)
    w.add_metadata("rosbag2", {"serialized_metadata": md.serialized_record(doc)})
    w.finish()
    stream.close()
    _replace(path, tmp, backup, log)
    return n


def _old_metadata(bag_dir: Path, log) -> dict | None:
    try:
        return md.read(bag_dir)
    except (yaml.YAMLError, OSError) as exc:
        log(f"{bag_dir}: metadata.yaml unreadable ({exc.__class__.__name__}); rebuilding it from the files")
        return None


def reindex(bag_dir: str | Path, compression: str | None = None, backup: bool = True, log=print,
            salvage: bool = True, gap_report: bool = True) -> dict:
    """Repair truncated files, make every record agree, rebuild metadata.yaml. Returns the new metadata.

    ``compression``: chunk compression of rewritten files (zstd|lz4|none); None keeps each file's own (that of
    its first chunk; zstd for a file without one). Given, a truncated file is rewritten in it.
    ``salvage``: repair a file that is only cut short by keeping its complete chunks (False: rewrite it).
    ``gap_report``: recompute a missing ``recording.json`` (False: leave it missing -- a recorder appending to the
    bag writes the whole bag's at its close; the step counters are the slow part of a reindex).
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise ValueError(f"bag_dir: {bag_dir} is not a directory")
    if compression is not None and compression not in COMPRESSIONS:
        raise ValueError(f"compression: {compression!r} not one of {sorted(COMPRESSIONS)}")
    files = sorted(bag_dir.glob("*.mcap"), key=lambda p: (len(p.name), p.name))
    if not files:
        raise ValueError(f"bag_dir: no .mcap file in {bag_dir}")
    old = _old_metadata(bag_dir, log)
    old_qos = md.topic_qos(old)

    # Pass 1: scan; the topic record comes from the first channel of the topic (file order).
    topics: dict[str, md.TopicInfo] = {}
    unset_qos: set[str] = set()
    scans: list[FileScan] = []
    layouts: list[sv.Layout] = []
    finfo: list[md.FileInfo] = []
    recompute_gaps = gap_report and not (bag_dir / gaps.SIDECAR_NAME).exists()
    tracker = gaps.StepTracker()
    for p in files:
        scan, fi = FileScan(p), md.FileInfo(path=p.name)
        on_message = gaps.file_feed(tracker, scan) if recompute_gaps else None
        scan, lay = sv.scan(p, on_message, scan)
        fi.count, fi.start_ns, fi.end_ns = scan.message_count, lay.start_ns, lay.end_ns
        counts = Counter()
        for cid, c in lay.counts.items():
            if cid in scan.channels:
                counts[scan.channels[cid].topic] += c
        for ch in scan.channels.values():
            typ = scan.schemas[ch.schema_id].name if ch.schema_id in scan.schemas else ""
            if ch.topic not in topics:
                topics[ch.topic] = md.TopicInfo(
                    name=ch.topic, type=typ, qos=_channel_qos(ch) or [],
                    type_hash=ch.metadata.get("topic_type_hash") or (ts.type_hash(typ) if ts.known_type(typ) else ""))
                if not topics[ch.topic].qos:
                    unset_qos.add(ch.topic)
            elif typ and topics[ch.topic].type != typ:
                raise ValueError(f"{p.name}: topic {ch.topic} has type {typ}, earlier files "
                                 f"{topics[ch.topic].type}; a bag topic has one type")
            elif ch.topic in unset_qos and _channel_qos(ch):
                topics[ch.topic].qos = _channel_qos(ch)
                unset_qos.discard(ch.topic)
        for name, c in counts.items():
            topics[name].count += c
        scans.append(scan)
        layouts.append(lay)
        finfo.append(fi)
    fallback = []
    for name in sorted(unset_qos):   # no channel of the topic has a readable QoS: flagged fallback
        topics[name].qos = old_qos.get(name) or [md.qos_profile(name in ts.TRANSIENT_LOCAL_TOPICS)]
        fallback.append(name)
        log(f"{name}: no channel has a readable offered_qos_profiles; using "
            f"{'the old metadata.yaml' if name in old_qos else 'the bench default'} (flagged)")

    custom = dict(((old or {}).get("rosbag2_bagfile_information") or {}).get("custom_data") or {})
    custom["reindexed"] = "afr_bench.bag.reindex"
    if fallback:
        custom["reindex_qos_fallback"] = ",".join(fallback)
    doc = md.build(list(topics.values()), finfo, custom)

    # Pass 2: repair the files only cut short, rewrite those whose records disagree.
    rewritten = 0
    for p, scan, lay, fi in zip(files, scans, layouts, finfo):
        why = _file_problem(scan, topics)
        if why is None:
            continue
        if salvage and compression is None and _repairable(scan, lay, topics):
            log(f"{p.name}: {why}; repairing: {fi.count} messages in {len(lay.chunks)} complete chunks kept as "
                f"written, a summary added")
            n = _repair(p, scan, lay, doc, backup, log)
        else:
            comp = compression or _COMPRESSION_NAMES.get(scan.compression or "zstd", "zstd")
            log(f"{p.name}: {why}; rewriting {fi.count} messages ({comp})")
            n = _rewrite(p, topics, doc, comp, backup, log)
        if n != fi.count:   # pass 2 read the same complete chunks as pass 1: anything else is a bug
            raise RuntimeError(f"{p.name}: wrote {n} messages, scanned {fi.count}")
        rewritten += 1
    md.write(bag_dir, doc)
    if recompute_gaps:
        rep = tracker.report()
        rep["recovered"] = True
        gaps.write_sidecar(bag_dir, rep)
    log(f"{bag_dir}: metadata.yaml rebuilt: {sum(f.count for f in finfo)} messages in {len(finfo)} file(s), "
        f"{len(topics)} topic(s), {rewritten} file(s) rewritten")
    return doc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="afr-bench reindex", description=(
        "Restore a bag: repair truncated .mcap files, make channel QoS, metadata records and metadata.yaml "
        "agree, rebuild metadata.yaml."))
    ap.add_argument("bag", help="bag directory (contains the .mcap files)")
    ap.add_argument("--compression", choices=sorted(COMPRESSIONS), default=None,
                    help="chunk compression for rewritten files (default: as the file; zstd if unknown)")
    ap.add_argument("--no-backup", action="store_true", help="do not keep rewritten originals as .mcap.orig")
    ap.add_argument("--rewrite", action="store_true",
                    help="rewrite a truncated file message by message instead of keeping its complete chunks")
    ap.add_argument("--no-gap-report", action="store_true",
                    help="do not recompute a missing recording.json (a recorder appending later writes it)")
    a = ap.parse_args(argv)
    try:
        reindex(a.bag, a.compression, backup=not a.no_backup, salvage=not a.rewrite, gap_report=not a.no_gap_report)
    except ValueError as exc:
        print(f"reindex: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
