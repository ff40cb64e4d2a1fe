"""Appendix-D lookup tables of the three-way catalyst (TWC) model, loaded from YAML.

The thesis (appendix D, after Stefanopoulou 1996) gives, for each of NOx, HC and CO, a 1-D lookup table:
conversion efficiency [%] against exhaust air/fuel ratio [-]. The values live in
``catalyst_node/config/catalyst.yaml`` (each entry ``{value, unit, source}``) so that they are data, not code.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import yaml

SPECIES = ("nox", "hc", "co")


@dataclass(frozen=True)
class LookupTable:
    """One 1-D table: efficiency [%] at strictly increasing AFR breakpoints [-]."""

    name: str
    breakpoints_afr: tuple[float, ...]
    efficiency_pct: tuple[float, ...]

    def __post_init__(self) -> None:
        bp, val = self.breakpoints_afr, self.efficiency_pct
        if len(bp) < 2:
            raise ValueError(f"{self.name}.breakpoints_afr: need at least 2 breakpoints, got {len(bp)}")
        if len(bp) != len(val):
            raise ValueError(
                f"{self.name}.efficiency_pct: {len(val)} values for {len(bp)} breakpoints (must be equal)")
        for i, x in enumerate(bp):
            if not math.isfinite(x) or x <= 0.0:
                raise ValueError(f"{self.name}.breakpoints_afr[{i}]: {x!r} is not a finite positive AFR")
            if i and not x > bp[i - 1]:
                raise ValueError(f"{self.name}.breakpoints_afr[{i}]: {x!r} not greater than {bp[i - 1]!r}")
        for i, v in enumerate(val):
            if not math.isfinite(v) or not 0.0 <= v <= 100.0:
                raise ValueError(f"{self.name}.efficiency_pct[{i}]: {v!r} outside 0..100 %")


@dataclass(frozen=True)
class CatalystTables:
    """The three appendix-D tables."""

    nox: LookupTable
    hc: LookupTable
    co: LookupTable


def _entry(doc: Mapping[str, Any], species: str, key: str, unit: str) -> tuple[float, ...]:
    field = f"{species}.{key}"
    try:
        item = doc[species][key]
    except (KeyError, TypeError):
        raise ValueError(f"{field}: missing") from None
    if not isinstance(item, Mapping) or "value" not in item:
        raise ValueError(f"{field}: expected a mapping {{value, unit, source}}")
    if item.get("unit") != unit:
        raise ValueError(f"{field}: unit must be {unit!r}, got {item.get('unit')!r}")
    try:
        return tuple(float(v) for v in item["value"])
    except (TypeError, ValueError):
        raise ValueError(f"{field}: value must be a list of numbers") from None


def tables_from_dict(doc: Mapping[str, Any]) -> CatalystTables:
    """Build validated tables from a parsed YAML document; ``ValueError`` names the bad field."""
    built = {}
    for sp in SPECIES:
        built[sp] = LookupTable(sp, _entry(doc, sp, "breakpoints_afr", "-"), _entry(doc, sp, "efficiency_pct", "%"))
    return CatalystTables(**built)


def load_catalyst_tables(path: str | Path | None = None) -> CatalystTables:
    """Load the tables; default is the packaged ``config/catalyst.yaml`` (thesis appendix D)."""
    if path is None:
        text = resources.files("catalyst_node").joinpath("config/catalyst.yaml").read_text(encoding="utf-8")
    else:
        text = Path(path).read_text(encoding="utf-8")
    doc = yaml.safe_load(text)
    if not isinstance(doc, Mapping):
        raise ValueError("catalyst tables: top level must be a mapping with keys nox, hc, co")
    return tables_from_dict(doc)
