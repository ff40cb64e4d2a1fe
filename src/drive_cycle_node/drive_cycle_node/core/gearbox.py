"""Gear-selection strategies for the 5-speed manual gearbox (thesis tables 6.6, 6.8, 6.10).

* ``SpeedBandStrategy``: gear n for bands_kmh[n-1] <= v < bands_kmh[n] (tables 6.6 NEDC, 6.8 FTP-75,
  6.10 10-15 mode, and a chosen default for traces without a table), with a downshift hysteresis so that a
  speed sitting on an edge does not hunt.
* ``RegulationStrategy``: the trace's own gear column (ECE-15 / EUDC / NEDC / ECE15+EUDC, UN R83 table:
  0 = neutral, clutch_disengaged = "Kn", gear engaged with the clutch open).

Both answer ``select(time_s, speed_mps, current_gear) -> GearDemand``; the driver applies it (clutch open,
re-engage) and the special cases of Fig 4.22.
"""
from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Optional, Protocol, Union

import yaml

from .cycles import KMH_PER_MPS, DriveCycle, resolve_cycle_name


@dataclass(frozen=True)
class GearDemand:
    gear: int                  # 0 = neutral, 1..n
    clutch_disengaged: bool    # regulation "Kn": gear engaged, clutch held open


class GearStrategy(Protocol):
    name: str

    def select(self, time_s: float, speed_mps: float, current_gear: int) -> GearDemand: ...


@dataclass(frozen=True)
class SpeedBandStrategy:
    """Speed-band shift map. ``bands_kmh[i]`` is the lower edge of gear i+1 [km/h]."""

    name: str
    bands_kmh: tuple
    max_kmh: float
    hysteresis_kmh: float = 2.0

    def __post_init__(self) -> None:
        b = self.bands_kmh
        if len(b) < 1 or b[0] != 0.0 or any(x >= y for x, y in zip(b, b[1:])):
            raise ValueError(f"{self.name}.bands_kmh: must start at 0 and increase, got {b}")
        if self.max_kmh <= b[-1]:
            raise ValueError(f"{self.name}.max_kmh: must exceed the top band edge")
        if self.hysteresis_kmh < 0.0:
            raise ValueError(f"{self.name}.hysteresis_kmh: must be >= 0")

    @property
    def n_gears(self) -> int:
        return len(self.bands_kmh)

    def band_gear(self, speed_kmh: float) -> int:
        """Gear of the table for ``speed_kmh`` without hysteresis."""
        g = 1
        for i, edge in enumerate(self.bands_kmh):
            if speed_kmh >= edge:
                g = i + 1
        return g

    def select(self, time_s: float, speed_mps: float, current_gear: int) -> GearDemand:
        v = speed_mps * KMH_PER_MPS
        g_band = self.band_gear(v)
        if current_gear < 1 or g_band >= current_gear:
            return GearDemand(g_band, False)
        # downshift only once below the current band's lower edge minus the hysteresis
        g = min(current_gear, self.n_gears)
        while g > g_band and v < self.bands_kmh[g - 1] - self.hysteresis_kmh:
            g -= 1
        return GearDemand(g, False)


@dataclass(frozen=True)
class RegulationStrategy:
    """Gear and clutch-disengaged columns of the trace (row t applies to [t, t+1))."""

    cycle: DriveCycle
    name: str = "regulation"

    def __post_init__(self) -> None:
        if not self.cycle.has_gear_column:
            raise ValueError(f"gear_strategy: cycle {self.cycle.name!r} carries no gear column")

    def select(self, time_s: float, speed_mps: float, current_gear: int) -> GearDemand:
        return GearDemand(int(self.cycle.gear_at(time_s)), self.cycle.clutch_disengaged_at(time_s))


def _leaf(d: dict, key: str, where: str):
    if key not in d or not isinstance(d[key], dict) or "value" not in d[key]:
        raise ValueError(f"{where}.{key}: missing or not {{value, unit, source}}")
    return d[key]["value"]


def load_strategy_table(path: Optional[Union[str, Path]] = None) -> dict:
    if path is None:
        text = resources.files("drive_cycle_node").joinpath("config", "gear_strategies.yaml").read_text()
    else:
        text = Path(path).read_text()
    data = yaml.safe_load(text)
    if not isinstance(data, dict) or "strategies" not in data:
        raise ValueError("gear_strategies: missing 'strategies' section")
    return data


def speed_band_strategy(name: str, path: Optional[Union[str, Path]] = None) -> SpeedBandStrategy:
    """Speed-band strategy ``name`` (nedc, ftp75, japan_10_15mode, default) from gear_strategies.yaml."""
    data = load_strategy_table(path)
    strategies = data["strategies"]
    if name not in strategies:
        raise ValueError(f"gear_strategy: unknown strategy {name!r} (known: {sorted(strategies)}, regulation)")
    s = strategies[name]
    bands = tuple(float(x) for x in _leaf(s, "bands_kmh", f"strategies.{name}"))
    max_kmh = float(_leaf(s, "max_kmh", f"strategies.{name}"))
    hyst = float(_leaf(data, "hysteresis_kmh", "gear_strategies")) if "hysteresis_kmh" in data else 2.0
    return SpeedBandStrategy(name=name, bands_kmh=bands, max_kmh=max_kmh, hysteresis_kmh=hyst)


def default_strategy_name(cycle: DriveCycle, path: Optional[Union[str, Path]] = None) -> str:
    """Strategy a cycle uses when none is asked for: the table of gear_strategies.yaml's
    ``cycle_defaults``, else the trace's gear column when it has one, else ``default``."""
    data = load_strategy_table(path)
    key = resolve_cycle_name(cycle.name) or cycle.name
    chosen = (data.get("cycle_defaults") or {}).get(key)
    if chosen is not None:
        return chosen
    return "regulation" if cycle.has_gear_column else "default"


def make_gear_strategy(cycle: DriveCycle, name: Optional[str] = None,
                       path: Optional[Union[str, Path]] = None) -> GearStrategy:
    """Build the strategy ``name`` ("regulation", a table name, or None = the cycle's default)."""
    name = name or default_strategy_name(cycle, path)
    if name == "regulation":
        return RegulationStrategy(cycle)
    return speed_band_strategy(name, path)
