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

SIDECAR_NAME = "recording.json"


def _ranges(missing: np.ndarray, stride: int = 1) -> list[list[int]]:
    if missing.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(missing) != stride)
    starts = np.concatenate(([missing[0]], missing[breaks + 1]))
    ends = np.concatenate((missing[breaks], [missing[-1]]))
    return [[int(a), int(b)] for a, b in zip(starts, ends)]


class StepTracker:
    """Collect step counters per topic; ``report()`` summarises gaps."""

    def __init__(self) -> None:
        self._steps: dict[str, array] = {}  # compact: a whole NEDC is 118 000 steps per topic
        self._counts: dict[str, int] = {}

    def add(self, topic: str, step: int | None) -> None:
        self._counts[topic] = self._counts.get(topic, 0) + 1
        if step is not None:
            a = self._steps.get(topic)
            if a is None:
                a = self._steps[topic] = array("Q")
            a.append(int(step))

    def report(self) -> dict:
        topics = {}
        union_lo, union_hi = None, None
        for topic, steps in self._steps.items():
            a = np.frombuffer(steps, dtype=np.uint64).astype(np.int64)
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
