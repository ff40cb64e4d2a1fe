"""Fast scan and repair of one MCAP file by its records' layout (``reindex``'s pass 1 and its repair of a file a
SIGKILL cut short).

``scan`` walks the data section record by record: chunks are decompressed (CRC checked) and their inner records
walked for schemas, channels and each message's channel and log time, without building message objects. A file
the recorder's kill left unfinished ends in a torn record; the scan stops at the end of the last complete one
(``Layout.cut``) -- everything before it was written whole (the writer writes through, in order).

``write_repaired`` copies the file's first ``cut`` bytes as they are (chunks stay compressed, message indexes
kept), then appends the metadata records, DataEnd and a summary (schemas, channels, statistics, chunk and
metadata indexes, summary offsets, footer) built from the scan. Rewriting every message through mcap's Writer did
the same in 88 s for the chaos run's 783-s bag (705 530 messages); this takes a few seconds (bench/reindex_bench.py).
Hand-written because mcap's Writer cannot take chunks that are already built.
"""
from __future__ import annotations

import io
import struct
import zlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, MessageIndex, Metadata, MetadataIndex, Schema,
                          Statistics, SummaryOffset)
from mcap.stream_reader import get_chunk_data_stream

from .reader import FileScan

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
_REC = struct.Struct("<BQ")            # opcode, content length
_CHUNK_HEAD = struct.Struct("<QQQI")   # message start, end, uncompressed size, uncompressed CRC
_MSG_HEAD = struct.Struct("<HIQQ")     # channel id, sequence, log time, publish time
FOOTER_LEN = 9 + 20


@dataclass
class ChunkInfo:
    offset: int                         # of the Chunk record in the file
    length: int                         # of the Chunk record (opcode and length included)
    start_ns: int
    end_ns: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    messages: int = 0
    channels: set[int] = field(default_factory=set)          # channels with messages in the chunk
    index_offsets: dict[int, int] = field(default_factory=dict)   # channel -> its MessageIndex record
    index_length: int = 0               # bytes of the MessageIndex records after the chunk


@dataclass
class Layout:
    """Where the file's complete data ends and what it holds (channel ids as in the file)."""

    cut: int = 0                        # bytes of complete records from the start (magic included)
    chunks: list[ChunkInfo] = field(default_factory=list)
    counts: Counter = field(default_factory=Counter)         # channel id -> messages
    start_ns: int = 0
    end_ns: int = 0
    metadata: list[tuple[int, int, str]] = field(default_factory=list)   # (offset, length, name) in the data
    orphans: int = 0                    # messages on a channel without a Channel record before them (not counted)
    unsupported: str | None = None      # why write_repaired cannot use this layout (None: it can)


def _decompress(compression: str, data: bytes, size: int, crc: int = 0) -> bytes:
    """A chunk's records, decompressed by mcap (zstd, lz4 or none) and checked against ``crc`` (0: none)."""
    stream, n = get_chunk_data_stream(Chunk(compression=compression, data=data, message_end_time=0,
                                            message_start_time=0, uncompressed_crc=crc, uncompressed_size=size),
                                      validate_crc=True)
    return stream.read(n) if n else b""


def _read(cls, content: bytes):
    return cls.read(ReadDataStream(io.BytesIO(content)))


