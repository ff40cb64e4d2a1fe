"""Fast loading of a run bag into ``afr_bench.report.RunData`` (the same arrays as ``report.load_run``).

``report.read_groups`` collects the four topics in one pass; here it runs without CRC validation (the recorder's
own runs, just written) and the arrays are cached next to the bag
(``rundata.npz``, numbers and strings only) so that rebuilding tables and figures does not read the bag again.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from afr_bench import report

CACHE = "rundata.npz"


def load_run(bag: Path, name: str | None = None, use_cache: bool = True) -> report.RunData:
    bag = Path(bag)
    cache = bag / CACHE
    meta = bag / "metadata.yaml"
    groups = None
    if use_cache and cache.is_file() and (not meta.is_file() or cache.stat().st_mtime >= meta.stat().st_mtime):
        with np.load(cache, allow_pickle=False) as z:
            groups = {g: {} for g, _ in report.RUN_TOPICS.values()}
            for k in z.files:
                g, f = k.split("__", 1)
                groups[g][f] = z[k]
    if groups is None:
        groups = report.read_groups(bag, validate_crcs=False)
        if use_cache:
            try:
                np.savez(cache, **{f"{g}__{f}": v for g, d in groups.items() for f, v in d.items()})
            except OSError:
                pass
    return report.run_from_groups(bag, groups, name)


def watchdog_steps(run: report.RunData, after_s: float = 1.0) -> int:
    """Steps flagged FLAG_WATCHDOG (open-loop fallback fuel) after ``after_s`` [s] (the start-up step excluded)."""
    from engine_plant_node.core.layout import FLAG_WATCHDOG

    f = run.state["flags"].astype(np.int64)
    return int(((f & FLAG_WATCHDOG) != 0)[run.state["time_s"] > after_s].sum())
