"""ROS-free playback logic: original timing, rate, loop, start offset, /clock; lockstep command tables.

Timed playback: with the bag start ``B0`` (first log time + ``start_offset_s``) and the wall start ``W0``, the
message logged at ``t`` is published at ``W0 + (t - B0) / rate``. Loop ``n`` (0-based) replays the same schedule
shifted by ``n`` bag spans (last - B0) divided by the rate, so a looped bag keeps a constant message period
except at the seam. The published bag time ("/clock") at wall ``w`` is ``B0 + (w - W0) * rate`` (+ the loop
shift), ticking at ``clock_hz`` of wall time.

Lockstep: ``CommandTable`` maps a step k to the recorded serialized command of step k; the player answers the
plant's step k with exactly those bytes. Steps outside the recording are answered with the nearest earlier
command re-stamped with step k ("hold", counted) or not at all ("stop").
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Iterable, Iterator

from . import typestore as ts
from .reader import BagMessage, read_messages


@dataclass
class PlaybackStats:
    published: int = 0
    loops: int = 0
    clock_ticks: int = 0
    max_lateness_s: float = 0.0     # how far behind schedule a publish happened (diagnostic only)
    per_topic: dict[str, int] = field(default_factory=dict)


class TimedPlayback:
    """Publish messages at their recorded times scaled by ``rate``; clock/sleep are injectable for tests."""

    def __init__(self, messages: Callable[[], Iterable[BagMessage]], rate: float = 1.0, loop: bool = False,
                 start_offset_s: float = 0.0, clock_hz: float = 0.0, now: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, max_loops: int | None = None) -> None:
        if not rate > 0:
            raise ValueError(f"rate: must be > 0, got {rate}")
        if start_offset_s < 0:
            raise ValueError(f"start_offset_s: must be >= 0, got {start_offset_s}")
        if clock_hz < 0:
            raise ValueError(f"clock_hz: must be >= 0, got {clock_hz}")
        self.messages, self.rate, self.loop = messages, float(rate), loop
        self.start_offset_ns = int(round(start_offset_s * 1e9))
        self.clock_hz, self.now, self.sleep, self.max_loops = clock_hz, now, sleep, max_loops
        self.stats = PlaybackStats()

    def _window(self) -> Iterator[BagMessage]:
        it = iter(self.messages())
        first = next(it, None)
        if first is None:
            return
        self._first_ns = first.log_time_ns
        b0 = first.log_time_ns + self.start_offset_ns
        if first.log_time_ns >= b0:
            yield first
        for m in it:
            if m.log_time_ns >= b0:
                yield m

    def run(self, publish: Callable[[BagMessage], None], publish_clock: Callable[[int], None] | None = None,
            ok: Callable[[], bool] = lambda: True) -> PlaybackStats:
        """Play; ``publish(msg)`` per message, ``publish_clock(bag_time_ns)`` per clock tick. Returns stats."""
        w0 = None  # wall start: set when the first message is in hand (reading the first chunk takes time)
        loop_shift_s = 0.0
        clock_period = 1.0 / self.clock_hz if self.clock_hz > 0 else None
        next_clock = None
        n_loop = 0
        b0 = None
        while ok():
            span_ns = 0
            any_msg = False
            for m in self._window():
                if b0 is None:
                    b0 = self._first_ns + self.start_offset_ns
                    w0 = next_clock = self.now()
                any_msg = True
                span_ns = m.log_time_ns - b0
                due = w0 + loop_shift_s + (m.log_time_ns - b0) / 1e9 / self.rate
                while ok():
                    t = self.now()
                    if clock_period is not None and next_clock <= min(due, t):
                        if publish_clock is not None:
                            publish_clock(b0 + int(round((next_clock - w0) * self.rate * 1e9)))
                        self.stats.clock_ticks += 1
                        next_clock += clock_period
                        continue
                    if t >= due:
                        break
                    wake = due if clock_period is None else min(due, next_clock)
                    self.sleep(min(max(wake - t, 0.0), 0.05))  # short naps so ok() (shutdown) is polled
                if not ok():
                    break
                self.stats.max_lateness_s = max(self.stats.max_lateness_s, self.now() - due)
                publish(m)
                self.stats.published += 1
                self.stats.per_topic[m.topic] = self.stats.per_topic.get(m.topic, 0) + 1
            if not any_msg:
                break
            n_loop += 1
            self.stats.loops = n_loop
            if not self.loop or (self.max_loops is not None and n_loop >= self.max_loops):
                break
            # Next loop starts one nominal message period after the last message (the median period is not
            # known without a second pass; 1/100 s is the bench period).
            loop_shift_s += (span_ns / 1e9 + 0.01) / self.rate
        return self.stats


class CommandTable:
    """Recorded commands by step for lockstep replay: ``topic -> {step: cdr}``."""

    def __init__(self, bag, topics: Iterable[str] = ts.LOCKSTEP_INPUT_TOPICS) -> None:
        self.topics = list(topics)
        self.types: dict[str, str] = {}
        self.by_step: dict[str, dict[int, bytes]] = {t: {} for t in self.topics}
        self.duplicates = 0
        for m in read_messages(bag, self.topics):
            k = ts.step_of(m.typename, m.data)
            if k is None:
                raise ValueError(f"topic {m.topic}: type {m.typename} has no step counter, cannot lockstep")
            self.types[m.topic] = m.typename
            if k in self.by_step[m.topic]:
                self.duplicates += 1  # keep the first: it is the one the plant applied
                continue
            self.by_step[m.topic][k] = m.data
        for t in self.topics:
            if not self.by_step[t]:
                raise ValueError(f"topic {t}: no recorded messages in {bag}")
        self._sorted = {t: sorted(d) for t, d in self.by_step.items()}
        self.first_step = min(s[0] for s in self._sorted.values())
        self.last_step = max(s[-1] for s in self._sorted.values())

    def lookup(self, topic: str, step: int, hold: bool = True) -> tuple[bytes | None, bool]:
        """(cdr, exact): the recorded command of ``step``, else (hold) the latest earlier one re-stamped."""
        d = self.by_step[topic]
        if step in d:
            return d[step], True
        if not hold:
            return None, False
        import bisect

        keys = self._sorted[topic]
        i = bisect.bisect_right(keys, step) - 1
        src = keys[max(i, 0)]
        return ts.with_step(self.types[topic], d[src], step), False
