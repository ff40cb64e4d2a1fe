"""Samples the recorder already has, so a sample delivered twice is written once (ROS-free).

A transient-local writer hands its history (up to 2000 samples) to every reader that matches it late: the
recorder's catch-up reader (``catch_up``) gets samples again that the volatile reader took, a restarted recorder
appending to a bag gets samples the crashed part holds, and a standby controller's writer still holds what it
published while it was active. A sample is identified by its topic, its source timestamp (set once by the writer,
kept through the history) and its payload; a plant re-publishing step k writes a new sample (a new timestamp).
- The keys of the samples recorded in the last ``window_ns`` of source time (per topic, behind the newest) are
  remembered. A sample of this session older than that window was recorded when it was live (the recorder was
  running and matched), so it is dropped without a key: that bounds the memory by time, not by a count a
  history could exceed.
- Appending to a bag: each topic's newest source time in the bag, and the keys of its last ``window_ns`` (the
  bag's tail, read through the chunk index), are loaded. A sample older than that window is in the bag; one inside
  it is looked up by key. A publisher restarted shortly before the recorder's crash may have had history still
  on its way (the catch-up reader was open); those samples are inside the window and are not in the keys, so
  they are written. Topics given in ``exact_topics`` (latched, event topics: no catch-up reader; their history
  is old events) use the bag's newest source time as the floor.
"""
from __future__ import annotations

import time
from collections import deque
from pathlib import Path
from typing import Iterable

KEY_WINDOW_NS = 10_000_000_000   # 10 s of source time: a catch-up's history arrives within ~1-4 s of its samples


class SeenSamples:
    """Per topic, the keys (source time [ns], payload hash) recorded within ``window_ns`` of the newest."""

    def __init__(self, window_ns: int = KEY_WINDOW_NS, session_start_ns: int | None = None) -> None:
        if window_ns <= 0:
            raise ValueError(f"window_ns: must be > 0, got {window_ns}")
        self.window_ns = int(window_ns)
        self.session_start_ns = time.time_ns() if session_start_ns is None else int(session_start_ns)
        self._order: dict[str, deque] = {}       # (source time, key) in arrival order
        self._keys: dict[str, set] = {}
        self.newest_ns: dict[str, int] = {}      # newest source time recorded (bag tail included)
        self.floor_ns: dict[str, int] = {}       # appended bag: at or before this, in the bag without a key
        self.bag_newest_ns: dict[str, int] = {}  # appended bag: its newest source time per topic
        self.dropped = 0            # every sample not written again
        self.dropped_in_bag = 0     # of those, the ones the bag appended to holds

    def _drop(self, topic: str, pub: int) -> bool:
        self.dropped += 1
        if pub <= self.bag_newest_ns.get(topic, -1):
            self.dropped_in_bag += 1
        return False

    def add(self, topic: str, publish_time_ns: int, data: bytes) -> bool:
        """Remember a sample; False (and counted in ``dropped``) if it was recorded already."""
        pub = int(publish_time_ns)
        floor = self.floor_ns.get(topic)
        if floor is not None and pub <= floor:
            return self._drop(topic, pub)
        newest = self.newest_ns.get(topic)
        if newest is not None and self.session_start_ns <= pub < newest - self.window_ns:
            return self._drop(topic, pub)   # published while this recorder ran, long behind: recorded then
        key = (pub, hash(bytes(data)))
        keys = self._keys.get(topic)
        if keys is None:
            keys = self._keys[topic] = set()
            self._order[topic] = deque()
        if key in keys:
            return self._drop(topic, pub)
        self._remember(topic, key)
        return True

    def _remember(self, topic: str, key: tuple) -> None:
        keys, order = self._keys.setdefault(topic, set()), self._order.setdefault(topic, deque())
        keys.add(key)
        order.append(key)
        newest = max(self.newest_ns.get(topic, key[0]), key[0])
        self.newest_ns[topic] = newest
        while order and order[0][0] < newest - self.window_ns:
            keys.discard(order.popleft())

    def load_bag_tail(self, files: Iterable[Path], exact_topics=frozenset()) -> dict[str, int]:
        """Appending to ``files`` (the bag, in order): per topic its newest source time, and the keys of its
        last ``window_ns``; returns the newest source time per topic."""
        files = list(files)
        for path in reversed(files):
            for topic, pub_ns in newest_publish_times(path).items():
                self.bag_newest_ns.setdefault(topic, pub_ns)   # the newest file that has the topic decides
        windowed = {t: n - self.window_ns for t, n in self.bag_newest_ns.items() if t not in exact_topics}
        for t, n in self.bag_newest_ns.items():
            self.floor_ns[t] = n if t not in windowed else windowed[t]
        if windowed:
            since = min(windowed.values())
            for path in reversed(files):
                for topic, pub_ns, data, _log_ns in _messages_since(path, since):
                    if topic in windowed and pub_ns > windowed[topic]:
                        self._remember(topic, (int(pub_ns), hash(bytes(data))))
                if _file_starts_before(path, since):
                    break
        return dict(self.bag_newest_ns)


def _summary(reader):
    """The file's summary, or None (a file truncated by a crash has no footer to find it from)."""
    from mcap.exceptions import McapError
    try:
        return reader.get_summary()
    except McapError:
        return None


def _file_starts_before(path: Path, t_ns: int) -> bool:
    """Whether ``path`` holds messages logged before ``t_ns`` (then earlier files are older still)."""
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        summary = _summary(make_reader(f))
    if summary is None or summary.statistics is None:
        return True
    return summary.statistics.message_start_time < t_ns


def _messages_since(path: Path, since_ns: int):
    """(topic, publish time, data, log time) of the messages of one file logged at or after ``since_ns`` (log
    time is the receive time, never before the source time on one host's clock)."""
    from mcap.reader import make_reader

    from .reader import iter_file
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = _summary(reader)
        if summary is None or not summary.chunk_indexes:
            for m in iter_file(path):
                if m.log_time_ns >= since_ns:
                    yield m.topic, m.publish_time_ns, m.data, m.log_time_ns
            return
        for _, ch, msg in reader.iter_messages(starting_at=since_ns, log_time_order=False):
            yield ch.topic, msg.publish_time, msg.data, msg.log_time


def newest_publish_times(path: Path) -> dict[str, int]:
    """The newest publish time [ns] of each topic of one MCAP file (the last chunk that holds the topic)."""
    from mcap.reader import make_reader

    from .reader import iter_file

    out: dict[str, int] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = _summary(reader)
        if summary is None or not summary.chunk_indexes:   # not indexed: one pass forward
            for m in iter_file(path):
                out[m.topic] = max(out.get(m.topic, m.publish_time_ns), m.publish_time_ns)
            return out
        chunks = sorted(summary.chunk_indexes, key=lambda c: c.message_end_time)
        by_chunk: dict[int, list] = {}   # the last chunk of each channel -> its channels (mostly one chunk)
        for channel in summary.channels.values():
            i = next((i for i in range(len(chunks) - 1, -1, -1) if channel.id in chunks[i].message_index_offsets),
                     None)
            if i is not None:
                by_chunk.setdefault(i, []).append(channel)
        for i, channels in by_chunk.items():
            ids = {c.id for c in channels}
            # every message of those channels logged in that chunk's span (publish order is not log order)
            for _, ch, msg in reader.iter_messages(topics=sorted({c.topic for c in channels}),
                                                   starting_at=chunks[i].message_start_time,
                                                   ending_at=chunks[i].message_end_time):
                if ch.id in ids:
                    out[ch.topic] = max(out.get(ch.topic, msg.publish_time), msg.publish_time)
    return out
