"""Gear strategies: tables 6.6 (NEDC), 6.8 (FTP-75), 6.10 (10-15 mode), regulation column, default."""
import pytest

from drive_cycle_node.core.cycles import load_cycle
from drive_cycle_node.core.gearbox import RegulationStrategy, make_gear_strategy, speed_band_strategy
from drive_cycle_node.core.params import load_vehicle_params

TABLES = {
    "nedc": [(0, 1), (14.9, 1), (15, 2), (31.9, 2), (32, 3), (50, 4), (70, 5), (120, 5)],
    "ftp75": [(0, 1), (24.9, 1), (25, 2), (36, 3), (63.9, 3), (64, 4), (72, 5), (90, 5)],
    "japan_10_15mode": [(0, 1), (20, 2), (39.9, 2), (40, 3), (50, 4), (60, 5), (70, 5)],
}


@pytest.mark.parametrize("name", sorted(TABLES))
def test_band_tables(name):
    s = speed_band_strategy(name)
    for v_kmh, gear in TABLES[name]:
        assert s.band_gear(v_kmh) == gear, (name, v_kmh)


def test_hysteresis_prevents_hunting_on_an_edge():
    s = speed_band_strategy("nedc")
    assert s.select(0, 15.0 / 3.6, 1).gear == 2                 # upshift at the edge
    assert s.select(0, 14.0 / 3.6, 2).gear == 2                 # within 2 km/h hysteresis: hold
    assert s.select(0, 12.9 / 3.6, 2).gear == 1                 # below: downshift
    assert s.select(0, 20.0 / 3.6, 4).gear == 2                 # big drop: several gears at once


def test_default_strategy_keeps_engine_in_a_sane_band_for_every_builtin_cycle():
    vp, _ = load_vehicle_params()
    s = speed_band_strategy("default")
    for v_kmh in range(10, 132):
        g = s.band_gear(v_kmh)
        rpm = v_kmh / 3.6 / vp.tire_radius_m * vp.total_ratio(g) * 30 / 3.141592653589793
        assert 1000 < rpm < 5000, (v_kmh, g, rpm)


def test_cycle_defaults():
    assert isinstance(make_gear_strategy(load_cycle("nedc")), RegulationStrategy)
    assert make_gear_strategy(load_cycle("ftp75")).name == "ftp75"
    assert make_gear_strategy(load_cycle("japan_10_15mode")).name == "japan_10_15mode"
    assert make_gear_strategy(load_cycle("wltc_class3b")).name == "default"
    assert make_gear_strategy(load_cycle("nedc"), "nedc").name == "nedc"
    with pytest.raises(ValueError, match="no gear column"):
        make_gear_strategy(load_cycle("ftp75"), "regulation")
    with pytest.raises(ValueError, match="unknown strategy"):
        make_gear_strategy(load_cycle("ftp75"), "bogus")


def test_regulation_strategy_follows_column():
    s = RegulationStrategy(load_cycle("ece15"))
    d = s.select(8.0, 0.0, 0)
    assert (d.gear, d.clutch_disengaged) == (1, True)
    assert s.select(150.0, 0.0, 3).gear == 3
