"""Long-term fuel trims: a speed x MAP grid that slowly absorbs the short-term trim, persisted between runs.

A production ECU keeps adaptive fuel trims per speed/load cell in non-volatile memory; here a JSON file with the
axes (a file for other axes is rejected: its cells would mean other operating points). Lookup and learning use
bilinear weights, clamped at the axes' ends, so each step's learning goes to the four surrounding cells in the
proportion they contribute to the trim at the current point. Every cell is bounded by ``limit``.
"""
from __future__ import annotations

import bisect
import json
import math
from pathlib import Path

FORMAT = "afr-hil ecu long-term trims"
VERSION = 1


def _locate(axis: tuple, v: float) -> tuple[int, float]:
    """Interval index and fraction of v on ``axis`` (clamped; NaN -> first breakpoint)."""
    if not v >= axis[0]:
        return 0, 0.0
    if v >= axis[-1]:
        return len(axis) - 2, 1.0
    i = min(bisect.bisect_right(axis, v) - 1, len(axis) - 2)
    return i, (v - axis[i]) / (axis[i + 1] - axis[i])


class LongTermTrims:
    """Relative fuel trims [-] over (speed [rpm], MAP [Pa]); ``cells[i][j]`` at speed i, MAP j."""

    def __init__(self, speed_axis_rpm: tuple, map_axis_pa: tuple, limit: float):
        self.speed_axis = tuple(float(v) for v in speed_axis_rpm)
        self.map_axis = tuple(float(v) for v in map_axis_pa)
        self.limit = float(limit)
        self.reset()

    def reset(self) -> None:
        self.cells = [[0.0] * len(self.map_axis) for _ in self.speed_axis]

    def _weights(self, speed_rpm: float, p_pa: float):
        i, fx = _locate(self.speed_axis, speed_rpm)
        j, fy = _locate(self.map_axis, p_pa)
        return ((i, j, (1 - fx) * (1 - fy)), (i, j + 1, (1 - fx) * fy),
                (i + 1, j, fx * (1 - fy)), (i + 1, j + 1, fx * fy))

    def value(self, speed_rpm: float, p_pa: float) -> float:
        c = self.cells
        return sum(w * c[i][j] for i, j, w in self._weights(speed_rpm, p_pa))

    def learn(self, speed_rpm: float, p_pa: float, amount: float) -> float:
        """Move ``amount`` of trim into the cells around the point (bilinear weights, bounded); returns how much
        the trim at this point actually changed (what the short-term trim hands over)."""
        before = self.value(speed_rpm, p_pa)
        lim = self.limit
        for i, j, w in self._weights(speed_rpm, p_pa):
            self.cells[i][j] = min(max(self.cells[i][j] + w * amount, -lim), lim)
        return self.value(speed_rpm, p_pa) - before

    # ---- persistence ----
    def save(self, path: str | Path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        doc = {"format": FORMAT, "version": VERSION, "unit": "-", "speed_axis_rpm": list(self.speed_axis),
               "map_axis_pa": list(self.map_axis), "trims": [list(r) for r in self.cells]}
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
        tmp.replace(p)    # atomic: a crash mid-write never leaves half a file
        return p

    def load(self, path: str | Path) -> None:
        """Load trims saved for the same axes; anything else is a ValueError naming the problem (the current
        trims are then unchanged)."""
        where = str(path)
        try:
            doc = json.loads(Path(path).read_text(encoding="utf-8"))
        except OSError as exc:
            raise ValueError(f"{where}: cannot read long-term trims: {exc.strerror or exc}") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"{where}: long-term trims are not valid JSON: {exc}") from None
        if not isinstance(doc, dict) or doc.get("format") != FORMAT or doc.get("version") != VERSION:
            raise ValueError(f"{where}: not a long-term trim file (format {FORMAT!r}, version {VERSION})")
        for key, mine in (("speed_axis_rpm", self.speed_axis), ("map_axis_pa", self.map_axis)):
            ax = doc.get(key)
            if not isinstance(ax, list) or [float(v) if _num(v) else None for v in ax] != list(mine):
                raise ValueError(f"{where}: {key} {ax!r} does not match this controller's axes {list(mine)}")
        rows = doc.get("trims")
        shape = (len(self.speed_axis), len(self.map_axis))
        if not isinstance(rows, list) or len(rows) != shape[0] or \
                any(not isinstance(r, list) or len(r) != shape[1] for r in rows):
            raise ValueError(f"{where}: trims must be {shape[0]} rows x {shape[1]} columns")
        cells = []
        for i, r in enumerate(rows):
            for j, v in enumerate(r):
                if not _num(v) or not math.isfinite(v) or abs(v) > self.limit:
                    raise ValueError(f"{where}: trims[{i}][{j}] = {v!r} is not a number within +-{self.limit}")
            cells.append([float(v) for v in r])
        self.cells = cells


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)
