"""Experiment specs: every experiment maps to an existing drive_cycle_node scenario and a loadable controller
configuration, the plant mappings hold the operating points they claim, and the demo scenario is consistent.

Success means `afr-bench experiments` cannot fail on a typo in a scenario/controller name, the "no feedback"
controller really has no feedback, and the 6.6 profiles run unshifted (their first points hold the load).
"""
from __future__ import annotations

from pathlib import Path

import pytest

from afr_bench.experiments import specs

REPO = Path(__file__).resolve().parents[2]


def test_all_experiments_resolve():
    specs.validate(specs.EXPERIMENTS)          # raises on an unknown scenario/controller or a short profile
    specs.validate(specs.quick_experiments())
    names = {t.scenario for e in specs.EXPERIMENTS.values() for t in e.tests}
    assert {"step_5_3_3", "fig5_13", "fig5_13_speed", "nedc", "ftp75", "japan_10_15mode"} <= names
    assert set(specs.EXPERIMENTS["step"].controllers) == set(specs.CONTROLLERS)


def test_controller_variants():
    from afr_controller_node.core import make_controller

    nf = make_controller("pid", specs.controller_config(specs.CONTROLLERS["no_feedback"]))
    assert (nf.params.kp, nf.params.ki_per_s, nf.params.kd_s) == (0.0, 0.0, 0.0)
    cfg = specs.controller_config(specs.CONTROLLERS["pid_thesis"])
    assert cfg["pid"]["kp"]["value"] == pytest.approx(0.0992) and cfg["pid"]["ki_per_s"]["value"] == pytest.approx(0.4342)
    assert specs.controller_config(specs.CONTROLLERS["pid_tuned"]) is None    # shipped file, tuned gains


def test_no_feedback_ignores_the_lambda_sensor():
    from afr_controller_node.core import make_controller
    from engine_plant_node.core import Sensors

    c = make_controller("pid", specs.controller_config(specs.CONTROLLERS["no_feedback"]))
    base = dict(omega_rad_s=200.0, p_man_pa=60e3, t_man_k=300.0, maf_kg_s=0.02, throttle_deg=20.0, time_s=0.0)
    lean = [c.step(Sensors(lambda_sensor=1.2, **base), 0.01) for _ in range(20)]
    c.reset()
    rich = [c.step(Sensors(lambda_sensor=0.9, **base), 0.01) for _ in range(20)]
    assert lean[-1] == pytest.approx(rich[-1], rel=1e-12)


def test_bag_layout():
    r = specs.expand({"step": specs.EXPERIMENTS["step"]})[0]
    assert r.bag_dir(Path("bags")) == Path("bags/step") / r.controller.name
    r6 = specs.expand({"section6_6": specs.EXPERIMENTS["section6_6"]})[0]
    assert r6.bag_dir(Path("bags")) == Path("bags/section6_6") / r6.test.name / r6.controller.name


def test_section_6_6_profiles_run_unshifted_and_hold_the_load():
    """Issue 12: every 6.6 profile runs as published (no throttle offset), and each torque-mode test's first
    operating point holds its load at a steady speed inside 1000-4500 rpm (the settled start exists)."""
    from drive_cycle_node.core.profiles import VALIDATION_PROFILES
    from engine_plant_node.core import load_engine_params, packed
    from engine_plant_node.core.steady_torque import steady_speed_rpm

    P = packed(load_engine_params())
    for key, (prof, offset, mode, value) in specs.SECTION_6_6.items():
        assert offset == 0.0, f"{key}: shifted by {offset} deg"
        if mode == "torque":
            th0 = VALIDATION_PROFILES[prof].throttles_deg[0]
            assert 1000.0 <= steady_speed_rpm(P, th0, value) <= 4500.0, key


def test_section_6_6_csv_is_a_drive_cycle_scenario(tmp_path):
    from drive_cycle_node.core.scenarios import make_scenario

    t = next(t for t in specs.EXPERIMENTS["section6_6"].tests if t.name == "test1_80nm_small")
    prof = make_scenario(specs.resolve_scenario(t, tmp_path))
    assert prof.duration_s == pytest.approx(20.0)
    assert prof.command(0, 0.0).throttle_deg == pytest.approx(11.0)        # fig6_26's first point, held in the pre-roll
    assert prof.command(0, 9.0).throttle_deg == pytest.approx(21.0)        # fig6_26 at thesis t = 4 s
    assert prof.command(0, 9.0).load_torque_nm == pytest.approx(80.0)


def test_demo_scenario():
    from afr_bench.experiments.demo import load_demo

    d = load_demo(REPO / "scenarios" / "demo_cycle.yaml")
    assert d["drive"]["scenario"] == "ece15" and d["plant"]["mode"] == "lockstep"
    kinds = {n.name: n.parameters["controller"] for n in d["controllers"]}
    # PID -> ecu -> NN (issue 13: a live swap PID -> ecu -> NN during a drive cycle), in cruise segments
    assert kinds[d["active"]] == "pid" and [kinds[t] for t, _ in d["swaps"]] == ["ecu", "nn"]
    assert [k for _, k in d["swaps"]] == [7000, 15000] and 15000 * 0.01 < d["plant"]["duration_s"]


def test_pulse_profiles_step_at_every_edge_and_hold_the_speed():
    from drive_cycle_node.core.profiles import CsvProfile

    from afr_bench.experiments import specs

    for key, (rpm, low, high) in specs.PULSE_TESTS.items():
        p = CsvProfile(specs.pulse_csv(key), name=key)
        edges = specs.pulse_edges_s()
        assert len(edges) == 6 and edges[0] == 10.0 and p.duration_s == pytest.approx(edges[-1] + 6.0)
        level = low
        for e in edges:
            nxt = high if level == low else low
            assert p.command(0, e - 0.01).throttle_deg == pytest.approx(level)   # the step before the edge
            assert p.command(0, e).throttle_deg == pytest.approx(nxt)            # from the edge's step on
            level = nxt
        assert p.command(0, 33.0).speed_setpoint_rpm == rpm and p.command(0, 33.0).load_mode == "speed"
        test = next(t for t in specs.EXPERIMENTS["pulse"].tests if t.name == key)
        assert test.edges_s == edges and test.plant["initial_throttle_deg"] == low
