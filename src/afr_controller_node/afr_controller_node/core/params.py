"""Controller parameter files: ``config/controllers.yaml`` through the bench's one loader (afr_hil_common.params).

Every YAML leaf is ``{value: ..., unit: ..., source: ...}`` (docs/ARCHITECTURE.md) and every field must be in the
file: a missing or unknown key, a wrong unit, a non-finite or out-of-range value raises ``ValueError`` starting
with its dotted key path (``pid.kp: ...``). Ranges live in each dataclass's ``__post_init__``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from afr_hil_common.params import load, read_yaml

from .ecu_functions import EcuFunctionsParams
from .feedforward import FeedforwardParams
from .fuzzy import FuzzyParams
from .nn import NnParams
from .pid import PidParams

CONFIG_PACKAGE = "afr_controller_node.config"
DEFAULT_CONFIG = "controllers.yaml"
SECTIONS = ("feedforward", "pid", "fuzzy", "nn", "ecu_functions")


@dataclass(frozen=True)
class ControllersConfig:
    """The whole controllers.yaml: one section per parameter dataclass."""

    feedforward: FeedforwardParams = field(default_factory=FeedforwardParams)
    pid: PidParams = field(default_factory=PidParams)
    fuzzy: FuzzyParams = field(default_factory=FuzzyParams)
    nn: NnParams = field(default_factory=NnParams)
    ecu_functions: EcuFunctionsParams = field(default_factory=EcuFunctionsParams)


def load_yaml(name_or_path: str | None = None) -> dict:
    """The raw parsed document: a path (contains '/'), or a file name inside ``afr_controller_node/config``."""
    name = name_or_path or DEFAULT_CONFIG
    doc = read_yaml(name) if "/" in name else read_yaml(package=CONFIG_PACKAGE, resource=name)
    return doc or {}


def load_config(config: str | Mapping | None = None,
                overrides: Mapping[str, Mapping[str, Any]] | None = None) -> ControllersConfig:
    """Load and validate a config (file name, path, or an already parsed document) plus plain-value overrides
    (section -> {field: value}, e.g. tuned gains or a test's desired AFR)."""
    doc = config if isinstance(config, Mapping) else load_yaml(config)
    return load(ControllersConfig, doc, "", overrides)


def config_as_dict(cfg: ControllersConfig) -> dict:
    """Section name -> frozen dataclass (what ``load_params`` has always returned)."""
    return {name: getattr(cfg, name) for name in SECTIONS}


__all__ = ["CONFIG_PACKAGE", "DEFAULT_CONFIG", "SECTIONS", "ControllersConfig", "load_yaml", "load_config",
           "config_as_dict"]
