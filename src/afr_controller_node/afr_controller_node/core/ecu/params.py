"""Design parameters of the ``ecu`` controller (config/ecu.yaml): the engineer's choices, not identified values.

Identified values (maps, volumes, sensor delay) are the calibration (calibration.py). Every leaf of the YAML is
``{value, unit, source}`` through the bench's one loader; a bad value raises ValueError naming its key.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from afr_hil_common.params import check_range, load, read_yaml

from ..base import param

CONFIG_PACKAGE = "afr_controller_node.config"
DEFAULT_CONFIG = "ecu.yaml"
SECTION = "ecu"


@dataclass(frozen=True)
class EcuParams:
    """Air prediction, closed loop, adaptive trims and hand-over of the ecu controller (SI units)."""

    # air-charge prediction: mean port air over [t + delay, t + delay + window]
    injection_delay_s: float = param(0.0, "s")            # injection-to-intake delay beyond the ZOH step
    air_window_s: float = param(0.01, "s")                # averaging window (one control step)
    map_correction_gain: float = param(1.0, "-")          # Luenberger gain of the MAP observer per step (0..1)
    ambient_pressure_pa: float = param(1.0e5, "Pa")       # throttle upstream pressure for MAF(p); 0 = MAF held
    # short-term trim (delay-compensated estimator of the fuel-path error)
    st_tau_per_delay: float = param(1.0, "-")             # trim time constant / mean sensor delay (N)
    st_tau_min_s: float = param(0.1, "s")                # floor of that time constant
    st_low_load_pa: float = param(3.0e4, "Pa")            # below this MAP the trim runs slower (weak exhaust)
    st_low_load_factor: float = param(2.0, "-")           # time-constant factor at and below st_low_load_pa
    st_limit: float = param(0.25, "-")                    # |short-term trim| bound
    # long-term trims (speed x MAP grid, bilinear)
    lt_speed_axis_rpm: tuple = param((800.0, 1500.0, 2500.0, 3500.0, 4500.0, 6000.0), "rpm")
    lt_map_axis_pa: tuple = param((2.0e4, 3.0e4, 4.0e4, 5.0e4, 6.0e4, 7.0e4, 8.0e4, 9.0e4, 1.0e5), "Pa")
    lt_tau_s: float = param(3.0, "s")                     # time constant of absorbing the short-term trim
    lt_limit: float = param(0.25, "-")                    # |long-term trim| bound per cell
    total_limit: float = param(0.35, "-")                 # |short + long| bound
    trims_path: str = param("", "file")                   # "" = no persistence
    # plausibility of the comparison (else the trims hold)
    model_lambda_min: float = param(0.8, "-")
    model_lambda_max: float = param(1.3, "-")
    # bumpless take-over
    handover_tau_s: float = param(0.3, "s")

    def __post_init__(self):
        check_range("injection_delay_s", self.injection_delay_s, 0.0, 0.2)
        check_range("air_window_s", self.air_window_s, 0.0, 0.2)
        check_range("map_correction_gain", self.map_correction_gain, 0.0, 1.0)
        check_range("ambient_pressure_pa", self.ambient_pressure_pa, 0.0, 2.0e5)
        check_range("st_tau_per_delay", self.st_tau_per_delay, 0.0, 100.0, lo_open=True)
        check_range("st_tau_min_s", self.st_tau_min_s, 0.0, 100.0)
        check_range("st_low_load_pa", self.st_low_load_pa, 0.0, 2.5e5)
        check_range("st_low_load_factor", self.st_low_load_factor, 1.0, 100.0)
        check_range("st_limit", self.st_limit, 0.0, 0.9)
        check_range("lt_tau_s", self.lt_tau_s, 0.0, 1e5, lo_open=True)
        check_range("lt_limit", self.lt_limit, 0.0, 0.9)
        check_range("total_limit", self.total_limit, 0.0, 0.9)
        check_range("model_lambda_min", self.model_lambda_min, 0.1, 10.0)
        check_range("model_lambda_max", self.model_lambda_max, self.model_lambda_min, 10.0, lo_open=True)
        check_range("handover_tau_s", self.handover_tau_s, 0.0, 100.0)
        for name in ("lt_speed_axis_rpm", "lt_map_axis_pa"):
            ax = tuple(float(check_range(f"{name}[{i}]", v, 0.0, None, lo_open=True))
                       for i, v in enumerate(getattr(self, name)))
            if len(ax) < 2 or any(b <= a for a, b in zip(ax, ax[1:])):
                raise ValueError(f"{name}: needs at least 2 strictly increasing breakpoints, got {ax}")
            object.__setattr__(self, name, ax)
        if not isinstance(self.trims_path, str):
            raise ValueError(f"trims_path: must be a string, got {self.trims_path!r}")


def load_ecu_params(config: str | Mapping | None = None,
                    overrides: Mapping[str, Any] | None = None) -> EcuParams:
    """Load config/ecu.yaml (None), a file name in the config package, a path, or a parsed document (one
    top-level section ``ecu``); ``overrides`` are plain values by field name."""
    if isinstance(config, Mapping):
        doc = config
    else:
        name = str(config) if config else DEFAULT_CONFIG
        doc = read_yaml(name) if "/" in name else read_yaml(package=CONFIG_PACKAGE, resource=name)
    if not isinstance(doc, Mapping) or set(doc) != {SECTION}:
        raise ValueError(f"{SECTION}: the file must have exactly one top-level section {SECTION!r}")
    return load(EcuParams, doc[SECTION], SECTION, overrides)
