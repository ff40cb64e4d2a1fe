"""Driving-cycle speed traces (thesis section 4.4.2, appendix C) and their kinematic parameters.

Traces are 1 Hz CSV files `time_s,speed_kmh[,gear,clutch_disengaged]` shipped in
``drive_cycle_node/data/cycles`` (provenance in SOURCES.md there). Between samples the speed is linear
(constant acceleration per time step, section 4.4.2), so distance is the trapezoidal integral.
A user cycle is any CSV with the same columns (`load_cycle("path/to/file.csv")`).
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

KMH_PER_MPS = 3.6

#: cycle name -> (file, thesis name). Aliases map onto the same files.
CYCLE_FILES = {
    "ece15": "ece15.csv",
    "ece15_advisor": "ece15_advisor.csv",
    "eudc": "eudc.csv",
    "eudcl": "eudcl.csv",
    "nedc": "nedc.csv",
    "ece15_eudc": "ece15_eudc.csv",
    "ftp72": "ftp72_udds.csv",
    "ftp75": "ftp75.csv",
    "nycc": "nycc.csv",
    "japan_10mode": "japan_10mode.csv",
    "japan_15mode": "japan_15mode.csv",
    "japan_10_15mode": "japan_10_15mode.csv",
    "wltc_class3b": "wltc_class3b.csv",
    "us06": "us06.csv",
    "hwfet": "hwfet.csv",
    "jc08": "jc08.csv",
}
ALIASES = {
    "ece-15": "ece15", "udc": "ece15", "ftp-72": "ftp72", "udds": "ftp72", "la4": "ftp72",
    "ftp-75": "ftp75", "10mode": "japan_10mode", "10_mode": "japan_10mode", "15mode": "japan_15mode",
    "15_mode": "japan_15mode", "10-15mode": "japan_10_15mode", "10_15mode": "japan_10_15mode",
    "10-15_mode": "japan_10_15mode", "wltc": "wltc_class3b", "wltc3b": "wltc_class3b",
    "ece15+eudc": "ece15_eudc", "ftp72_udds": "ftp72",
}


@dataclass(frozen=True)
class DriveCycle:
    """A speed trace. Arrays are read-only numpy arrays of equal length.

    time_s      strictly increasing sample times [s], first sample at 0
    speed_mps   target vehicle speed [m/s] (>= 0)
    gear        regulation gear column (0 = neutral) or None when the trace carries none
    clutch_disengaged  regulation "Kn" flag (gear engaged, clutch disengaged) or None
    """

    name: str
    time_s: np.ndarray = field(repr=False)
    speed_mps: np.ndarray = field(repr=False)
    gear: Optional[np.ndarray] = field(default=None, repr=False)
    clutch_disengaged: Optional[np.ndarray] = field(default=None, repr=False)

    def __post_init__(self) -> None:
        t, v = self.time_s, self.speed_mps
        if t.ndim != 1 or v.shape != t.shape or len(t) < 2:
            raise ValueError(f"{self.name}: time_s and speed_mps must be 1-D of equal length >= 2")
        if not np.all(np.isfinite(t)):
            raise ValueError(f"{self.name}: time_s contains NaN/inf (row {int(np.argmin(np.isfinite(t)))})")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{self.name}: speed contains NaN/inf (row {int(np.argmin(np.isfinite(v)))})")
        dt = np.diff(t)
        if np.any(dt <= 0.0):
            bad = int(np.argmax(dt <= 0.0)) + 1
            raise ValueError(f"{self.name}: time_s must be strictly increasing (row {bad}: {t[bad - 1]} -> {t[bad]})")
        if abs(t[0]) > 1e-9:
            raise ValueError(f"{self.name}: time_s must start at 0, starts at {t[0]}")
        if np.any(v < 0.0):
            raise ValueError(f"{self.name}: speed must be >= 0 (row {int(np.argmax(v < 0.0))})")
        for col in ("gear", "clutch_disengaged"):
            arr = getattr(self, col)
            if arr is not None:
                if arr.shape != t.shape or not np.all(np.isfinite(arr)):
                    raise ValueError(f"{self.name}: column {col} must be finite and as long as time_s")
                if col == "gear" and (np.any(arr < 0) or np.any(arr > 9) or np.any(arr != np.round(arr))):
                    raise ValueError(f"{self.name}: gear must be an integer 0..9")
        for arr in (t, v, self.gear, self.clutch_disengaged):
            if arr is not None:
                arr.setflags(write=False)

    # --- kinematic parameters (appendix C conventions, see SOURCES.md) ---------------------------
    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def distance_m(self) -> float:
        """Trapezoidal distance [m] (speed linear between samples)."""
        return float(np.sum(0.5 * (self.speed_mps[1:] + self.speed_mps[:-1]) * np.diff(self.time_s)))

    @property
    def max_speed_kmh(self) -> float:
        return float(np.max(self.speed_mps) * KMH_PER_MPS)

    @property
    def average_speed_kmh(self) -> float:
        """Distance / duration, idle included [km/h]."""
        return self.distance_m / self.duration_s * KMH_PER_MPS

    @property
    def has_gear_column(self) -> bool:
        return self.gear is not None

    # --- evaluation ------------------------------------------------------------------------------
    def speed_at(self, time_s: float) -> float:
        """Target speed [m/s] at ``time_s`` (linear interpolation; held at the ends)."""
        return float(np.interp(time_s, self.time_s, self.speed_mps))

    def acceleration_at(self, time_s: float) -> float:
        """Target acceleration [m/s^2]: slope of the segment containing ``time_s`` (0 outside)."""
        t = self.time_s
        if time_s < t[0] or time_s >= t[-1]:
            return 0.0
        i = int(np.searchsorted(t, time_s, side="right")) - 1
        return float((self.speed_mps[i + 1] - self.speed_mps[i]) / (t[i + 1] - t[i]))

    def _index(self, time_s: float) -> int:
        i = int(np.searchsorted(self.time_s, time_s, side="right")) - 1
        return min(max(i, 0), len(self.time_s) - 1)

    def gear_at(self, time_s: float) -> Optional[int]:
        """Regulation gear for the interval containing ``time_s`` (row t applies to [t, t+1))."""
        if self.gear is None:
            return None
        return int(self.gear[self._index(time_s)])

    def clutch_disengaged_at(self, time_s: float) -> bool:
        if self.clutch_disengaged is None:
            return False
        return bool(self.clutch_disengaged[self._index(time_s)])

    def band_limits_mps(self, time_s: float, band_kmh: float = 2.0, time_tol_s: float = 0.0) -> tuple[float, float]:
        """Tolerance band [m/s] around the trace: +-band_kmh, widened by +-time_tol_s in time
        (UN R83 allows +-1 s; the project default is the strict speed-only band, time_tol_s = 0)."""
        if time_tol_s <= 0.0:
            v = self.speed_at(time_s)
            lo, hi = v, v
        else:
            ts = np.linspace(time_s - time_tol_s, time_s + time_tol_s, 9)
            inner = self.time_s[(self.time_s > ts[0]) & (self.time_s < ts[-1])]
            vs = np.interp(np.concatenate([ts, inner]), self.time_s, self.speed_mps)
            lo, hi = float(np.min(vs)), float(np.max(vs))
        b = band_kmh / KMH_PER_MPS
        return lo - b, hi + b


def read_numeric_csv(text: str, name: str, required: Sequence[str] = (),
                     any_of: Sequence[str] = ()) -> dict[str, list[float]]:
    """Columns of a numeric CSV with a header ('#' lines skipped), lower-cased names -> values.

    Every cell must be a finite number; errors name the file, line and column (shared by cycles and profiles).
    """
    rows = [r for r in csv.reader(io.StringIO(text)) if r and not r[0].lstrip().startswith("#")]
    if len(rows) < 2:
        raise ValueError(f"{name}: CSV needs a header and at least one row")
    header = [h.strip().lower() for h in rows[0]]
    if any(h not in header for h in required) or (any_of and not any(h in header for h in any_of)):
        want = " and ".join(required) + (f" and one of {', '.join(any_of)}" if any_of else "")
        raise ValueError(f"{name}: header must contain {want}, got {rows[0]}")
    cols: dict[str, list[float]] = {h: [] for h in header}
    for lineno, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ValueError(f"{name}: line {lineno} has {len(row)} fields, header has {len(header)}")
        for h, cell in zip(header, row):
            try:
                value = float(cell)
            except ValueError:
                raise ValueError(f"{name}: line {lineno} column {h}: not a number: {cell!r}") from None
            if not math.isfinite(value):
                raise ValueError(f"{name}: line {lineno} column {h}: value is {cell.strip()} (NaN/inf not allowed)")
            cols[h].append(value)
    return cols


def _parse_csv(text: str, name: str) -> DriveCycle:
    cols = read_numeric_csv(text, name, required=("time_s",), any_of=("speed_kmh", "speed_mps"))
    t = np.asarray(cols["time_s"], dtype=float)
    if "speed_kmh" in cols:
        v = np.asarray(cols["speed_kmh"], dtype=float) / KMH_PER_MPS
    else:
        v = np.asarray(cols["speed_mps"], dtype=float)
    gear = np.asarray(cols["gear"], dtype=float) if "gear" in cols else None
    kd = np.asarray(cols["clutch_disengaged"], dtype=float) if "clutch_disengaged" in cols else None
    return DriveCycle(name=name, time_s=t, speed_mps=v, gear=gear, clutch_disengaged=kd)


def cycle_names() -> list[str]:
    return sorted(CYCLE_FILES)


def resolve_cycle_name(name: str) -> Optional[str]:
    """Canonical cycle name for a name or alias, or None."""
    key = name.strip().lower()
    key = ALIASES.get(key, key)
    return key if key in CYCLE_FILES else None


def load_cycle(name_or_path: str) -> DriveCycle:
    """Load a built-in cycle by name/alias (see ``cycle_names()``) or a user CSV by path.

    Raises ValueError for an unknown name or a malformed CSV (NaN, non-monotonic time, bad header...).
    """
    key = resolve_cycle_name(name_or_path)
    if key is not None:
        text = resources.files("drive_cycle_node").joinpath("data", "cycles", CYCLE_FILES[key]).read_text()
        return _parse_csv(text, key)
    path = Path(name_or_path)
    if path.suffix.lower() == ".csv" and path.is_file():
        return _parse_csv(path.read_text(), path.stem)
    raise ValueError(f"cycle: unknown cycle {name_or_path!r} (known: {', '.join(cycle_names())}; or a CSV path)")
