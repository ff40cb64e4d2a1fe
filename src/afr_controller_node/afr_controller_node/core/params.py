"""YAML parameter loading for the controller core (frozen, validated dataclasses).

Every YAML leaf is ``{value: ..., unit: ..., source: ...}`` (docs/ARCHITECTURE.md). Loading checks that each
field exists, is finite, and lies in its allowed range; a bad value raises ``ValueError`` naming the field.
"""
from __future__ import annotations

import dataclasses
import math
from importlib import resources
from typing import Any, Mapping

import yaml

CONFIG_PACKAGE = "afr_controller_node.config"
DEFAULT_CONFIG = "controllers.yaml"


def load_yaml(name_or_path: str | None = None) -> dict:
    """Load a controller YAML file: a path, or a file name inside ``afr_controller_node/config``."""
    name = name_or_path or DEFAULT_CONFIG
    if "/" in name:
        with open(name, encoding="utf-8") as fh:
            return yaml.safe_load(fh) or {}
    text = resources.files(CONFIG_PACKAGE).joinpath(name).read_text(encoding="utf-8")
    return yaml.safe_load(text) or {}


def leaf_value(section: str, key: str, leaf: Any) -> Any:
    """Unwrap a ``{value, unit, source}`` leaf (a bare value is accepted for overrides)."""
    if isinstance(leaf, Mapping):
        if "value" not in leaf:
            raise ValueError(f"{section}.{key}: missing 'value'")
        return leaf["value"]
    return leaf


def check_range(name: str, value: float, lo: float | None = None, hi: float | None = None,
                lo_open: bool = False) -> float:
    """Return ``float(value)`` if finite and inside [lo, hi] (or (lo, hi] with lo_open); else ValueError."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: not a number: {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {v!r}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ValueError(f"{name}: must be {'>' if lo_open else '>='} {lo}, got {v}")
    if hi is not None and v > hi:
        raise ValueError(f"{name}: must be <= {hi}, got {v}")
    return v


def build(cls, section_name: str, section: Mapping | None, overrides: Mapping | None = None):
    """Build dataclass ``cls`` from a YAML section (leaves unwrapped) plus plain-value overrides.

    Unknown keys raise ``ValueError`` (a typo in a YAML file must not be silently ignored); missing keys fall
    back to the dataclass defaults. ``cls.__post_init__`` does the range checks.
    """
    section = dict(section or {})
    names = {f.name for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, leaf in section.items():
        if key not in names:
            raise ValueError(f"{section_name}.{key}: unknown parameter")
        kwargs[key] = leaf_value(section_name, key, leaf)
    for key, val in (overrides or {}).items():
        if key not in names:
            raise ValueError(f"{section_name}.{key}: unknown parameter")
        kwargs[key] = val
    return cls(**kwargs)
