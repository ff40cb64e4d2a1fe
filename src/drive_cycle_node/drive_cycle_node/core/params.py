"""Vehicle, driveline and driver parameters (thesis table 4.2) as frozen, validated dataclasses.

YAML layout: every leaf is ``{value: ..., unit: ..., source: ...}`` (see config/vehicle.yaml). Invalid or
missing values raise ``ValueError`` naming the field.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any, Optional, Union

import yaml


def _read_yaml(path: Optional[Union[str, Path]], default_name: str) -> dict:
    if path is None:
        text = resources.files("drive_cycle_node").joinpath("config", default_name).read_text()
        where = default_name
    else:
        p = Path(path)
        if not p.is_file():
            raise ValueError(f"config: file not found: {p}")
        text, where = p.read_text(), str(p)
    data = yaml.safe_load(text)
    if not isinstance(data, dict):
        raise ValueError(f"config: {where} is not a mapping")
    return data


def _value(section: dict, section_name: str, key: str) -> Any:
    field = f"{section_name}.{key}"
    if key not in section:
        raise ValueError(f"{field}: missing")
    leaf = section[key]
    if not isinstance(leaf, dict) or "value" not in leaf or "unit" not in leaf or "source" not in leaf:
        raise ValueError(f"{field}: must be {{value, unit, source}}, got {leaf!r}")
    return leaf["value"]


def _number(x: Any, field: str, lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
        raise ValueError(f"{field}: must be a finite number, got {x!r}")
    x = float(x)
    if x < lo or x > hi or (lo_open and x <= lo):
        rng = f"({lo}, {hi}]" if lo_open else f"[{lo}, {hi}]"
        raise ValueError(f"{field}: {x} outside {rng}")
    return x


@dataclass(frozen=True)
class VehicleParams:
    """Longitudinal vehicle + driveline (Eqs 4.1-4.5). SI units; ratios/efficiencies dimensionless."""

    mass_kg: float = 1380.0
    drag_coefficient: float = 0.32
    frontal_area_m2: float = 2.0
    air_density_kg_m3: float = 1.225
    rolling_coefficient: float = 0.013
    gravity_m_s2: float = 9.80665
    tire_radius_m: float = 0.25
    wheel_inertia_kg_m2: float = 0.01   # per wheel
    n_wheels: int = 4
    output_shaft_inertia_kg_m2: float = 0.1
    gear_ratios: tuple = (3.42, 2.14, 1.45, 1.03, 0.77)
    gear_efficiencies: tuple = (0.98, 0.98, 0.98, 0.98, 0.98)
    final_drive_ratio: float = 4.06
    final_drive_efficiency: float = 0.98
    engine_inertia_kg_m2: float = 0.1
    idle_speed_rad_s: float = 850.0 * math.pi / 30.0
    max_engine_speed_rad_s: float = 5500.0 * math.pi / 30.0

    def __post_init__(self) -> None:
        positive = ("mass_kg", "drag_coefficient", "frontal_area_m2", "air_density_kg_m3", "gravity_m_s2",
                    "tire_radius_m", "final_drive_ratio", "idle_speed_rad_s", "max_engine_speed_rad_s")
        for name in positive:
            _number(getattr(self, name), name, 0.0, lo_open=True)
        for name in ("rolling_coefficient",):
            _number(getattr(self, name), name, 0.0, 0.1)
        for name in ("wheel_inertia_kg_m2", "output_shaft_inertia_kg_m2", "engine_inertia_kg_m2"):
            _number(getattr(self, name), name, 0.0)
        _number(self.final_drive_efficiency, "final_drive_efficiency", 0.0, 1.0, lo_open=True)
        if isinstance(self.n_wheels, bool) or not isinstance(self.n_wheels, int) or self.n_wheels < 1:
            raise ValueError(f"n_wheels: must be a positive integer, got {self.n_wheels!r}")
        if len(self.gear_ratios) < 1 or len(self.gear_ratios) != len(self.gear_efficiencies):
            raise ValueError("gear_ratios: must be non-empty and as long as gear_efficiencies")
        for i, (g, e) in enumerate(zip(self.gear_ratios, self.gear_efficiencies), start=1):
            _number(g, f"gear_ratios[{i}]", 0.0, lo_open=True)
            _number(e, f"gear_efficiencies[{i}]", 0.0, 1.0, lo_open=True)
        if any(a <= b for a, b in zip(self.gear_ratios, self.gear_ratios[1:])):
            raise ValueError(f"gear_ratios: must decrease from 1st to top gear, got {self.gear_ratios}")
        if self.max_engine_speed_rad_s <= self.idle_speed_rad_s:
            raise ValueError("max_engine_speed_rad_s: must exceed idle_speed_rad_s")

    @property
    def n_gears(self) -> int:
        return len(self.gear_ratios)

    def total_ratio(self, gear: int) -> float:
        """Engine speed / wheel speed in ``gear`` (1-based) [-]."""
        self._check_gear(gear)
        return self.gear_ratios[gear - 1] * self.final_drive_ratio

    def total_efficiency(self, gear: int) -> float:
        """Gear x final-drive efficiency [-] (lumped, applied to the transmitted torque)."""
        self._check_gear(gear)
        return self.gear_efficiencies[gear - 1] * self.final_drive_efficiency

    def _check_gear(self, gear: int) -> None:
        if not 1 <= gear <= self.n_gears:
            raise ValueError(f"gear: {gear} outside 1..{self.n_gears}")


@dataclass(frozen=True)
class DriverParams:
    """Driver-model tuning (see driver.py)."""

    band_kmh: float = 2.0
    band_time_tol_s: float = 0.0
    kp_1_s: float = 1.2
    ki_1_s2: float = 0.3
    preview_s: float = 0.3
    idle_throttle_deg: float = 8.58
    launch_speed_rad_s: float = 130.0
    clutch_max_torque_nm: float = 150.0
    engage_torque_nm: float = 80.0
    shift_open_s: float = 0.2
    lock_slip_rad_s: float = 1.0
    open_margin_rad_s: float = 8.0

    def __post_init__(self) -> None:
        for f in fields(self):
            _number(getattr(self, f.name), f.name, 0.0)
        _number(self.band_kmh, "band_kmh", 0.0, lo_open=True)
        _number(self.idle_throttle_deg, "idle_throttle_deg", 0.0, 90.0)
        _number(self.clutch_max_torque_nm, "clutch_max_torque_nm", 0.0, lo_open=True)
        _number(self.engage_torque_nm, "engage_torque_nm", 0.0, lo_open=True)
        _number(self.lock_slip_rad_s, "lock_slip_rad_s", 0.0, lo_open=True)


_VEHICLE_MAP = {
    # field: (section, key)
    "mass_kg": ("vehicle", "mass_kg"),
    "drag_coefficient": ("vehicle", "drag_coefficient"),
    "frontal_area_m2": ("vehicle", "frontal_area_m2"),
    "air_density_kg_m3": ("vehicle", "air_density_kg_m3"),
    "rolling_coefficient": ("vehicle", "rolling_coefficient"),
    "gravity_m_s2": ("vehicle", "gravity_m_s2"),
    "tire_radius_m": ("tire", "radius_m"),
    "wheel_inertia_kg_m2": ("tire", "wheel_inertia_kg_m2"),
    "n_wheels": ("tire", "n_wheels"),
    "output_shaft_inertia_kg_m2": ("transmission", "output_shaft_inertia_kg_m2"),
    "gear_ratios": ("transmission", "gear_ratios"),
    "gear_efficiencies": ("transmission", "gear_efficiencies"),
    "final_drive_ratio": ("transmission", "final_drive_ratio"),
    "final_drive_efficiency": ("transmission", "final_drive_efficiency"),
    "engine_inertia_kg_m2": ("engine", "inertia_kg_m2"),
    "idle_speed_rad_s": ("engine", "idle_speed_rad_s"),
    "max_engine_speed_rad_s": ("engine", "max_speed_rad_s"),
}


def _section(data: dict, name: str) -> dict:
    sec = data.get(name)
    if not isinstance(sec, dict):
        raise ValueError(f"{name}: section missing")
    return sec


def load_vehicle_params(path: Optional[Union[str, Path]] = None) -> tuple[VehicleParams, DriverParams]:
    """Load (VehicleParams, DriverParams) from YAML (default: config/vehicle.yaml)."""
    data = _read_yaml(path, "vehicle.yaml")
    kw: dict[str, Any] = {}
    for fname, (sec, key) in _VEHICLE_MAP.items():
        v = _value(_section(data, sec), sec, key)
        if fname in ("gear_ratios", "gear_efficiencies"):
            if not isinstance(v, (list, tuple)):
                raise ValueError(f"{sec}.{key}: must be a list")
            v = tuple(_number(x, f"{sec}.{key}[{i}]") for i, x in enumerate(v))
        elif fname == "n_wheels":
            if isinstance(v, bool) or not isinstance(v, int):
                raise ValueError(f"{sec}.{key}: must be an integer, got {v!r}")
        else:
            v = _number(v, f"{sec}.{key}")
        kw[fname] = v
    vehicle = VehicleParams(**kw)
    drv = data.get("driver", {})
    dkw = {f.name: _number(_value(drv, "driver", f.name), f"driver.{f.name}")
           for f in fields(DriverParams) if f.name in drv}
    return vehicle, DriverParams(**dkw)
