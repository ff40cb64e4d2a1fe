"""ORACLE calibration for tests only: the ECU calibration built from the *plant's* parameters.

A real ECU never has this (the identification command fits the maps from sensor data); tests use it to separate
the controller's own error from identification error. It lives in the test tree on purpose: the controller
package never reads the plant (test/infra/test_package_graph.py).
"""
from __future__ import annotations

import numpy as np

from afr_controller_node.core.ecu.calibration import EcuCalibration
from engine_plant_node.core import load_engine_params
from engine_plant_node.core.manifold import normalised_air_charge_pa
from engine_plant_node.core.engine import packed

SPEEDS_RPM = tuple(float(v) for v in np.arange(500.0, 6501.0, 250.0))
MAPS_PA = tuple(float(v) for v in np.arange(5000.0, 101001.0, 1000.0))


def oracle_calibration(params=None) -> EcuCalibration:
    """ve(N, p) = eta_vol(N, p) of the plant (Eqs 3.15-3.16 with its speed factor) on a dense grid; the plant's
    film X, tau, manifold volume, displacement, R, AFR_s and lambda-sensor delay model."""
    p = params or load_engine_params()
    P = packed(p)
    ve = tuple(tuple(float(normalised_air_charge_pa(m, n, P)) / m for m in MAPS_PA) for n in SPEEDS_RPM)
    x, tau = p.fuel.kappa_film, p.fuel.tau_film_s
    n_s, n_m = len(SPEEDS_RPM), len(MAPS_PA)
    return EcuCalibration(
        made_by="test oracle (plant parameters)", speed_axis_rpm=SPEEDS_RPM, map_axis_pa=MAPS_PA,
        ve_map=tuple(tuple(max(v, 0.05) for v in row) for row in ve),
        film_fraction_map=((x,) * n_m,) * n_s, film_tau_map_s=((tau,) * n_m,) * n_s,
        manifold_volume_m3=p.manifold.v_man_m3, sensor_transport_deg=p.delays.lambda_total_deg,
        sensor_tau_s=p.delays.sensor_tau_s, displacement_m3=p.manifold.v_d_m3,
        gas_constant_j_kg_k=p.ambient.r_air_j_kg_k, afr_stoich=p.fuel.afr_stoich)
