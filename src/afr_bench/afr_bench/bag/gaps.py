"""Loss detection from the bench's step counters (ROS-free).

Every state/command message of the bench carries ``uint64 step`` (the lockstep period index). A lossless
recording of a topic therefore holds every step of a contiguous range at least once (a step can appear twice:
the plant re-publishes a step that got no answer, docs/ARCHITECTURE.md lockstep rule 4). ``StepTracker`` collects
the steps seen per topic and reports, per topic: the range, missing steps (as inclusive ranges), duplicates,
out-of-order arrivals; and across topics whether a topic's range is shorter than the union range (messages
published before the recorder matched, or lost at the end).
"""
from __future__ import annotations

import json
from array import array
from pathlib import Path

import numpy as np

from . import typestore as ts
from .typestore import EVENT_TOPICS

SIDECAR_NAME = "recording.json"
_I64_MIN, _I64_MAX = -(2 ** 63), 2 ** 63 - 1


def _ranges(missing: np.ndarray, stride: int = 1) -> list[list[int]]:
    if missing.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(missing) != stride)
    starts = np.concatenate(([missing[0]], missing[breaks + 1]))
    ends = np.concatenate((missing[breaks], [missing[-1]]))
    return [[int(a), int(b)] for a, b in zip(starts, ends)]


class StepRuns:
    """A topic's steps in arrival order as arithmetic runs (start, difference, length): memory grows with the
    sequence's irregularities (gaps, repeats, reordering), not its length. Written by hand because a plain array
    held 8 bytes per step and topic: 27.5 MB for 10 topics over 55 min at 100 Hz, the recorder's RSS growth in
    the 60-min soak (81 -> 116 MB)."""

    __slots__ = ("starts", "diffs", "lengths", "last", "size")

    def __init__(self) -> None:
        self.starts, self.diffs, self.lengths = array("Q"), array("q"), array("Q")   # uint64 steps, as on the wire
        self.last, self.size = 0, 0

    def append(self, step: int) -> None:
        d = step - self.last
        if self.size and _I64_MIN <= d <= _I64_MAX and (self.lengths[-1] == 1 or d == self.diffs[-1]):
            if self.lengths[-1] == 1:
                self.diffs[-1] = d
            self.lengths[-1] += 1
        else:
            self.starts.append(step)
            self.diffs.append(0)
            self.lengths.append(1)
        self.last = step
        self.size += 1

    def to_numpy(self) -> np.ndarray:
        """The steps in arrival order (as int64, like the report's arithmetic)."""
        if not self.size:
            return np.zeros(0, dtype=np.int64)
        starts = np.frombuffer(self.starts, dtype=np.uint64).astype(np.int64)
        return np.concatenate([s + d * np.arange(n, dtype=np.int64)
                               for s, d, n in zip(starts, self.diffs, self.lengths)])


