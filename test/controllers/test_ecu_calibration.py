"""The ECU calibration contract (core/ecu/calibration.py): map lookup, validation, and the YAML round trip."""
import dataclasses

import pytest

from afr_controller_node.core.ecu.calibration import (UNITS, EcuCalibration, interp2, load_calibration,
                                                      write_calibration)


def test_bilinear_lookup_matches_hand_computed_values_and_clamps_at_the_edges():
    xs, ys = (1000.0, 2000.0), (3.0e4, 9.0e4)
    t = ((0.5, 0.7), (0.9, 1.1))
    assert interp2(xs, ys, t, 1000.0, 3.0e4) == pytest.approx(0.5)
    # centre: mean of the four corners
    assert interp2(xs, ys, t, 1500.0, 6.0e4) == pytest.approx(0.8)
    # a quarter along speed at the low MAP edge: 0.5 + 0.25 * 0.4
    assert interp2(xs, ys, t, 1250.0, 3.0e4) == pytest.approx(0.6)
    # outside the axes: the edge value, no extrapolation; NaN -> the first breakpoint (never NaN)
    assert interp2(xs, ys, t, 5000.0, 2.0e5) == pytest.approx(1.1)
    assert interp2(xs, ys, t, float("nan"), float("nan")) == pytest.approx(0.5)


def test_round_trip_through_yaml_gives_the_same_calibration(tmp_path):
    cal = dataclasses.replace(EcuCalibration(), made_by="test", film_tau_map_s=((0.25, 0.31), (0.28, 0.4)))
    p = write_calibration(tmp_path / "c.yaml", cal, {k: "test value" for k in UNITS})
    assert load_calibration(str(p)) == cal
    assert cal.film_tau_s(800.0, 1.0e5) == pytest.approx(0.31)


def test_every_field_needs_a_source_when_written(tmp_path):
    with pytest.raises(ValueError, match="source is needed for .*sensor_tau_s"):
        write_calibration(tmp_path / "c.yaml", EcuCalibration(),
                          {k: "x" for k in UNITS if k != "sensor_tau_s"})


@pytest.mark.parametrize("change, key", [
    ({"speed_axis_rpm": (2000.0, 1000.0)}, "speed_axis_rpm"),
    ({"ve_map": ((0.8, 0.8),)}, "ve_map"),
    ({"film_fraction_map": ((0.6, 1.2), (0.6, 0.6))}, r"film_fraction_map\[0\]\[1\]"),
    ({"film_tau_map_s": ((0.3, float("nan")), (0.3, 0.3))}, r"film_tau_map_s\[0\]\[1\]"),
    ({"sensor_tau_s": -0.1}, "sensor_tau_s"),
])
def test_invalid_values_name_their_key(change, key):
    with pytest.raises(ValueError, match=key):
        dataclasses.replace(EcuCalibration(), **change)


def test_a_file_without_the_section_is_rejected():
    with pytest.raises(ValueError, match="ecu_calibration"):
        load_calibration({"something_else": {}})
