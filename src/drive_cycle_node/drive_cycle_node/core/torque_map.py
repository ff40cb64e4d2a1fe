"""Steady-state engine brake-torque map T_b(throttle, speed) used by the driver's feed-forward.

A driver "knows its engine": to deliver a torque at the current engine speed it opens the throttle by the
amount its map says; the speed loop's integral absorbs the map error. The map is a grid
(speed_rad_s x throttle_deg -> torque_nm, torque increasing with throttle at every speed), read from
``config/torque_map.yaml`` when present (generated from the plant's steady states by
``drive_cycle_node.tools.make_torque_map``), else an analytic placeholder (``analytic_map``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Optional, Union

import numpy as np
import yaml


@dataclass(frozen=True)
class EngineTorqueMap:
    speeds_rad_s: np.ndarray     # (ns,) increasing
    throttles_deg: np.ndarray    # (nt,) increasing
    torque_nm: np.ndarray        # (ns, nt), non-decreasing along throttle
    source: str = ""

    def __post_init__(self) -> None:
        s, th, tq = self.speeds_rad_s, self.throttles_deg, self.torque_nm
        if s.ndim != 1 or th.ndim != 1 or tq.shape != (len(s), len(th)) or len(s) < 2 or len(th) < 2:
            raise ValueError("torque_map: grid shapes must be (ns,), (nt,), (ns, nt) with ns, nt >= 2")
        if not (np.all(np.isfinite(tq)) and np.all(np.diff(s) > 0) and np.all(np.diff(th) > 0)):
            raise ValueError("torque_map: axes must increase and torques be finite")
        # enforce monotonicity in throttle so the inverse is unique (plant maps flatten near WOT)
        object.__setattr__(self, "torque_nm", np.maximum.accumulate(tq, axis=1))

    def _row(self, omega_rad_s: float) -> np.ndarray:
        s = self.speeds_rad_s
        w = float(np.clip(omega_rad_s, s[0], s[-1]))
        i = min(int(np.searchsorted(s, w, side="right")) - 1, len(s) - 2)
        f = (w - s[i]) / (s[i + 1] - s[i])
        return (1.0 - f) * self.torque_nm[i] + f * self.torque_nm[i + 1]

    def torque(self, throttle_deg: float, omega_rad_s: float) -> float:
        """Steady brake torque [N m] at ``throttle_deg`` and ``omega_rad_s``."""
        return float(np.interp(throttle_deg, self.throttles_deg, self._row(omega_rad_s)))

    def torque_range(self, omega_rad_s: float) -> tuple[float, float]:
        """(closed-throttle torque, full-throttle torque) [N m] at ``omega_rad_s``."""
        row = self._row(omega_rad_s)
        return float(row[0]), float(row[-1])

    def throttle_for(self, torque_nm: float, omega_rad_s: float) -> float:
        """Smallest throttle [deg] giving ``torque_nm`` (clamped to the map's throttle range)."""
        row = self._row(omega_rad_s)
        if torque_nm <= row[0]:
            return float(self.throttles_deg[0])
        if torque_nm >= row[-1]:
            return float(self.throttles_deg[-1])
        j = int(np.searchsorted(row, torque_nm, side="left"))
        t0, t1 = row[j - 1], row[j]
        f = 0.0 if t1 <= t0 else (torque_nm - t0) / (t1 - t0)
        return float(self.throttles_deg[j - 1] + f * (self.throttles_deg[j] - self.throttles_deg[j - 1]))


def analytic_map() -> EngineTorqueMap:
    """Placeholder map of a 2.4 l SI engine (~205 N m peak near 2500 rpm, thesis Fig 4.28) with a
    throttle characteristic saturating by ~40 deg and a friction/pumping drag of 15-40 N m."""
    speeds = np.linspace(50.0, 650.0, 13)
    thr = np.array([0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 15.0, 20.0, 25.0, 30.0, 40.0, 50.0, 70.0, 90.0])
    rpm = speeds * 30.0 / math.pi
    t_wot = 205.0 - 60.0 * ((rpm - 2500.0) / 3000.0) ** 2
    t_fric = 12.0 + 5.0e-3 * rpm
    open_frac = 1.0 - np.exp(-np.maximum(thr - 2.0, 0.0) / (6.0 + 2.0e-3 * rpm[:, None]))
    tq = t_wot[:, None] * open_frac - t_fric[:, None]
    return EngineTorqueMap(speeds, thr, tq, source="analytic placeholder")


def load_torque_map(path: Optional[Union[str, Path]] = None) -> EngineTorqueMap:
    """Map from YAML (default: config/torque_map.yaml if shipped, else the analytic placeholder)."""
    if path is None:
        res = resources.files("drive_cycle_node").joinpath("config", "torque_map.yaml")
        if not res.is_file():
            return analytic_map()
        text = res.read_text()
    else:
        p = Path(path)
        if not p.is_file():
            raise ValueError(f"torque_map: file not found: {p}")
        text = p.read_text()
    d = yaml.safe_load(text)
    try:
        speeds = np.asarray(d["speeds_rad_s"]["value"], dtype=float)
        thr = np.asarray(d["throttles_deg"]["value"], dtype=float)
        tq = np.asarray(d["torque_nm"]["value"], dtype=float)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"torque_map: missing field {exc}") from None
    return EngineTorqueMap(speeds, thr, tq, source=str(d.get("torque_nm", {}).get("source", "")))