def scan(path: Path, on_message: Callable[[int, int, memoryview], None] | None = None,
         fs: FileScan | None = None) -> tuple[FileScan, Layout]:
    """Scan ``path`` into ``fs`` (a new FileScan if None; its channels are known to ``on_message`` as they are
    read); ``on_message(channel_id, log_time_ns, data)`` is called for every message in file order (data: the
    CDR bytes, valid during the call)."""
    buf = Path(path).read_bytes()
    fs, lay = fs if fs is not None else FileScan(Path(path)), Layout()
    if buf[:8] != MAGIC:
        fs.truncated = "no MCAP magic"
        lay.unsupported = "no MCAP magic"
        return fs, lay
    pos, size = 8, len(buf)
    lay.cut = 8
    current: ChunkInfo | None = None
    header = False
    while True:
        if pos + 9 > size:
            if pos < size:
                fs.truncated = f"torn record header at byte {pos}"
            elif not fs.complete:
                fs.truncated = f"ends at byte {pos} without a footer"
            break
        op, ln = _REC.unpack_from(buf, pos)
        end = pos + 9 + ln
        if end > size:
            fs.truncated = f"torn record (opcode 0x{op:02x}, {ln} bytes) at byte {pos}"
            break
        body = memoryview(buf)[pos + 9:end]
        try:
            if op == Opcode.CHUNK:
                current = _chunk(pos, end, body, fs, lay, on_message)
            elif op == Opcode.MESSAGE_INDEX:
                (cid,) = struct.unpack_from("<H", body, 0)
                if current is not None and pos == current.offset + current.length + current.index_length:
                    current.index_offsets[cid] = pos
                    current.index_length += end - pos
            elif op == Opcode.SCHEMA:
                sch = _read(Schema, bytes(body))
                fs.schemas[sch.id] = sch
            elif op == Opcode.CHANNEL:
                c = _read(Channel, bytes(body))
                fs.channels[c.id] = c
            elif op == Opcode.METADATA:
                m = _read(Metadata, bytes(body))
                fs.metadata[m.name] = dict(m.metadata)
                lay.metadata.append((pos, end - pos, m.name))
            elif op == Opcode.MESSAGE:         # outside a chunk: counted, but not a layout write_repaired keeps
                _message(fs, lay, None, body, 0, len(body), on_message)
                lay.unsupported = lay.unsupported or f"a message outside a chunk at byte {pos}"
            elif op == Opcode.DATA_END:
                fs.complete = _has_footer(buf)
                break                           # the data section ends here; lay.cut stays before DataEnd
            elif op == Opcode.HEADER and pos == 8:
                header = True
            else:
                lay.unsupported = lay.unsupported or f"record opcode 0x{op:02x} at byte {pos} in the data section"
        except Exception as exc:   # CRC mismatch, corrupt compression, a record shorter than its fields: the
            fs.truncated = (f"record opcode 0x{op:02x} at byte {pos}: "   # data ends before this record
                            f"{type(exc).__name__}: {exc}")
            break
        pos = end
        lay.cut = end
    if not header:
        lay.unsupported = lay.unsupported or "no Header record"
    last = lay.chunks[-1] if lay.chunks else None
    if last is not None and last.channels - set(last.index_offsets) and \
            lay.cut > last.offset + last.length + last.index_length:
        lay.unsupported = lay.unsupported or "records after a chunk whose message indexes are missing"
    if lay.orphans:
        lay.unsupported = lay.unsupported or f"{lay.orphans} message(s) on a channel without a Channel record"
    fs.message_count = sum(lay.counts.values())
    fs.compression = lay.chunks[0].compression if lay.chunks else None
    return fs, lay


def _has_footer(buf: bytes) -> bool:
    """A Footer before the closing magic whose summary CRC (when it has one) matches the summary."""
    f = len(buf) - 8 - FOOTER_LEN
    if f < 8 or buf[-8:] != MAGIC or buf[f] != Opcode.FOOTER:
        return False
    summary_start, _offsets, crc = struct.unpack_from("<QQI", buf, f + 9)
    if crc == 0 or summary_start == 0:
        return True
    return summary_start <= f and zlib.crc32(buf[summary_start:f + 9 + 16]) == crc


def _open_chunk(body) -> tuple[int, int, str, int, bytes]:
    """A Chunk record's content: (message start, end [ns], compression, compressed size, its records)."""
    start_ns, end_ns, usize, ucrc = _CHUNK_HEAD.unpack_from(body, 0)
    (clen,) = struct.unpack_from("<I", body, 28)
    compression = bytes(body[32:32 + clen]).decode()
    (dlen,) = struct.unpack_from("<Q", body, 32 + clen)
    d0 = 40 + clen
    data = _decompress(compression, bytes(body[d0:d0 + dlen]), usize, ucrc)
    if len(data) != usize:
        raise ValueError(f"decompressed {len(data)} bytes, the chunk says {usize} ({compression!r})")
    return start_ns, end_ns, compression, dlen, data


def _chunk(pos, end, body, fs: FileScan, lay: Layout, on_message) -> ChunkInfo:
    start_ns, end_ns, compression, dlen, data = _open_chunk(body)
    info = ChunkInfo(pos, end - pos, start_ns, end_ns, compression, dlen, len(data))
    view, p, n = memoryview(data), 0, len(data)
    while p + 9 <= n:
        op, ln = _REC.unpack_from(data, p)
        q = p + 9 + ln
        if q > n:
            raise ValueError(f"record past the chunk's end at {p}")
        if op == Opcode.MESSAGE:
            _message(fs, lay, info, view, p + 9, q, on_message)
        elif op == Opcode.SCHEMA:
            s = _read(Schema, data[p + 9:q])
            fs.schemas[s.id] = s
        elif op == Opcode.CHANNEL:
            c = _read(Channel, data[p + 9:q])
            fs.channels[c.id] = c
        p = q
    lay.chunks.append(info)
    return info


def _message(fs: FileScan, lay: Layout, chunk: ChunkInfo | None, buf, start: int, end: int, on_message) -> None:
    """One Message record's content at buf[start:end]: counted, its time range kept, passed on. A message on a
    channel not yet defined is passed over (as mcap's stream reader does) and counted as an orphan."""
    cid, _seq, log_ns, _pub = _MSG_HEAD.unpack_from(buf, start)
    if cid not in fs.channels:
        lay.orphans += 1
        return
    if not lay.counts:
        lay.start_ns = lay.end_ns = log_ns
    lay.counts[cid] += 1
    if chunk is not None:
        chunk.messages += 1
        chunk.channels.add(cid)
    if log_ns < lay.start_ns:
        lay.start_ns = log_ns
    if log_ns > lay.end_ns:
        lay.end_ns = log_ns
    if on_message is not None:
        on_message(cid, log_ns, buf[start + 22:end])


