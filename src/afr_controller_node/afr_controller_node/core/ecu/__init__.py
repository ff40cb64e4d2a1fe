"""The ``ecu`` AFR controller (ROS-free): manifold observer, map-scheduled X-tau inverse, delay-compensated
lambda loop with short- and long-term adaptive trims (controller.py). Calibration: calibration.py."""
from __future__ import annotations

from .calibration import EcuCalibration, load_calibration
from .controller import EcuController
from .params import EcuParams, load_ecu_params

__all__ = ["EcuController", "EcuParams", "load_ecu_params", "EcuCalibration", "load_calibration"]
