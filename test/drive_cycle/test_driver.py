"""Driver + vehicle as one profile: band following and energy audit, first with an ideal torque source
(no plant), then closed loop with the real plant core."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from ideal_engine import IdealEngine, run_lockstep  # noqa: E402

from drive_cycle_node.core import make_scenario  # noqa: E402
from drive_cycle_node.core.cycles import load_cycle  # noqa: E402
from drive_cycle_node.core.drive_cycle import DriveCycleProfile  # noqa: E402
from drive_cycle_node.core.gearbox import make_gear_strategy  # noqa: E402
from drive_cycle_node.core.params import load_vehicle_params  # noqa: E402
from drive_cycle_node.core.torque_map import analytic_map  # noqa: E402


def _profile(cycle_name_or_path, strategy=None, tmap=None, inertia=None):
    cyc = load_cycle(cycle_name_or_path)
    vp, dp = load_vehicle_params()
    return DriveCycleProfile(cyc, make_gear_strategy(cyc, strategy), vp, dp, tmap or analytic_map(),
                             engine_inertia_kg_m2=inertia)


def test_ideal_engine_follows_ece15_within_band_and_audit_closes():
    """Success: no sample outside +-2 km/h, distance within 0.5 % of the trace, and the energy audit
    (engine work = dKE + road + brake + driveline + clutch) closes within 2 %."""
    p = _profile("ece15", inertia=0.15)
    run_lockstep(p, IdealEngine(inertia_kg_m2=0.15))
    s = p.summary()
    assert s["band_violations"] == 0, s["violation_intervals_s"]
    assert s["distance_m"] == pytest.approx(p.cycle.distance_m, rel=0.005)
    assert abs(p.audit.relative_residual) < 0.02
    assert p.finished and p.status().cycle_finished


def test_impossible_trace_violations_are_counted_not_hidden(tmp_path):
    f = tmp_path / "drag.csv"
    f.write_text("time_s,speed_kmh\n0,0\n2,0\n6,100\n20,100\n30,0\n40,0\n")
    p = _profile(str(f), strategy="default")
    run_lockstep(p, IdealEngine())
    s = p.summary()
    assert s["band_violations"] > 100 and s["max_speed_error_kmh"] > 10
    assert s["band_violation_time_s"] == pytest.approx(s["band_violations"] * 0.01)
    assert s["violation_intervals_s"][0][0] < 6.0


def test_standstill_idles_with_clutch_open_and_deterministic():
    p1, p2 = _profile("ece15"), _profile("ece15")
    e1, e2 = IdealEngine(), IdealEngine()
    run_lockstep(p1, e1, duration_s=30)
    run_lockstep(p2, e2, duration_s=30)
    assert p1.vehicle.distance_m == p2.vehicle.distance_m
    p = _profile("ece15")
    tr = []
    run_lockstep(p, IdealEngine(), duration_s=10, trace=tr)
    assert all(not c.clutch_closed and c.load_torque_nm == 0.0 for _, _, c in tr)      # Fig 4.22 case 3
    assert p.vehicle.speed_mps == 0.0


# --------------------------------------------------------------------------- with the plant core
plant = pytest.importorskip("engine_plant_node.core")
from plant_loop import run_plant  # noqa: E402


@pytest.fixture(scope="module")
def ece15_plant_run():
    params = plant.load_engine_params()
    p = make_scenario("ece15", engine_inertia_kg_m2=params.crankshaft.i_eff_kg_m2)
    flags = []
    run_plant(p, params, on_step=lambda k, t, f, c: flags.append((f, c)))
    return p, flags


def test_plant_ece15_follows_trace_within_2_kmh(ece15_plant_run):
    """Success: over the whole regulation ECE-15 the vehicle speed never leaves the +-2 km/h band."""
    p, _ = ece15_plant_run
    s = p.summary()
    assert s["band_violations"] == 0, s["violation_intervals_s"]
    assert s["max_speed_error_kmh"] < 2.0
    assert s["distance_m"] == pytest.approx(load_cycle("ece15").distance_m, rel=0.005)
    assert s["overspeed_events_s"] == []


def test_plant_ece15_energy_audit_closes_within_2_percent(ece15_plant_run):
    """Engine work at the flywheel (plant T_brake * w) = dKE + road + brake + driveline + clutch losses."""
    p, _ = ece15_plant_run
    a = p.audit
    assert a.valid and a.engine_positive_work_j > 1e5
    assert abs(a.relative_residual) < 0.02, a
    # the terms are physical: road work = int F_road(v) v dt along the trace (the vehicle tracks it
    # within the band), losses positive
    import numpy as np
    c = load_cycle("ece15")
    ts = np.arange(0.0, c.duration_s, 0.01)
    vs = np.interp(ts, c.time_s, c.speed_mps)
    road_trace = sum(p.vehicle.road_load_n(v) * v * 0.01 for v in vs)
    assert a.road_j == pytest.approx(road_trace, rel=0.02)
    assert a.driveline_loss_j > 0 and a.clutch_slip_j > 0 and a.brake_j > 0


def test_plant_ece15_overrun_uses_fuel_cut(ece15_plant_run):
    """Fig 4.22 case 5: decelerating in gear with the throttle closed, the plant reports fuel cut."""
    p, flags = ece15_plant_run
    assert p.stats.overrun_time_s > 1.0
    assert any(f & plant.FLAG_FUEL_CUT and c.clutch_closed for f, c in flags)


@pytest.mark.slow
def test_plant_nedc_regulation_gears_band_and_audit():
    params = plant.load_engine_params()
    p = make_scenario("nedc", engine_inertia_kg_m2=params.crankshaft.i_eff_kg_m2)
    run_plant(p, params)
    assert p.summary()["band_violations"] == 0
    assert abs(p.audit.relative_residual) < 0.02


def test_overspeed_is_recorded_with_its_time():
    """Fig 4.22 case 1: an engine speed above the 5500 rpm limit is reported with the time it happened
    (once per excursion), the run itself continues."""
    from types import SimpleNamespace
    p = _profile("ece15")
    w = [89.0] * 100 + [600.0] * 5 + [89.0] * 5 + [600.0] * 3
    for k, omega in enumerate(w):
        p.command(k, k * 0.01, None, SimpleNamespace(omega_rad_s=omega, torque_brake_nm=0.0))
    assert p.summary()["overspeed_events_s"] == pytest.approx([1.00, 1.10])
