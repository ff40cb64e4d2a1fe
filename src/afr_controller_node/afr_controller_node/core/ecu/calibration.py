"""The `ecu` controller's calibration: what a calibrator identified on the test bench (issue 13).

This is the contract between the identification command (``afr-bench calibrate-ecu``, a bench lab tool) and the
controller (afr_controller_node.core.ecu). The controller never reads the plant's parameter files: every number
here was fitted from sensor-level signals (speed, MAP, MAF, IAT, throttle, lambda sensor) and the ECU's own
injector commands, and each leaf's ``source`` says how (``made_by`` records the command line).

Maps are over engine speed [rpm] x manifold pressure [Pa] (rows = speed breakpoints, columns = MAP breakpoints),
interpolated bilinearly and clamped at the edges (``interp2``). SI units inside; the YAML is ``{value, unit,
source}`` through the bench's one loader (afr_hil_common.params).

Models the maps parameterise (the ECU's own, from textbook mean-value forms):
- port air flow (speed density, thesis Eq 3.14):  mdot_air = ve(N, p) * V_d / (4 pi R T_man) * p_man * omega
- manifold (thesis Eq 3.13, isothermal):           dp/dt = R T_man / V_man * (mdot_throttle - mdot_air)
- wall film (X-tau, thesis Eqs 3.22-3.23):         dm/dt = X mdot_inj - m / tau,  mdot_cyl = (1-X) mdot_inj + m / tau
- lambda sensor (thesis Eq 3.49 + a lag):          dead time = transport_deg / (6 N), then 1 / (tau_s s + 1)
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from afr_hil_common.params import check_range, load, read_yaml

CONFIG_PACKAGE = "afr_controller_node.config"
DEFAULT_CALIBRATION = "ecu_calibration.yaml"
SECTION = "ecu_calibration"


def _f(default, unit: str):
    return field(default=default, metadata={"unit": unit})


@dataclass(frozen=True)
class EcuCalibration:
    """Identified ECU calibration (SI). See the module docstring for the models."""

    made_by: str = _f("hand-made placeholder", "-")          # command line that produced this file
    speed_axis_rpm: tuple[float, ...] = _f((800.0, 6000.0), "rpm")
    map_axis_pa: tuple[float, ...] = _f((2.0e4, 1.0e5), "Pa")
    ve_map: tuple[tuple[float, ...], ...] = _f(((0.85, 0.85), (0.85, 0.85)), "-")
    film_fraction_map: tuple[tuple[float, ...], ...] = _f(((0.6, 0.6), (0.6, 0.6)), "-")
    film_tau_map_s: tuple[tuple[float, ...], ...] = _f(((0.3, 0.3), (0.3, 0.3)), "s")
    manifold_volume_m3: float = _f(3.8e-3, "m^3")
    sensor_transport_deg: float = _f(720.0, "deg crank")
    sensor_tau_s: float = _f(0.1, "s")
    displacement_m3: float = _f(2.351e-3, "m^3")             # engine data sheet, not identified
    gas_constant_j_kg_k: float = _f(287.0, "J/(kg K)")
    afr_stoich: float = _f(14.68, "-")                        # fuel property the lambda sensor refers to

    def __post_init__(self):
        for name in ("speed_axis_rpm", "map_axis_pa"):
            ax = tuple(float(v) for v in getattr(self, name))
            if len(ax) < 2 or any(b <= a for a, b in zip(ax, ax[1:])):
                raise ValueError(f"{name}: needs at least 2 strictly increasing breakpoints, got {ax}")
            if not all(math.isfinite(v) and v > 0.0 for v in ax):
                raise ValueError(f"{name}: breakpoints must be finite and > 0, got {ax}")
            object.__setattr__(self, name, ax)
        shape = (len(self.speed_axis_rpm), len(self.map_axis_pa))
        for name, lo, hi in (("ve_map", 0.05, 2.0), ("film_fraction_map", 0.0, 0.95),
                             ("film_tau_map_s", 1e-3, 10.0)):
            rows = getattr(self, name)
            if len(rows) != shape[0] or any(len(r) != shape[1] for r in rows):
                raise ValueError(f"{name}: must be {shape[0]} rows (speeds) x {shape[1]} columns (MAP)")
            for i, r in enumerate(rows):
                for j, v in enumerate(r):
                    check_range(f"{name}[{i}][{j}]", v, lo, hi)
            object.__setattr__(self, name, tuple(tuple(float(v) for v in r) for r in rows))
        check_range("manifold_volume_m3", self.manifold_volume_m3, 0.0, 0.1, lo_open=True)
        check_range("sensor_transport_deg", self.sensor_transport_deg, 0.0, 5000.0)
        check_range("sensor_tau_s", self.sensor_tau_s, 0.0, 2.0)
        check_range("displacement_m3", self.displacement_m3, 0.0, 0.02, lo_open=True)
        check_range("gas_constant_j_kg_k", self.gas_constant_j_kg_k, 0.0, 1e4, lo_open=True)
        check_range("afr_stoich", self.afr_stoich, 5.0, 30.0)

    # ---- map lookups ----
    def ve(self, speed_rpm: float, p_man_pa: float) -> float:
        return interp2(self.speed_axis_rpm, self.map_axis_pa, self.ve_map, speed_rpm, p_man_pa)

    def film_fraction(self, speed_rpm: float, p_man_pa: float) -> float:
        return interp2(self.speed_axis_rpm, self.map_axis_pa, self.film_fraction_map, speed_rpm, p_man_pa)

    def film_tau_s(self, speed_rpm: float, p_man_pa: float) -> float:
        return interp2(self.speed_axis_rpm, self.map_axis_pa, self.film_tau_map_s, speed_rpm, p_man_pa)


def interp2(xs: tuple, ys: tuple, table: tuple, x: float, y: float) -> float:
    """Bilinear interpolation of ``table[i][j]`` at (x, y), clamped to the axes' ends (no extrapolation)."""
    i, fx = _locate(xs, x)
    j, fy = _locate(ys, y)
    t0, t1 = table[i], table[i + 1]
    return ((1 - fx) * ((1 - fy) * t0[j] + fy * t0[j + 1])
            + fx * ((1 - fy) * t1[j] + fy * t1[j + 1]))


