"""``afr-bench reindex``: restore a bag after a crash (like ``ros2 bag reindex``, plus MCAP repair).

For each .mcap file of the bag directory:
- closed properly (footer present): read for its statistics only;
- truncated (recorder killed): the messages of every complete chunk are rewritten into a new, complete MCAP
  file (same schemas, channels, times and sequence numbers; summary and indexes added); the damaged original
  is kept as ``<file>.mcap.orig`` unless ``--no-backup``. The partly written last chunk is lost -- at most
  the recorder's flush interval of data.
Then ``metadata.yaml`` is rebuilt from the files (topic types, QoS and type hashes from the channel metadata,
message counts, times), and the step-gap sidecar ``recording.json`` is recomputed from the recorded step
counters (marked ``"recovered": true``) if it is missing.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import yaml
from mcap.writer import Writer

from . import gaps
from . import metadata as md
from . import typestore as ts
from .reader import FileScan, iter_file
from .writer import COMPRESSIONS, LIBRARY, _WriteThrough


def _qos_from_channel(ch) -> list[dict]:
    try:
        q = yaml.safe_load(ch.metadata.get("offered_qos_profiles", "")) or []
        return q if isinstance(q, list) else []
    except yaml.YAMLError:
        return []


def _rewrite(path: Path, compression: str, backup: bool) -> FileScan:
    """Rewrite a truncated file into a complete one; returns the scan of the complete data."""
    tmp = path.with_suffix(".mcap.tmp")
    scan = FileScan(path)
    stream = _WriteThrough(tmp)
    w = Writer(stream, compression=COMPRESSIONS[compression])
    w.start(profile="ros2", library=LIBRARY + " reindex")
    schema_map: dict[int, int] = {}
    chan_map: dict[int, int] = {}
    for m in iter_file(path, scan):
        # Register lazily: the scan has seen the schema/channel records before their first message.
        for cid, ch in scan.channels.items():
            if cid not in chan_map:
                sch = scan.schemas.get(ch.schema_id)
                if sch is not None and sch.id not in schema_map:
                    schema_map[sch.id] = w.register_schema(sch.name, sch.encoding, sch.data)
                chan_map[cid] = w.register_channel(ch.topic, ch.message_encoding,
                                                   schema_map.get(ch.schema_id, 0), dict(ch.metadata))
        cid = next(c for c, ch in scan.channels.items() if ch.topic == m.topic)
        w.add_message(chan_map[cid], log_time=m.log_time_ns, data=m.data, publish_time=m.publish_time_ns,
                      sequence=m.sequence)
    w.finish()
    stream.close()
    if backup:
        os.replace(path, path.with_suffix(".mcap.orig"))
    os.replace(tmp, path)
    return scan


def reindex(bag_dir: str | Path, compression: str = "zstd", backup: bool = True, log=print) -> dict:
    """Repair truncated files and rebuild metadata.yaml. Returns the new metadata document."""
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise ValueError(f"bag_dir: {bag_dir} is not a directory")
    files = sorted(bag_dir.glob("*.mcap"), key=lambda p: (len(p.name), p.name))
    if not files:
        raise ValueError(f"bag_dir: no .mcap file in {bag_dir}")
    topics: dict[str, md.TopicInfo] = {}
    finfo: list[md.FileInfo] = []
    tracker = gaps.StepTracker()
    for p in files:
        probe = FileScan(p)
        for _ in iter_file(p, probe):
            pass
        if not probe.complete:
            log(f"{p.name}: incomplete ({probe.truncated or 'no footer'}), rewriting "
                f"{probe.message_count} messages from complete chunks")
            _rewrite(p, compression, backup)
        fi = md.FileInfo(path=p.name)
        scan = FileScan(p)
        for m in iter_file(p, scan):
            if fi.count == 0:
                fi.start_ns = fi.end_ns = m.log_time_ns
            fi.start_ns = min(fi.start_ns, m.log_time_ns)
            fi.end_ns = max(fi.end_ns, m.log_time_ns)
            fi.count += 1
            if m.topic not in topics:
                ch = next(c for c in scan.channels.values() if c.topic == m.topic)
                topics[m.topic] = md.TopicInfo(
                    name=m.topic, type=m.typename,
                    type_hash=ch.metadata.get("topic_type_hash") or (
                        ts.type_hash(m.typename) if ts.known_type(m.typename) else ""),
                    qos=_qos_from_channel(ch) or [md.qos_profile(m.topic in ts.TRANSIENT_LOCAL_TOPICS)])
            topics[m.topic].count += 1
            tracker.add(m.topic, ts.step_of(m.typename, m.data) if ts.known_type(m.typename) else None)
        # Topics declared but never written still belong in the metadata (rosbag2 lists them with count 0).
        for ch in scan.channels.values():
            if ch.topic not in topics and ch.schema_id in scan.schemas:
                typ = scan.schemas[ch.schema_id].name
                topics[ch.topic] = md.TopicInfo(name=ch.topic, type=typ,
                                                type_hash=ch.metadata.get("topic_type_hash", ""),
                                                qos=_qos_from_channel(ch) or [md.qos_profile()])
        finfo.append(fi)
    doc = md.build(list(topics.values()), finfo, {"reindexed": "afr_bench.bag.reindex"})
    md.write(bag_dir, doc)
    if not (bag_dir / gaps.SIDECAR_NAME).exists():
        rep = tracker.report()
        rep["recovered"] = True
        gaps.write_sidecar(bag_dir, rep)
    log(f"{bag_dir}: metadata.yaml rebuilt: {sum(f.count for f in finfo)} messages in {len(finfo)} file(s), "
        f"{len(topics)} topic(s)")
    return doc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="afr-bench reindex", description=(
        "Restore a crashed bag: repair truncated .mcap files and rebuild metadata.yaml."))
    ap.add_argument("bag", help="bag directory (contains the .mcap files)")
    ap.add_argument("--compression", choices=sorted(COMPRESSIONS), default="zstd",
                    help="chunk compression for rewritten files (default zstd)")
    ap.add_argument("--no-backup", action="store_true", help="do not keep damaged originals as .mcap.orig")
    a = ap.parse_args(argv)
    try:
        reindex(a.bag, a.compression, backup=not a.no_backup)
    except ValueError as exc:
        print(f"reindex: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
