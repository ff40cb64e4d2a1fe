"""Cycle traces against thesis appendix C (tolerances justified in data/cycles/SOURCES.md) and CSV validation."""

import numpy as np
import pytest

from drive_cycle_node.core.cycles import cycle_names, load_cycle

# (cycle, appendix-C distance [m], duration [s], max speed [km/h], distance tolerance [relative]).
# SOURCES.md: thesis maxima sit 0.07-0.16 km/h off the schedule peaks (simulated-vehicle figures) and
# distances within 0.25 % (NYCC 0.23 %), except the regulation-shaped ECE-15 (+2.01 %: the thesis quotes
# the ADVISOR trace, which ece15_advisor reproduces to 0.05 %). FTP-72: 1196.85 m is a misprint of 11996.85.
APPENDIX_C = [
    ("ece15", 994.6, 195, 50.07, 0.021),
    ("ece15_advisor", 994.6, 195, 50.07, 0.001),
    ("eudc", 6955.07, 400, 120.09, 0.0005),
    ("eudcl", 6609.31, 400, 90.09, 0.0005),
    ("nedc", 11016.63, 1180, 120.09, 0.0005),
    ("ece15_eudc", 11016.63, 1220, 120.09, 0.0005),
    ("ftp72", 11996.85, 1369, 91.15, 0.001),
    ("ftp75", 17786.59, 1874, 91.09, 0.0012),
    ("nycc", 1902.76, 598, 44.45, 0.0025),
    ("japan_10mode", 663.43, 135, 40.09, 0.001),
    ("japan_10_15mode", 4165.27, 660, 70.09, 0.0001),
]


@pytest.mark.parametrize("name, dist_m, dur_s, vmax_kmh, rel_tol", APPENDIX_C)
def test_cycle_kinematics_match_appendix_c(name, dist_m, dur_s, vmax_kmh, rel_tol):
    c = load_cycle(name)
    assert c.duration_s == pytest.approx(dur_s, abs=1e-9)
    assert abs(c.distance_m / dist_m - 1.0) <= rel_tol
    assert abs(c.max_speed_kmh - vmax_kmh) <= 0.17      # thesis maxima 0.07..0.16 km/h off the schedule


def test_extra_cycles_against_published_values():
    # SOURCES.md: EPA HWFET 10.26 mi, WLTC 3b 23.27 km / 1800 s / 131.3 km/h, JC08 1204 s / 81.6 km/h / 24.4 km/h
    h = load_cycle("hwfet")
    assert h.distance_m / 1609.344 == pytest.approx(10.26, abs=0.01)
    w = load_cycle("wltc_class3b")
    assert (w.duration_s, round(w.max_speed_kmh, 1)) == (1800, 131.3)
    assert w.distance_m == pytest.approx(23266, abs=5)
    j = load_cycle("jc08")
    assert (j.duration_s, round(j.max_speed_kmh, 1), round(j.average_speed_kmh, 1)) == (1204, 81.6, 24.4)
    assert load_cycle("us06").max_speed_kmh == pytest.approx(129.23, abs=0.01)


def test_all_fifteen_plus_cycles_load_and_nedc_is_four_ece_plus_eudc():
    assert len(cycle_names()) == 16
    nedc, ece, eudc = load_cycle("nedc"), load_cycle("ece15"), load_cycle("eudc")
    assert nedc.distance_m == pytest.approx(4 * ece.distance_m + eudc.distance_m, rel=1e-9)
    assert np.array_equal(nedc.gear[:195], ece.gear[:195])
    assert load_cycle("ECE-15").name == "ece15"   # alias


def test_regulation_gear_column_semantics():
    ece = load_cycle("ece15")
    assert ece.gear_at(3.0) == 0 and not ece.clutch_disengaged_at(3.0)      # PM: neutral
    assert ece.gear_at(8.0) == 1 and ece.clutch_disengaged_at(8.0)          # K1
    assert ece.gear_at(54.5) == 1 and ece.gear_at(55.5) == 2                # gear change split 1 s + 1 s
    assert ece.gear_at(150.0) == 3


def test_interpolation_and_acceleration():
    ece = load_cycle("ece15")
    assert ece.speed_at(13.0) * 3.6 == pytest.approx(7.5)
    assert ece.acceleration_at(12.5) == pytest.approx(15 / 3.6 / 4)       # 1.04 m/s^2 op 2
    lo, hi = ece.band_limits_mps(20.0)
    assert (lo * 3.6, hi * 3.6) == pytest.approx((13.0, 17.0))


def _write(tmp_path, text):
    p = tmp_path / "user.csv"
    p.write_text(text)
    return str(p)


def test_user_csv_loads(tmp_path):
    c = load_cycle(_write(tmp_path, "time_s,speed_kmh\n0,0\n10,36\n20,0\n"))
    assert c.distance_m == pytest.approx(100.0)


@pytest.mark.parametrize("body, match", [
    ("time_s,speed_kmh\n0,0\n1,nan\n2,0\n", "NaN"),
    ("time_s,speed_kmh\n0,0\n2,10\n1,0\n", "strictly increasing"),
    ("time_s,speed_kmh\n0,0\n1,1\n1,0\n", "strictly increasing"),
    ("time_s,speed_kmh\n0,0\n1,abc\n", "not a number"),
    ("t,v\n0,0\n1,1\n", "header"),
    ("time_s,speed_kmh\n0,0\n1,-5\n", ">= 0"),
    ("time_s,speed_kmh\n1,0\n2,5\n", "start at 0"),
    ("time_s,speed_kmh\n0,0\n1\n", "fields"),
])
def test_bad_csv_gives_clear_value_error(tmp_path, body, match):
    with pytest.raises(ValueError, match=match):
        load_cycle(_write(tmp_path, body))


def test_unknown_cycle_name():
    with pytest.raises(ValueError, match="unknown cycle"):
        load_cycle("no_such_cycle")


def test_shipped_traces_match_recorded_sha256():
    """The packaged traces are byte-identical to the verified set (SHA-256 list in SOURCES.md)."""
    import hashlib
    import re
    from importlib import resources
    d = resources.files("drive_cycle_node").joinpath("data", "cycles")
    listed = dict((f, h) for h, f in re.findall(r"^([0-9a-f]{64})  (\S+\.csv)$", d.joinpath("SOURCES.md").read_text(), re.M))
    assert len(listed) == 16
    for f, h in listed.items():
        assert hashlib.sha256(d.joinpath(f).read_bytes()).hexdigest() == h, f