def _locate(axis: tuple, v: float) -> tuple[int, float]:
    """Index of the interval holding v and the fraction within it (clamped; NaN -> first breakpoint)."""
    n = len(axis)
    if not v >= axis[0]:
        return 0, 0.0
    if v >= axis[-1]:
        return n - 2, 1.0
    i = min(int(np.searchsorted(axis, v, side="right")) - 1, n - 2)
    return i, (v - axis[i]) / (axis[i + 1] - axis[i])


def load_calibration(source: str | Path | Mapping | None = None) -> EcuCalibration:
    """Load and validate: a path, a file name in ``afr_controller_node/config`` (None = the shipped one), or a
    parsed document. The document has one top-level section ``ecu_calibration``."""
    if isinstance(source, Mapping):
        doc = source
    else:
        name = str(source) if source else DEFAULT_CALIBRATION
        doc = read_yaml(name) if ("/" in name or Path(name).is_file()) else \
            read_yaml(package=CONFIG_PACKAGE, resource=name)
    if not isinstance(doc, Mapping) or SECTION not in doc or set(doc) != {SECTION}:
        raise ValueError(f"{SECTION}: the calibration file must have exactly one top-level section {SECTION!r}")
    return load(EcuCalibration, doc[SECTION], SECTION)


UNITS = {"made_by": "-", "speed_axis_rpm": "rpm", "map_axis_pa": "Pa", "ve_map": "-", "film_fraction_map": "-",
         "film_tau_map_s": "s", "manifold_volume_m3": "m^3", "sensor_transport_deg": "deg crank",
         "sensor_tau_s": "s", "displacement_m3": "m^3", "gas_constant_j_kg_k": "J/(kg K)", "afr_stoich": "-"}


def calibration_document(cal: EcuCalibration, sources: Mapping[str, str]) -> dict[str, Any]:
    """The YAML document for ``cal``; ``sources`` gives every field's ``source`` text (all fields required)."""
    missing = [k for k in UNITS if not str(sources.get(k, "")).strip()]
    if missing:
        raise ValueError(f"{SECTION}: a source is needed for {', '.join(missing)}")
    body = {}
    for name, unit in UNITS.items():
        v = getattr(cal, name)
        if isinstance(v, tuple):
            v = [list(r) if isinstance(r, tuple) else r for r in v]
        body[name] = {"value": v, "unit": unit, "source": str(sources[name])}
    return {SECTION: body}


def write_calibration(path: str | Path, cal: EcuCalibration, sources: Mapping[str, str]) -> Path:
    """Write ``cal`` as a loadable YAML file (round trip: ``load_calibration(path) == cal``)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(calibration_document(cal, sources), sort_keys=False, width=120,
                          default_flow_style=None)
    p.write_text("# ECU calibration identified on the bench (afr-bench calibrate-ecu); see made_by.\n" + text,
                 encoding="utf-8")
    return p


__all__ = ["EcuCalibration", "interp2", "load_calibration", "calibration_document", "write_calibration",
           "DEFAULT_CALIBRATION", "SECTION"]
