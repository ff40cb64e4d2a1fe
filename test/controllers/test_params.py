"""Controller parameters through the bench's one YAML loader (afr_hil_common.params).

Success means: the shipped controllers.yaml loads completely and equals the dataclass defaults (so code that
builds ``PidParams()`` directly runs the shipped calibration); every way a file can be wrong — a leaf without its
unit, an unknown key, a missing key or section, a NaN, a value out of range, a wrong unit — raises ValueError
whose message starts with the dotted key path; overrides go through the same checks.
"""
from __future__ import annotations

import copy

import pytest
import yaml

from afr_controller_node.core import (EcuFunctionsParams, FeedforwardParams, FuzzyParams, NnParams, PidParams, load_params,
                                      make_controller)
from afr_controller_node.core.params import load_yaml


@pytest.fixture
def doc():
    return copy.deepcopy(load_yaml())


def test_shipped_yaml_loads_every_section_and_equals_the_defaults():
    p = load_params()
    assert p == {"feedforward": FeedforwardParams(), "pid": PidParams(), "fuzzy": FuzzyParams(), "nn": NnParams(),
                 "ecu_functions": EcuFunctionsParams()}
    assert p["pid"].kp == 1.679 and p["feedforward"].desired_afr == 14.7
    assert load_params("controllers.yaml") == p


def test_load_yaml_returns_the_raw_document_from_a_name_or_a_path(tmp_path, doc):
    assert doc["pid"]["kp"] == {"value": 1.679, "unit": "-", "source": doc["pid"]["kp"]["source"]}
    f = tmp_path / "c.yaml"
    doc["pid"]["kp"]["value"] = 0.5
    f.write_text(yaml.safe_dump(doc), encoding="utf-8")
    assert load_yaml(str(f))["pid"]["kp"]["value"] == 0.5
    assert load_params(str(f))["pid"].kp == 0.5
    assert make_controller("pid", str(f)).params.kp == 0.5


@pytest.mark.parametrize("edit, path", [
    (lambda d: d["pid"]["kp"].pop("unit"), "pid.kp:"),                                    # a leaf without its unit
    (lambda d: d["pid"].__setitem__("kq", {"value": 1.0, "unit": "-", "source": "typo"}), "pid.kq:"),
    (lambda d: d["fuzzy"].pop("surface_step"), "fuzzy.surface_step:"),                   # missing key: no default
    (lambda d: d.pop("nn"), "nn:"),
    (lambda d: d.__setitem__("lqr", {}), "lqr:"),
    (lambda d: d["feedforward"]["desired_afr"].__setitem__("value", float("nan")), "feedforward.desired_afr:"),
    (lambda d: d["pid"]["kp"].__setitem__("value", -1.0), "pid.kp:"),                    # out of range
    (lambda d: d["feedforward"]["desired_afr_table"].__setitem__("value", [99.0]), "feedforward.desired_afr_table"),
    (lambda d: d["pid"]["kd_s"].__setitem__("unit", "ms"), "pid.kd_s:"),                 # wrong unit
    (lambda d: d["feedforward"]["n_cylinders"].__setitem__("value", 4.5), "feedforward.n_cylinders:"),
])
def test_a_bad_file_names_the_key_path(doc, edit, path):
    edit(doc)
    with pytest.raises(ValueError) as e:
        load_params(doc)
    assert str(e.value).startswith(path), str(e.value)


def test_overrides_are_plain_values_through_the_same_checks():
    assert load_params(overrides={"pid": {"kp": 0.25}})["pid"].kp == 0.25
    with pytest.raises(ValueError, match=r"^pid\.kp:"):
        load_params(overrides={"pid": {"kp": -1.0}})
    with pytest.raises(ValueError, match=r"^pid\.kq:"):
        load_params(overrides={"pid": {"kq": 1.0}})
    with pytest.raises(ValueError, match=r"^feedforward\.desired_afr:"):
        load_params(overrides={"feedforward": {"desired_afr": float("inf")}})


def test_direct_construction_keeps_defaults_and_checks_ranges():
    assert FeedforwardParams(desired_afr=14.68).desired_afr == 14.68
    with pytest.raises(ValueError, match=r"^kp:"):
        PidParams(kp=-1.0)
