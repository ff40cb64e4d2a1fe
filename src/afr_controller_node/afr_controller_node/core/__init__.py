"""ROS-free AFR controller core: feedforward + PID, fuzzy-PID, NN (thesis chapters 5-6) and the production-style
``ecu`` controller (core/ecu, issue 13).

``make_controller(kind, config)`` builds a controller from a YAML config (default ``config/controllers.yaml``),
always behind the ECU base functions (overrun fuel cut, rev limiter: ecu_functions.EcuBaseFunctions). The ``ecu``
kind also reads its design parameters (``config/ecu.yaml``) and its identified calibration
(``config/ecu_calibration.yaml``, written by ``afr-bench calibrate-ecu``).
"""
from __future__ import annotations

from .base import AfrController, CleanSensors, SensorLike, clean_sensors
from .ecu_functions import EcuBaseFunctions, EcuFunctionsParams
from .feedforward import Feedforward, FeedforwardParams
from .fuzzy import FuzzyParams, FuzzyPidController
from .nn import NnController, NnParams, NnWeights, load_weights
from .params import ControllersConfig, config_as_dict, load_config, load_yaml
from .pid import PidController, PidParams, thesis_gains_relative

KINDS = ("pid", "fuzzy_pid", "nn", "ecu")


def load_params(config: str | dict | None = None, overrides: dict | None = None) -> dict:
    """All parameter sections as frozen dataclasses: {'feedforward', 'pid', 'fuzzy', 'nn', 'ecu_functions'}.

    ``config``: a file name in ``afr_controller_node/config``, a path, or the parsed document (None = shipped
    controllers.yaml); every field must be present. ``overrides`` maps section -> {field: plain value} (e.g.
    tuned gains, a desired AFR for a test). A bad value raises ValueError starting with its key path.
    """
    return config_as_dict(load_config(config, overrides))


def make_controller(kind: str, config: str | dict | None = None, overrides: dict | None = None,
                    nn_weights: NnWeights | None = None, ecu_calibration=None, ecu_config=None, diagnosis=None):
    """Build the controller ``kind`` (pid | fuzzy_pid | nn | ecu) from the YAML config, wrapped in the ECU base
    functions of its ``ecu_functions`` section (every kind: the one place that decides fuel cuts).

    ``overrides["ecu"]`` (plain values by field) and ``ecu_config`` (file name, path or document; None = the
    shipped ecu.yaml) set the ``ecu`` kind's design parameters; ``ecu_calibration`` is an ``EcuCalibration``, a
    path or None (the shipped calibration). ``diagnosis``: ``DiagnosisParams`` (None = config/diagnosis.yaml)."""
    overrides = dict(overrides or {})
    ecu_overrides = overrides.pop("ecu", None)
    p = load_params(config, overrides)
    if kind == "ecu":
        from .ecu import EcuCalibration, EcuController, load_calibration, load_ecu_params

        cal = ecu_calibration if isinstance(ecu_calibration, EcuCalibration) else load_calibration(ecu_calibration)
        inner = EcuController(load_ecu_params(ecu_config, ecu_overrides), cal, p["feedforward"])
    else:
        if ecu_overrides:
            raise ValueError(f"ecu: parameters given for controller kind {kind!r}")
        inner = _make_inner(kind, p, nn_weights)
    return EcuBaseFunctions(inner, p["ecu_functions"], diagnosis)


def _make_inner(kind: str, p: dict, nn_weights: NnWeights | None):
    if kind == "pid":
        return PidController(p["pid"], p["feedforward"])
    if kind == "fuzzy_pid":
        return FuzzyPidController(p["pid"], p["fuzzy"], p["feedforward"])
    if kind == "nn":
        return NnController(p["nn"], p["feedforward"], weights=nn_weights)
    raise ValueError(f"controller: unknown kind {kind!r} (expected one of {', '.join(KINDS)})")


__all__ = ["AfrController", "CleanSensors", "SensorLike", "clean_sensors", "EcuBaseFunctions", "EcuFunctionsParams",
           "Feedforward", "FeedforwardParams",
           "FuzzyParams", "FuzzyPidController", "NnController", "NnParams", "NnWeights", "load_weights",
           "PidController", "PidParams", "thesis_gains_relative", "KINDS", "load_params", "make_controller",
           "ControllersConfig", "load_config", "load_yaml"]
