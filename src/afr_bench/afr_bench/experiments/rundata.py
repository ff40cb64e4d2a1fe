"""Fast loading of a run bag into ``afr_bench.report.RunData`` (the same arrays as ``report.load_run``).

``report.load_run`` reads the bag once per topic (4 full passes with CRC checks): ~25 s for a 195 s ECE-15 run on
this machine, minutes for an FTP-75. Here one pass without CRC validation collects the four topics, with
``report``'s own field lists and step de-duplication, and the arrays are cached next to the bag
(``rundata.npz``, numbers and strings only) so that rebuilding tables and figures does not read the bag again.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from afr_bench import report
from afr_bench.bag.reader import bag_files, iter_file
from afr_bench.bag.typestore import decode

TOPICS = {
    "/engine/state": ("state", report.STATE_FIELDS + ("fuel_source",)),
    "/plant/injector_cmd": ("injector", ("step", "fuel_mass_flow_g_s")),
    "/catalyst/state": ("catalyst", ("step", "afr", "nox_efficiency_pct", "hc_efficiency_pct", "co_efficiency_pct",
                                     "nox_mean_pct", "hc_mean_pct", "co_mean_pct")),
    "/vehicle/state": ("vehicle", ("step", "time_s", "target_speed_kmh", "vehicle_speed_kmh")),
}
CACHE = "rundata.npz"


def _read(bag: Path) -> dict[str, dict[str, np.ndarray]]:
    cols = {group: {f: [] for f in fields} for group, fields in TOPICS.values()}
    for p in bag_files(bag):
        for m in iter_file(p, None, list(TOPICS), validate_crcs=False):
            group, fields = TOPICS[m.topic]
            msg = decode(m.typename, m.data)
            c = cols[group]
            for f in fields:
                c[f].append(getattr(msg, f))
    return {g: {f: np.asarray(v) for f, v in c.items()} for g, c in cols.items()}


def load_run(bag: Path, name: str | None = None, use_cache: bool = True) -> report.RunData:
    bag = Path(bag)
    cache = bag / CACHE
    meta = bag / "metadata.yaml"
    groups = None
    if use_cache and cache.is_file() and (not meta.is_file() or cache.stat().st_mtime >= meta.stat().st_mtime):
        with np.load(cache, allow_pickle=False) as z:
            groups = {g: {} for g, _ in TOPICS.values()}
            for k in z.files:
                g, f = k.split("__", 1)
                groups[g][f] = z[k]
    if groups is None:
        groups = _read(bag)
        if use_cache:
            try:
                np.savez(cache, **{f"{g}__{f}": v for g, d in groups.items() for f, v in d.items()})
            except OSError:
                pass
    state = report._dedupe_by_step(groups["state"])
    if state["step"].size == 0:
        raise ValueError(f"{bag}: no /engine/state messages (the report needs the plant state)")
    run = report.RunData(name=name or bag.name, bag=bag, state=state)
    src = state.pop("fuel_source")
    if src.size:
        vals, counts = np.unique(src, return_counts=True)
        run.controller = str(vals[np.argmax(counts)])
    run.injector = report._dedupe_by_step(groups["injector"])
    run.catalyst = report._dedupe_by_step(groups["catalyst"])
    run.vehicle = report._dedupe_by_step(groups["vehicle"])
    return run


def watchdog_steps(run: report.RunData, after_s: float = 1.0) -> int:
    """Steps flagged FLAG_WATCHDOG (open-loop fallback fuel) after ``after_s`` [s] (the start-up step excluded)."""
    from engine_plant_node.core.layout import FLAG_WATCHDOG

    f = run.state["flags"].astype(np.int64)
    return int(((f & FLAG_WATCHDOG) != 0)[run.state["time_s"] > after_s].sum())
