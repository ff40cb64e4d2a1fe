"""When the recorder reads a per-step topic's writer history, and for how long (ROS-free state machine).

The bench's per-step writers keep 20 s of transient-local history (``afr_hil_common.ros_qos.WRITER_QOS``), so a
reader that matches a writer late gets what it missed. The recorder's readers stay volatile, because a transient-
local reader on every per-step topic made the whole 5-process bench 5-8 % slower
(``bench/suite_run_bench.py``, two variants run side by side). When a publisher it has not seen before appears
(a restarted controller or input node; every publisher when the recorder itself starts, e.g. restarted after a
crash), the recorder opens a temporary transient-local reader on that topic. It does so only once the topic is
live (it got a sample) or the recorder appends to a crashed bag: a plant that has not published step 0 yet is
counting its readers (``min_state_readers``), and a catch-up reader must not stand in for a missing peer. The reader gets the history, the
samples the volatile reader missed before it matched. It closes once it has matched every publisher and
``settle_s`` has passed, or after ``timeout_s``. Samples that both readers get are written once
(``seen.SeenSamples``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

SETTLE_S = 3.0      # after the match: the history (<= 2000 samples per writer) is delivered well within it
TIMEOUT_S = 15.0    # a publisher that never matches (incompatible, gone) does not keep the reader open


@dataclass
class _Topic:
    known: set = field(default_factory=set)     # publisher ids seen on the graph
    open_since: float | None = None             # a catch-up reader is open since (monotonic s)
    publishers: int = 0                         # publishers on the graph when it opened
    matched_at: float | None = None             # it had matched all of them at


class CatchUp:
    def __init__(self, settle_s: float = SETTLE_S, timeout_s: float = TIMEOUT_S) -> None:
        if not 0 <= settle_s <= timeout_s:
            raise ValueError(f"settle_s, timeout_s: need 0 <= settle_s <= timeout_s, got {settle_s}, {timeout_s}")
        self.settle_s = float(settle_s)
        self.timeout_s = float(timeout_s)
        self._t: dict[str, _Topic] = {}
        self.opened = 0

    def is_open(self, topic: str) -> bool:
        t = self._t.get(topic)
        return t is not None and t.open_since is not None

    def on_graph(self, topic: str, now: float, publisher_ids, all_transient_local: bool) -> bool:
        """The publishers now on ``topic``; True if a catch-up reader should be opened now (a new publisher,
        each offering transient-local, none open yet)."""
        t = self._t.setdefault(topic, _Topic())
        ids = set(publisher_ids)
        new = ids - t.known
        t.known |= ids
        if not new or not all_transient_local or t.open_since is not None:
            return False
        t.open_since, t.publishers, t.matched_at = now, len(ids), None
        self.opened += 1
        return True

    def on_match_count(self, topic: str, now: float, matched: int) -> bool:
        """How many publishers the open catch-up reader has matched; True if it should be closed now."""
        t = self._t.get(topic)
        if t is None or t.open_since is None:
            return False
        if t.matched_at is None and matched >= t.publishers:
            t.matched_at = now
        done = (t.matched_at is not None and now - t.matched_at >= self.settle_s) or now - t.open_since >= self.timeout_s
        if done:
            t.open_since = t.matched_at = None
        return done
