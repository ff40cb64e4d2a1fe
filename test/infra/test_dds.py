"""Real DDS between real processes on a unique ROS domain (the bench's transport, not a mock).

Success means: 50 reliable EcuSensors from one process arrive in another, each exactly once, in order; and the
stoichiometric injector answers each lockstep step with fuel = MAF / AFR for the right step, answers a repeated
step with its cached answer and ignores stale steps (ARCHITECTURE.md lockstep rule 4).
"""
from __future__ import annotations

import sys
from pathlib import Path

import pytest
from proc_result import result_of as _result

NODES = Path(__file__).resolve().parent / "nodes"


@pytest.mark.dds
def test_two_processes_exchange_50_of_50_ecu_sensor_messages(launch):
    counter = launch([sys.executable, NODES / "sensor_counter.py", "--expect", "50", "--timeout", "40"],
                     name="counter")
    publisher = launch([sys.executable, NODES / "fake_plant.py", "--mode", "burst", "--steps", "50"],
                       name="publisher")
    assert publisher.wait(timeout=60) == 0, publisher.log_text()
    assert counter.wait(timeout=60) == 0, counter.log_text()
    result = _result(counter)
    assert result["received"] == 50
    assert result["steps"] == list(range(50))


@pytest.mark.dds
def test_stoich_injector_answers_every_lockstep_step(launch, node_cmd):
    injector = launch(node_cmd("engine_plant_node", "stoich_injector_node"), name="stoich")
    plant = launch([sys.executable, NODES / "fake_plant.py", "--mode", "lockstep", "--steps", "100",
                    "--repeat-every", "25"], name="plant")
    assert plant.wait(timeout=90) == 0, plant.log_text()
    result = _result(plant)
    assert result["answered"] == 100 and result["errors"] == []
    assert result["messages"] == 103  # 100 steps + 3 repeated steps (25, 50, 75) answered again; stale ignored
    assert injector.running(), "the injector must keep running after the plant finished"
    assert injector.stop(timeout_s=10) in (0,), injector.log_text()
    assert "stopping after 100 answered steps, 0 bad inputs, 3 repeated, 3 stale" in injector.log_text()


@pytest.mark.dds
def test_stoich_injector_honours_afr_target_parameter(launch, node_cmd):
    launch(node_cmd("engine_plant_node", "stoich_injector_node", "--ros-args", "-p", "afr_target:=12.5"),
           name="stoich")
    plant = launch([sys.executable, NODES / "fake_plant.py", "--steps", "20", "--afr", "12.5"], name="plant")
    assert plant.wait(timeout=60) == 0, plant.log_text()
    assert _result(plant)["answered"] == 20


@pytest.mark.dds
def test_stoich_injector_rejects_invalid_afr_target(launch, node_cmd):
    bad = launch(node_cmd("engine_plant_node", "stoich_injector_node", "--ros-args", "-p", "afr_target:=-1.0"),
                 name="stoich")
    assert bad.wait(timeout=30) == 2
    assert "afr_target must be within" in bad.log_text()