def _message_indexes(raw: bytes, c: ChunkInfo) -> bytes:
    """MessageIndex records for chunk ``c`` (one per channel: log time, offset of the record in the chunk's
    uncompressed records), as mcap's Writer puts after a chunk; sets ``c.index_offsets``/``index_length``."""
    data = _open_chunk(memoryview(raw)[c.offset + 9:c.offset + c.length])[4]
    entries: dict[int, list[tuple[int, int]]] = {}
    p = 0
    while p + 9 <= len(data):
        op, ln = _REC.unpack_from(data, p)
        if op == Opcode.MESSAGE:
            cid, _seq, log_ns, _pub = _MSG_HEAD.unpack_from(data, p + 9)
            entries.setdefault(cid, []).append((log_ns, p))
        p += 9 + ln
    b, start = RecordBuilder(), c.offset + c.length
    c.index_offsets = {}
    for cid, recs in entries.items():
        c.index_offsets[cid] = start + b.count
        MessageIndex(channel_id=cid, records=recs).write(b)
    out = b.end()
    c.index_length = len(out)
    return out


def write_repaired(src: Path, dst: Path, fs: FileScan, lay: Layout, metadata: list[tuple[str, dict]]) -> int:
    """Write ``dst``: the first ``lay.cut`` bytes of ``src`` and a summary; ``metadata`` records (name, dict) are
    added to the data section. Returns the message count. ``lay.unsupported`` must be None."""
    if lay.unsupported is not None:
        raise ValueError(f"{src.name}: cannot repair by layout: {lay.unsupported}")
    names = {m[2] for m in lay.metadata}
    if any(name in names for name, _ in metadata):
        raise ValueError(f"{src.name}: already holds a metadata record of that name")
    raw = Path(src).read_bytes()[:lay.cut]
    if lay.chunks and lay.chunks[-1].channels - set(lay.chunks[-1].index_offsets):
        # the last chunk's message indexes were cut off: written anew (rosbags reads a chunk by them)
        last = lay.chunks[-1]
        if lay.cut > last.offset + last.length + last.index_length:
            raise ValueError(f"{src.name}: records after a chunk without its message indexes")
        raw = raw[:last.offset + last.length] + _message_indexes(raw, last)
    crc = zlib.crc32(raw)
    meta_index = [MetadataIndex(offset=o, length=n, name=name) for o, n, name in lay.metadata]
    tail = RecordBuilder()
    for name, doc in metadata:
        start = len(raw) + tail.count
        Metadata(name=name, metadata=doc).write(tail)
        meta_index.append(MetadataIndex(offset=start, length=len(raw) + tail.count - start, name=name))
    tail_bytes = tail.end()
    crc = zlib.crc32(tail_bytes, crc)
    end = RecordBuilder()
    DataEnd(crc).write(end)
    data_end = end.end()

    summary_start = len(raw) + len(tail_bytes) + len(data_end)
    sb, offsets = RecordBuilder(), []

    def group(opcode, records):
        g0 = sb.count
        for r in records:
            r.write(sb)
        offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + g0,
                                     group_length=sb.count - g0))

    group(Opcode.SCHEMA, fs.schemas.values())
    group(Opcode.CHANNEL, fs.channels.values())
    group(Opcode.STATISTICS, [Statistics(
        message_count=sum(lay.counts.values()), schema_count=len(fs.schemas), channel_count=len(fs.channels),
        attachment_count=0, metadata_count=len(meta_index), chunk_count=len(lay.chunks),
        message_start_time=lay.start_ns, message_end_time=lay.end_ns,
        channel_message_counts=dict(sorted(lay.counts.items())))])
    group(Opcode.CHUNK_INDEX, [ChunkIndex(
        message_start_time=c.start_ns, message_end_time=c.end_ns, chunk_start_offset=c.offset,
        chunk_length=c.length, message_index_offsets=c.index_offsets, message_index_length=c.index_length,
        compression=c.compression, compressed_size=c.compressed_size, uncompressed_size=c.uncompressed_size)
        for c in lay.chunks])
    group(Opcode.METADATA_INDEX, meta_index)
    offset_start = summary_start + sb.count
    for o in offsets:
        o.write(sb)
    summary = sb.end()
    footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start)
    summary_crc = zlib.crc32(footer_head, zlib.crc32(summary))
    with open(dst, "wb") as f:
        for part in (raw, tail_bytes, data_end, summary, footer_head, struct.pack("<I", summary_crc), MAGIC):
            f.write(part)
        f.flush()
    return sum(lay.counts.values())