class StepTracker:
    """Collect step counters per topic; ``report()`` summarises gaps."""

    def __init__(self) -> None:
        self._steps: dict[str, StepRuns] = {}
        self._counts: dict[str, int] = {}

    def add(self, topic: str, step: int | None) -> None:
        self._counts[topic] = self._counts.get(topic, 0) + 1
        if topic in EVENT_TOPICS:   # one message per event, not per step: its steps have gaps by design
            step = None
        if step is not None:
            a = self._steps.get(topic)
            if a is None:
                a = self._steps[topic] = StepRuns()
            a.append(int(step))

    def report(self) -> dict:
        topics = {}
        union_lo, union_hi = None, None
        for topic, steps in self._steps.items():
            a = steps.to_numpy()
            u = np.unique(a)
            lo, hi = int(u[0]), int(u[-1])
            union_lo = lo if union_lo is None else min(union_lo, lo)
            union_hi = hi if union_hi is None else max(union_hi, hi)
            # Periodic topics (e.g. /plant/diagnostics every 100 steps): the expected grid's stride is the most
            # common step difference, so an off-grid extra (the plant's final diagnostics at the last step) does
            # not make every step expected.
            if u.size > 2:
                vals, counts = np.unique(np.diff(u), return_counts=True)
                stride = int(vals[np.argmax(counts)])
            else:
                stride = 1
            stride = max(stride, 1)
            full = np.arange(lo, hi + 1, stride, dtype=np.int64)
            missing = np.setdiff1d(full, u, assume_unique=True)
            topics[topic] = {
                "messages": int(a.size),
                "first_step": lo,
                "last_step": hi,
                "stride": stride,
                "missing_steps": int(missing.size),
                "missing_ranges": _ranges(missing, stride)[:1000],
                "duplicates": int(a.size - u.size),
                "out_of_order": int((np.diff(a) < 0).sum()) if a.size > 1 else 0,
            }
        for topic, info in topics.items():
            # In units of the topic's own grid: a topic published every 100 steps is not "short" by 99 steps.
            info["head_missing_vs_union"] = int((info["first_step"] - union_lo) // info["stride"])
            info["tail_missing_vs_union"] = int((union_hi - info["last_step"]) // info["stride"])
        no_step = {t: n for t, n in self._counts.items() if t not in self._steps}
        # Duplicates are not losses: the plant re-publishes a step that got no answer (contract, lockstep 4).
        lossless = all(i["missing_steps"] == 0 for i in topics.values())
        return {
            "lossless": bool(lossless),
            "union_first_step": union_lo,
            "union_last_step": union_hi,
            "topics": topics,
            "topics_without_step": no_step,
        }


def summary_lines(rep: dict) -> list[str]:
    """Human-readable lines of a ``StepTracker.report()``."""
    out = []
    for t, i in sorted(rep["topics"].items()):
        s = (f"{t}: {i['messages']} msgs, steps {i['first_step']}..{i['last_step']}, missing {i['missing_steps']}, "
             f"duplicates {i['duplicates']}")
        if i["head_missing_vs_union"] or i["tail_missing_vs_union"]:
            s += f" (range short of the union by {i['head_missing_vs_union']} at start, " \
                 f"{i['tail_missing_vs_union']} at end)"
        if i["missing_ranges"]:
            s += f"; gaps {i['missing_ranges'][:5]}{' ...' if len(i['missing_ranges']) > 5 else ''}"
        out.append(s)
    for t, n in sorted(rep["topics_without_step"].items()):
        out.append(f"{t}: {n} msgs (no step counter)")
    out.append("no gaps" if rep["lossless"] else "GAPS FOUND")
    return out


def write_sidecar(bag_dir: Path, doc: dict) -> Path:
    path = Path(bag_dir) / SIDECAR_NAME
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=2, sort_keys=True), encoding="utf-8")
    tmp.replace(path)
    return path


def file_feed(tracker: StepTracker, scan):
    """A per-message callback for ``salvage.scan`` that feeds each message's step counter to ``tracker``
    (``scan``: the FileScan the scan fills, whose channels and schemas name each message's topic and type)."""
    kinds: dict[int, tuple[str, str | None]] = {}

    def feed(cid: int, _log_ns: int, data) -> None:
        k = kinds.get(cid)
        if k is None:
            ch = scan.channels.get(cid)
            if ch is None:
                return
            sch = scan.schemas.get(ch.schema_id)
            typ = sch.name if sch else ""
            k = kinds[cid] = (ch.topic, typ if ts.known_type(typ) else None)
        tracker.add(k[0], ts.step_of(k[1], data) if k[1] else None)
    return feed


def report_of_files(files: list[Path]) -> dict:
    """The step-gap report over the messages of ``files``, read back from disk (each up to its last complete
    record). Scans records without building message objects (bag/salvage.py): ~3x faster than the reader."""
    from .reader import FileScan
    from .salvage import scan
    tracker = StepTracker()
    for p in files:
        fs = FileScan(Path(p))
        scan(Path(p), file_feed(tracker, fs), fs)
    return tracker.report()
