"""ROS-free core of drive_cycle_node: cycles, vehicle, gearbox, driver, dyno profiles (thesis 4.4, 4.6, 5.3, 6.5, 6.6)."""
from .commands import InputCommand
from .cycles import DriveCycle, cycle_names, load_cycle
from .drive_cycle import DriveCycleProfile, EnergyAudit, VehicleStatus
from .gearbox import RegulationStrategy, SpeedBandStrategy, make_gear_strategy, speed_band_strategy
from .params import DriverParams, VehicleParams, load_vehicle_params
from .profiles import CsvProfile, ProtectionLogic, RandomProfile, profile_names, step_test
from .scenarios import make_scenario
from .torque_map import EngineTorqueMap, analytic_map, load_torque_map
from .vehicle import VehicleModel

__all__ = [
    "InputCommand", "DriveCycle", "cycle_names", "load_cycle", "DriveCycleProfile", "EnergyAudit",
    "VehicleStatus", "RegulationStrategy", "SpeedBandStrategy", "make_gear_strategy", "speed_band_strategy",
    "DriverParams", "VehicleParams", "load_vehicle_params", "CsvProfile", "ProtectionLogic", "RandomProfile",
    "profile_names", "step_test", "make_scenario", "EngineTorqueMap", "analytic_map", "load_torque_map",
    "VehicleModel",
]
