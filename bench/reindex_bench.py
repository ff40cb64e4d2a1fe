"""How long ``afr-bench reindex`` takes on a crashed recording of the chaos run's size, by method, side by side
(not a test). The chaos run's restarted recorder waits for it (docs/CHAOS.md open item 3: 88 s for 783 s of NEDC).

Run: .venv/bin/python bench/reindex_bench.py [--steps 78000] [--topics 9]

The bag: ``--steps`` lockstep steps of ``--topics`` per-step bench topics (the recorder's, with their real CDR
layout), 1-MB zstd chunks, left as a SIGKILLed recorder leaves it (the writer abandoned, the open chunk lost)
plus a torn partial chunk at the end. Each method runs on its own copy:
- ``rewrite``: every message decoded from the chunks and written again (the only method before salvage);
- ``salvage``: the complete chunks copied as they are and a summary written after them (bag/salvage.py);
and each with the step-gap sidecar ``recording.json`` missing (reindex recomputes it from the messages, as after
a crash) or present.
"""
from __future__ import annotations

import argparse
import shutil
import struct
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test" / "bag"))
from afr_bench.bag import gaps  # noqa: E402
from afr_bench.bag import reindex as RX  # noqa: E402
from afr_bench.bag import typestore as ts  # noqa: E402
from afr_bench.bag.writer import BagWriter, WriterOptions  # noqa: E402
import bagtest_util as U  # noqa: E402

TOPICS = ["/engine/state", "/engine/sensors", "/engine/lambda", "/plant/diagnostics", "/plant/throttle_cmd",
          "/plant/load_cmd", "/plant/injector_cmd", "/vehicle/state", "/catalyst/state"]


def _template(topic: str) -> tuple[bytearray, int]:
    """A message of the topic's type with step 0 and the byte offset of its step field (patched per step)."""
    typ = ts.BENCH_TOPICS[topic]
    store = ts.bench_typestore()
    names = {f[0]: f for f in store.fielddefs[typ][1]}
    M = store.types[typ]

    def default(field):
        kind = field[1]
        if kind[0] == 1 and kind[1][0] in ("string",):
            return ""
        if kind[0] == 1:
            return False if kind[1][0] == "bool" else 0
        if kind[0] == 2:
            return store.types[kind[1]](**{f[0]: default(f) for f in store.fielddefs[kind[1]][1]})
        raise ValueError(f"{topic}: field kind {kind} not in the bench templates")

    vals = {n: default(f) for n, f in names.items()}
    vals["header"] = U._hdr(0)
    vals["step"] = 0x0102030405060708
    data = bytearray(ts.encode(typ, M(**vals)))
    off = bytes(data).index(struct.pack("<Q", 0x0102030405060708))
    return data, off


def crashed_bag(bag: Path, steps: int, topics: list[str]) -> int:
    """Write the bag, abandon the writer (a SIGKILL: the file ends at its last complete chunk), add a torn chunk."""
    tpl = {t: _template(t) for t in topics}
    w = BagWriter(bag, WriterOptions(compression="zstd", flush_interval_s=0.0))
    for t in topics:
        w.add_topic(t, ts.BENCH_TOPICS[t])
    for k in range(steps):
        for j, t in enumerate(topics):
            data, off = tpl[t]
            struct.pack_into("<Q", data, off, k)
            w.write(t, bytes(data), U.T0_NS + k * U.DT_NS + j * 1000)
    path = w._stream._f.name
    w._stream.close()                                   # abandoned: never finished
    with open(path, "ab") as f:
        f.write(bytes([0x06]) + struct.pack("<Q", 500_000) + bytes(3000))   # a chunk cut off by the kill
    return steps * len(topics)


def _run(src: Path, work: Path, method: str, sidecar: bool) -> float:
    bag = work / f"{method}_{'with' if sidecar else 'without'}"
    shutil.copytree(src, bag)
    if sidecar:
        gaps.write_sidecar(bag, {"lossless": True, "topics": {}})
    t0 = time.perf_counter()
    RX.reindex(bag, log=lambda s: None, salvage=(method == "salvage"))
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=78000)
    ap.add_argument("--topics", type=int, default=len(TOPICS))
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        src = Path(d) / "crashed"
        t0 = time.perf_counter()
        n = crashed_bag(src, a.steps, TOPICS[:a.topics])
        size = sum(p.stat().st_size for p in src.glob("*.mcap")) / 1e6
        print(f"crashed bag: {n} messages, {size:.1f} MB, written in {time.perf_counter() - t0:.1f} s")
        rows = [(m, s, _run(src, Path(d), m, s)) for m in ("rewrite", "salvage") for s in (False, True)]
    base = {s: t for m, s, t in rows if m == "rewrite"}
    print(f"{'method':<10}{'recording.json':<16}{'reindex [s]':>12}{'vs rewrite':>12}")
    for m, s, t in rows:
        print(f"{m:<10}{'present' if s else 'recomputed':<16}{t:>12.2f}{t / base[s]:>12.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
