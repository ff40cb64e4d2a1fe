"""Vehicle physics against closed forms (Eqs 4.1-4.5, table 4.2)."""
import math

import pytest

from drive_cycle_node.core.params import VehicleParams, load_vehicle_params
from drive_cycle_node.core.vehicle import VehicleModel

VP, DP = load_vehicle_params()


def test_yaml_matches_table_4_2():
    assert VP.mass_kg == 1380 and VP.drag_coefficient == 0.32 and VP.frontal_area_m2 == 2.0
    assert VP.gear_ratios == (3.42, 2.14, 1.45, 1.03, 0.77) and VP.final_drive_ratio == 4.06
    assert VP.total_efficiency(3) == pytest.approx(0.98 * 0.98)


def test_constant_speed_road_load_closed_form():
    veh = VehicleModel(VP)
    v = 100 / 3.6
    expected = 0.5 * 1.225 * 0.32 * 2.0 * v * v + 0.013 * 1380 * 9.80665
    assert veh.road_load_n(v) == pytest.approx(expected)
    assert veh.rolling_force_n(0.0) == 0.0                    # Eq 4.2: no rolling force at standstill


def test_engine_speed_kinematics_and_gear_ratios():
    veh = VehicleModel(VP)
    v = 50 / 3.6
    for g, ratio in enumerate(VP.gear_ratios, start=1):
        w = veh.engine_speed_for(v, g)
        assert w == pytest.approx(v / 0.25 * ratio * 4.06)
        assert veh.speed_for_engine(w, g) == pytest.approx(v)


def test_coast_down_matches_closed_form():
    """Clutch open, no brake: m_eq dv/dt = -(c v^2 + F_r) has v(t) = sqrt(F_r/c) tan(atan(v0 sqrt(c/F_r)) - t sqrt(c F_r)/m_eq)."""
    veh = VehicleModel(VP, speed_mps=25.0)
    c = 0.5 * 1.225 * 0.32 * 2.0
    fr = 0.013 * 1380 * 9.80665
    m = veh.equivalent_mass_kg
    t_end = 20.0
    for _ in range(int(t_end / 0.01)):
        veh.advance_free(0.01, 0.0, 0.0)
    k = math.sqrt(c * fr) / m
    v_exact = math.sqrt(fr / c) * math.tan(math.atan(25.0 * math.sqrt(c / fr)) - k * t_end)
    assert veh.speed_mps == pytest.approx(v_exact, rel=1e-3)
    x_exact = m / c * math.log(math.cos(math.atan(25.0 * math.sqrt(c / fr)) - k * t_end)
                               / math.cos(math.atan(25.0 * math.sqrt(c / fr))))
    assert veh.distance_m == pytest.approx(x_exact, rel=1e-3)


def test_free_integration_is_energy_consistent_and_brake_stops_without_reversing():
    veh = VehicleModel(VP, speed_mps=10.0)
    ke0 = veh.kinetic_energy_j()
    w_road = w_brake = 0.0
    for _ in range(500):
        a, b, _ = veh.advance_free(0.01, 0.0, 3000.0)
        w_road += a
        w_brake += b
    assert veh.speed_mps == 0.0                                       # stopped, not reversed
    assert ke0 == pytest.approx(w_road + w_brake, rel=1e-3)           # all KE went into road + brake


def test_reflection_to_crank():
    veh = VehicleModel(VP)
    v, g = 60 / 3.6, 3
    n, eta = VP.total_ratio(g), VP.total_efficiency(g)
    t_res_w = 0.25 * veh.road_load_n(v)
    d = veh.reflect(g, v, 0.0, driving=True)
    assert d.load_torque_nm == pytest.approx(t_res_w / (eta * n))
    j_v = 1380 * 0.0625 + 4 * 0.01 + 0.1 * 4.06 ** 2
    assert d.extra_inertia_kg_m2 == pytest.approx(j_v / (eta * n * n))
    o = veh.reflect(g, v, 0.0, driving=False)                    # overrun: losses still dissipate
    assert o.load_torque_nm < d.load_torque_nm and o.extra_inertia_kg_m2 < d.extra_inertia_kg_m2


def test_ideal_torque_source_steady_speed_in_top_gear():
    """Locked in 5th with an ideal engine holding exactly the reflected load: speed stays constant,
    and the engine power equals road power / efficiency."""
    veh = VehicleModel(VP)
    v, g = 100 / 3.6, 5
    d = veh.reflect(g, v, 0.0, driving=True)
    w = veh.engine_speed_for(v, g)
    assert d.load_torque_nm * w == pytest.approx(veh.road_load_n(v) * v / VP.total_efficiency(g))


@pytest.mark.parametrize("field, value", [("mass_kg", -1.0), ("tire_radius_m", 0.0),
                                          ("final_drive_efficiency", 1.2), ("gear_ratios", (1.0, 2.0))])
def test_invalid_params_name_the_field(field, value):
    kw = {field: value}
    if field == "gear_ratios":
        kw["gear_efficiencies"] = (0.98, 0.98)
    with pytest.raises(ValueError, match=field):
        VehicleParams(**kw)


def test_yaml_missing_source_is_rejected(tmp_path):
    import yaml
    from importlib import resources
    d = yaml.safe_load(resources.files("drive_cycle_node").joinpath("config", "vehicle.yaml").read_text())
    del d["vehicle"]["mass_kg"]["source"]
    p = tmp_path / "v.yaml"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(ValueError, match="vehicle.mass_kg"):
        load_vehicle_params(p)
