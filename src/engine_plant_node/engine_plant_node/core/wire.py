"""Unit conversions at the message edge (rpm, kPa, g/s), shared by the rclpy nodes and the in-process harness.

Both sides use these same functions, so an in-process run and a distributed lockstep run see bit-identical
numbers (float64 survives CDR exactly; only the unit conversions could differ).
"""
from __future__ import annotations

import math

from . import layout as L
from .sensors import Sensors

RPM_PER_RAD_S = 30.0 / math.pi
KG_S_PER_G_S = 1e-3


def rpm_to_rad_s(rpm: float) -> float:
    return rpm / RPM_PER_RAD_S


def rad_s_to_rpm(omega: float) -> float:
    return omega * RPM_PER_RAD_S


def g_s_to_kg_s(g_s: float) -> float:
    return g_s * KG_S_PER_G_S


def kg_s_to_g_s(kg_s: float) -> float:
    return kg_s / KG_S_PER_G_S


def sensors_to_wire(s: Sensors) -> dict:
    """Fields of afr_hil_msgs/EcuSensors (without header/step/dt)."""
    return {"engine_speed_rpm": rad_s_to_rpm(s.omega_rad_s), "manifold_pressure_kpa": s.p_man_pa * 1e-3,
            "manifold_temperature_k": s.t_man_k, "mass_air_flow_g_s": kg_s_to_g_s(s.maf_kg_s),
            "throttle_deg": s.throttle_deg, "lambda_sensor": s.lambda_sensor}


def sensors_from_wire(d: dict, time_s: float) -> Sensors:
    return Sensors(omega_rad_s=rpm_to_rad_s(d["engine_speed_rpm"]), p_man_pa=d["manifold_pressure_kpa"] * 1e3,
                   t_man_k=d["manifold_temperature_k"], maf_kg_s=g_s_to_kg_s(d["mass_air_flow_g_s"]),
                   throttle_deg=d["throttle_deg"], lambda_sensor=d["lambda_sensor"], time_s=time_s)


def outputs_to_wire(o, afr_stoich: float) -> dict:
    """Fields of afr_hil_msgs/EngineState from a raw output row (numpy) (without header/step/source)."""
    return {
        "time_s": float(o[L.O_TIME]), "engine_speed_rpm": rad_s_to_rpm(float(o[L.O_OMEGA])),
        "manifold_pressure_kpa": float(o[L.O_PMAN]) * 1e-3, "throttle_deg": float(o[L.O_THROTTLE]),
        "throttle_air_flow_g_s": kg_s_to_g_s(float(o[L.O_MDOT_TH])),
        "port_air_flow_g_s": kg_s_to_g_s(float(o[L.O_MDOT_PORT])),
        "injected_fuel_g_s": kg_s_to_g_s(float(o[L.O_MDOT_INJ])),
        "cylinder_fuel_g_s": kg_s_to_g_s(float(o[L.O_MDOT_CYL])), "fuel_film_mass_g": float(o[L.O_FILM]) * 1e3,
        "air_charge_g": float(o[L.O_MAC]) * 1e3, "brake_torque_nm": float(o[L.O_TBRAKE]),
        "indicated_torque_nm": float(o[L.O_TIND]), "friction_torque_nm": float(o[L.O_TFRIC]),
        "load_torque_nm": float(o[L.O_TLOAD]), "spark_advance_deg": float(o[L.O_SPARK]),
        "lambda_cylinder": float(o[L.O_LAMCYL]), "afr_cylinder": float(o[L.O_AFRCYL]),
        "lambda_sensor": float(o[L.O_LAMSENS]), "fuel_command_g_s": kg_s_to_g_s(float(o[L.O_FUEL_CMD])),
        "flags": int(o[L.O_FLAGS]),
    }
