"""ROS-free rosbag2/MCAP bag writer: serialized CDR messages in, a rosbag2 Jazzy bag directory out.

``<bag>/metadata.yaml`` + ``<bag>/<bag>_<i>.mcap`` (rosbag2's naming). Each MCAP file has the ``ros2``
profile, one Schema per type (encoding ``ros2msg``, the full definition text), one Channel per topic (message
encoding ``cdr``, metadata ``offered_qos_profiles`` and ``topic_type_hash`` as rosbag2 Jazzy writes them),
chunked messages with message indexes, and at close a summary (statistics, chunk indexes) plus a
``rosbag2`` metadata record carrying the serialized bag metadata (as rosbag2's MCAP plugin does).

Crash safety: every record the MCAP writer emits is written straight through to the OS (no user-space
buffer), and the open chunk is closed at least every ``flush_interval_s`` of wall time. After a SIGKILL the
file therefore ends at (or within) the last complete chunk; ``reindex`` turns it back into a complete bag.

Splitting: a new file is started when the current one spans ``max_duration_s`` of log time or reaches
``max_bytes`` (checked at chunk boundaries, like rosbag2's ``--max-bag-size``).
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, Writer

from . import metadata as md
from . import typestore as ts

COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
LIBRARY = "afr_bench.bag (mcap-python)"


class _WriteThrough:
    """File wrapper whose every write reaches the OS immediately (SIGKILL loses no written record)."""

    def __init__(self, path: Path) -> None:
        self._f = open(path, "wb", buffering=0)
        self._pos = 0

    def write(self, data) -> int:
        mv = memoryview(data)
        while mv:
            n = self._f.write(mv)
            mv = mv[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def fsync(self) -> None:
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


@dataclass(frozen=True)
class WriterOptions:
    compression: str = "zstd"           # zstd | lz4 | none (chunk compression)
    chunk_size_bytes: int = 1024 * 1024
    flush_interval_s: float = 1.0       # wall time after which an open chunk is closed (crash window)
    max_duration_s: float = 0.0         # split: 0 = never
    max_bytes: int = 0                  # split: 0 = never

    def __post_init__(self) -> None:
        if self.compression not in COMPRESSIONS:
            raise ValueError(f"compression: {self.compression!r} not one of {sorted(COMPRESSIONS)}")
        if self.chunk_size_bytes <= 0:
            raise ValueError(f"chunk_size_bytes: must be > 0, got {self.chunk_size_bytes}")
        if self.flush_interval_s < 0 or self.max_duration_s < 0 or self.max_bytes < 0:
            raise ValueError("flush_interval_s/max_duration_s/max_bytes: must be >= 0")


class BagWriter:
    """Write serialized messages into a new rosbag2 MCAP bag directory.

    >>> w = BagWriter("bags/run1"); w.add_topic("/engine/state", "afr_hil_msgs/msg/EngineState")
    >>> w.write("/engine/state", cdr_bytes, log_time_ns); w.close()
    """

    def __init__(self, bag_dir: str | Path, options: WriterOptions | None = None,
                 custom_data: dict[str, str] | None = None) -> None:
        self.dir = Path(bag_dir)
        if self.dir.exists() and any(self.dir.iterdir()):
            raise ValueError(f"bag_dir: {self.dir} exists and is not empty")
        self.dir.mkdir(parents=True, exist_ok=True)
        self.opt = options or WriterOptions()
        self.custom_data = dict(custom_data or {})
        self.topics: dict[str, md.TopicInfo] = {}
        self.files: list[md.FileInfo] = []
        self._mcap: Writer | None = None
        self._stream: _WriteThrough | None = None
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self._last_flush = time.monotonic()
        self._closed = False
        self._open_file()

    # ------------------------------------------------------------------ files
    def _open_file(self) -> None:
        name = f"{self.dir.name}_{len(self.files)}.mcap"
        self._stream = _WriteThrough(self.dir / name)
        self._mcap = Writer(self._stream, chunk_size=self.opt.chunk_size_bytes,
                            compression=COMPRESSIONS[self.opt.compression])
        self._mcap.start(profile="ros2", library=LIBRARY)
        self.files.append(md.FileInfo(path=name))
        self._schema_ids.clear()
        self._channel_ids.clear()
        for t in self.topics.values():
            self._register(t)

    def _close_file(self) -> None:
        assert self._mcap is not None and self._stream is not None
        # rosbag2's MCAP plugin stores the bag metadata in a "rosbag2" metadata record at close.
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": md.dump(self._doc()), "ROS_DISTRO": md.ROS_DISTRO})
        self._mcap.finish()
        self._stream.close()
        self._mcap = None
        self._stream = None

    def _register(self, t: md.TopicInfo) -> None:
        assert self._mcap is not None
        if t.type not in self._schema_ids:
            self._schema_ids[t.type] = self._mcap.register_schema(
                name=t.type, encoding="ros2msg", data=ts.msg_definition(t.type).encode("utf-8"))
        self._channel_ids[t.name] = self._mcap.register_channel(
            topic=t.name, message_encoding="cdr", schema_id=self._schema_ids[t.type],
            metadata={"offered_qos_profiles": md.qos_yaml(t.qos), "topic_type_hash": t.type_hash})

    def _doc(self) -> dict:
        return md.build(list(self.topics.values()), self.files, self.custom_data)

    # ------------------------------------------------------------------- API
    def add_topic(self, name: str, typename: str, qos: list[dict] | None = None) -> None:
        """Declare a topic (before its first message). ``typename`` must be known to the bench typestore."""
        if name in self.topics:
            return
        if not ts.known_type(typename):
            raise ValueError(f"typename: {typename!r} is not in the bench typestore")
        t = md.TopicInfo(name=name, type=typename, type_hash=ts.type_hash(typename),
                         qos=qos or [md.qos_profile(name in ts.TRANSIENT_LOCAL_TOPICS)])
        self.topics[name] = t
        self._seq[name] = 0
        self._register(t)

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one serialized message (CDR incl. encapsulation header)."""
        if self._closed:
            raise ValueError("write: bag already closed")
        if topic not in self.topics:
            raise ValueError(f"topic: {topic!r} not declared with add_topic")
        self._maybe_split(log_time_ns)
        f = self.files[-1]
        if f.count == 0:
            f.start_ns = f.end_ns = log_time_ns
        f.start_ns = min(f.start_ns, log_time_ns)
        f.end_ns = max(f.end_ns, log_time_ns)
        f.count += 1
        self.topics[topic].count += 1
        self._mcap.add_message(self._channel_ids[topic], log_time=int(log_time_ns), data=bytes(data),
                               publish_time=int(publish_time_ns if publish_time_ns is not None else log_time_ns),
                               sequence=self._seq[topic] & 0xFFFFFFFF)
        self._seq[topic] += 1
        self.tick()

    def tick(self) -> None:
        """Close the open chunk if it is older than ``flush_interval_s`` (call periodically when idle too)."""
        if self._mcap is None or self.opt.flush_interval_s <= 0:
            return
        now = time.monotonic()
        if now - self._last_flush >= self.opt.flush_interval_s:
            self._mcap.flush()
            self._last_flush = now

    def _maybe_split(self, log_time_ns: int) -> None:
        f = self.files[-1]
        if f.count == 0:
            return
        by_time = self.opt.max_duration_s > 0 and (log_time_ns - f.start_ns) >= self.opt.max_duration_s * 1e9
        by_size = self.opt.max_bytes > 0 and self._stream.tell() >= self.opt.max_bytes
        if by_time or by_size:
            self._close_file()
            md.write(self.dir, self._doc())  # keep metadata.yaml current at every split
            self._open_file()

    def close(self) -> Path:
        """Finish the current file and write metadata.yaml. Returns the metadata path."""
        if self._closed:
            return self.dir / "metadata.yaml"
        self._close_file()
        self._closed = True
        return md.write(self.dir, self._doc())

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
