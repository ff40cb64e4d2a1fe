"""The shipped engine file (config/4g64.yaml) through the one {value, unit, source} loader.

Success means: the file loads, every leaf is a full {value, unit, source} entry; and for every leaf of that file a
missing unit, an unknown key next to it, a NaN value and an out-of-range value each raise a ValueError whose
message starts with that leaf's dotted key path (so a user knows which line to fix). ``with_changes`` applies
the same checks.
"""
from __future__ import annotations

import copy
import dataclasses
import typing
import math
from importlib import resources

import pytest
import yaml

from engine_plant_node.core import EngineParams, load_engine_params, params_from_dict, with_changes
from engine_plant_node.core.params import pack

LEAF = {"value", "unit", "source"}
UNBOUNDED = {"name", "torque.ti", "torque.is", "torque.m", "torque.ma", "torque.i", "torque.fp"}


def _doc() -> dict:
    return yaml.safe_load(resources.files("engine_plant_node").joinpath("config/4g64.yaml").read_text())


def _leaves(node, path=""):
    """(dotted path, leaf mapping) of every {value, unit, source} entry."""
    if isinstance(node, dict) and set(node) == LEAF:
        yield path, node
        return
    assert isinstance(node, dict), f"{path}: neither a section nor a {{value, unit, source}} leaf: {node!r}"
    for k, v in node.items():
        yield from _leaves(v, f"{path}.{k}" if path else str(k))


def _n_fields(cls) -> int:
    hints = typing.get_type_hints(cls)
    return sum(_n_fields(t) if isinstance(t, type) and dataclasses.is_dataclass(t) else 1 for t in hints.values())


def _sections(doc):
    return [""] + [k for k, v in doc.items() if isinstance(v, dict) and set(v) != LEAF]


def _leaf_in(doc, path):
    node = doc
    for k in path.split("."):
        node = node[k]
    return node


LEAF_PATHS = [p for p, _ in _leaves(_doc())]
NUMERIC_SCALARS = [p for p in LEAF_PATHS if p not in UNBOUNDED]


def _raises_at(doc, path):
    with pytest.raises(ValueError) as exc:
        params_from_dict(doc)
    assert str(exc.value).startswith(path + ":"), str(exc.value)


def test_shipped_file_loads_and_every_leaf_is_complete():
    doc = _doc()
    leaves = dict(_leaves(doc))
    assert len(leaves) == _n_fields(EngineParams)   # one leaf per parameter (a bare value would fail _leaves)
    for path, leaf in leaves.items():
        assert isinstance(leaf["unit"], str) and leaf["unit"].strip(), path
        assert isinstance(leaf["source"], str) and leaf["source"].strip(), path
    p = load_engine_params()
    assert p == params_from_dict(doc)
    assert p.name.startswith("Mitsubishi 4G64")
    assert p.torque.is_ == (1.00437, -0.00071, 0.00022)    # the YAML key "is" fills the field is_
    assert isinstance(p.manifold.n_cyl, int) and isinstance(p.ambient.p_amb_pa, float)
    assert pack(p).shape[0] > 0


@pytest.mark.parametrize("path", LEAF_PATHS)
def test_missing_unit_names_the_key(path):
    doc = _doc()
    del _leaf_in(doc, path)["unit"]
    _raises_at(doc, path)


@pytest.mark.parametrize("section", _sections(_doc()))
def test_unknown_key_names_the_key(section):
    doc = _doc()
    (doc[section] if section else doc)["bogus_m"] = {"value": 1.0, "unit": "m", "source": "typo"}
    _raises_at(doc, f"{section}.bogus_m" if section else "bogus_m")


@pytest.mark.parametrize("path", [p for p in LEAF_PATHS if p != "name"])
def test_nan_value_names_the_key(path):
    doc = _doc()
    leaf = _leaf_in(doc, path)
    if isinstance(leaf["value"], list):
        leaf["value"][1] = math.nan
        _raises_at(doc, f"{path}[1]")
    else:
        leaf["value"] = math.nan
        _raises_at(doc, path)


