"""Scenario resolution: one string -> an input profile.

* a cycle name (``ece15``, ``nedc``, ``ftp75``, ... see ``cycles.cycle_names()``) -> ``DriveCycleProfile``;
* a dyno profile name (``step_5_3_3``, ``fig4_29`` ... ``fig6_27_speed``, see ``profiles.profile_names()``);
* ``random`` / ``random:seed=3,duration=500``;  ``constant:throttle=20,load=80`` or ``constant:throttle=20,rpm=2000``;
* a CSV path: a speed trace (``time_s,speed_kmh``) -> drive cycle, a dyno profile
  (``time_s,throttle_deg,load_torque_nm|speed_rpm``) -> ``CsvProfile``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

from .cycles import load_cycle, resolve_cycle_name
from .drive_cycle import DriveCycleProfile
from .gearbox import make_gear_strategy
from .params import load_vehicle_params
from .profiles import PROFILE_FACTORIES, CsvProfile, RandomProfile, constant_profile, profile_names
from .torque_map import EngineTorqueMap, load_torque_map


def _kv(arg: str) -> dict[str, str]:
    out = {}
    for part in filter(None, arg.split(",")):
        if "=" not in part:
            raise ValueError(f"scenario: expected key=value, got {part!r}")
        k, v = part.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def make_scenario(scenario: str, vehicle_yaml: Optional[str] = None, gear_strategy: Optional[str] = None,
                  control_dt_s: float = 0.01, torque_map: Optional[EngineTorqueMap] = None,
                  engine_inertia_kg_m2: Optional[float] = None) -> Any:
    """Build the profile for ``scenario`` (see module docstring). Raises ValueError if unknown."""
    name, _, arg = scenario.partition(":")
    key = name.strip().lower()
    tmap = torque_map or load_torque_map()
    if resolve_cycle_name(key) is not None or (key.endswith(".csv") and _is_speed_trace(name)):
        cycle = load_cycle(name.strip())
        vp, dp = load_vehicle_params(vehicle_yaml)
        strategy = make_gear_strategy(cycle, gear_strategy)
        return DriveCycleProfile(cycle, strategy, vp, dp, tmap, control_dt_s=control_dt_s,
                                 engine_inertia_kg_m2=engine_inertia_kg_m2)
    if key.endswith(".csv"):
        return CsvProfile(name.strip())
    if key == "random":
        kv = _kv(arg)
        return RandomProfile(duration_s=float(kv.get("duration", 200.0)), seed=int(kv.get("seed", 0)),
                             torque_map=tmap)
    if key == "constant":
        kv = _kv(arg)
        th = float(kv.get("throttle", 20.0))
        dur = float(kv.get("duration", 30.0))
        if "rpm" in kv:
            return constant_profile(th, speed_rpm=float(kv["rpm"]), duration_s=dur)
        return constant_profile(th, load_torque_nm=float(kv.get("load", 50.0)), duration_s=dur)
    if key in PROFILE_FACTORIES:
        return PROFILE_FACTORIES[key]()
    raise ValueError(f"scenario: unknown {scenario!r}; cycles: see cycle_names(); profiles: {profile_names()}; "
                     "or a CSV path")


def _is_speed_trace(path: str) -> bool:
    p = Path(path.strip())
    if not p.is_file():
        raise ValueError(f"scenario: file not found: {path}")
    with p.open() as fh:
        for line in fh:
            if line.strip() and not line.lstrip().startswith("#"):
                header = [h.strip().lower() for h in line.split(",")]
                return "speed_kmh" in header or "speed_mps" in header
    return False