@pytest.mark.parametrize("path", NUMERIC_SCALARS)
@pytest.mark.parametrize("sign", [1, -1])
def test_out_of_range_value_names_the_key(path, sign):
    """Every bounded parameter rejects +-1e9 (int for integer fields) with its own key path first."""
    doc = _doc()
    leaf = _leaf_in(doc, path)
    leaf["value"] = sign * (10 ** 9 if isinstance(leaf["value"], int) else 1e9)
    _raises_at(doc, path)


@pytest.mark.parametrize("path,value,why", [
    ("special.protection_rpm", 7600.0, "above the integrator ceiling crankshaft.speed_max_rpm = 7500"),
    ("special.idle_governor_enabled", 1, "not a bool"),
    ("throttle.shaft_m", 0.03, "more than half the 50 mm bore"),
    ("special.restart_rpm", 300.0, "below stall_rpm = 350"),
    ("torque.is", [1.0, 0.0], "two of three coefficients"),
    ("manifold.n_cyl", 4.5, "not an integer"),
    ("sensor.lambda_max", "high", "not a number"),
])
def test_cross_field_and_type_errors_name_the_key(path, value, why):
    doc = _doc()
    _leaf_in(doc, path)["value"] = value
    _raises_at(doc, path)


def test_empty_sensor_range_names_the_key():
    doc = _doc()
    doc["sensor"]["lambda_min"]["value"] = doc["sensor"]["lambda_max"]["value"] = 1.0
    _raises_at(doc, "sensor.lambda_min")


def test_wrong_unit_and_incomplete_leaf_name_the_key():
    doc = _doc()
    doc["ambient"]["p_amb_pa"]["unit"] = "kPa"           # the value is in Pa: a kPa file would be off by 1000
    _raises_at(doc, "ambient.p_amb_pa")
    doc = _doc()
    doc["fuel"]["tau_film_s"] = 0.3                       # a bare number has no unit and no source
    _raises_at(doc, "fuel.tau_film_s")
    doc = _doc()
    del doc["crankshaft"]["i_eff_kg_m2"]["source"]
    _raises_at(doc, "crankshaft.i_eff_kg_m2")
    doc = _doc()
    del doc["delays"]
    _raises_at(doc, "delays")


def test_file_on_disk_reports_its_errors(tmp_path):
    doc = _doc()
    doc["throttle"]["cd"]["value"] = 1.5
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    with pytest.raises(ValueError, match=r"^throttle\.cd: 1\.5 is above"):
        load_engine_params(bad)
    with pytest.raises(ValueError, match="cannot read"):
        load_engine_params(tmp_path / "missing.yaml")
    good = tmp_path / "good.yaml"
    good.write_text(yaml.safe_dump(_doc()))
    assert load_engine_params(good) == load_engine_params()


def test_with_changes_checks_like_the_loader(params):
    q = with_changes(params, fuel={"tau_film_s": 0.2}, dt_s=2e-3)
    assert (q.fuel.tau_film_s, q.dt_s, params.fuel.tau_film_s) == (0.2, 2e-3, 0.3)
    assert q.throttle is params.throttle                  # untouched sections are shared
    for changes, path in [({"fuel": {"tau_film_s": -1.0}}, "fuel.tau_film_s"),
                          ({"fuel": {"tau_film_s": math.nan}}, "fuel.tau_film_s"),
                          ({"fuel": {"tau_flim_s": 0.2}}, "fuel.tau_flim_s"),
                          ({"manifold": {"n_cyl": 2.5}}, "manifold.n_cyl"),
                          ({"special": {"protection_rpm": 8000.0}}, "special.protection_rpm"),
                          ({"dt_s": 1.0}, "dt_s")]:
        with pytest.raises(ValueError) as exc:
            with_changes(params, **copy.deepcopy(changes))
        assert str(exc.value).startswith(path + ":"), str(exc.value)
