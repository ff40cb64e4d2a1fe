"""Identified vs plant values: the report of ``afr-bench calibrate-ecu``. The only module of the identification
that reads the plant's parameters (a bench tool comparing; the fit never sees them)."""
from __future__ import annotations

import numpy as np


def plant_eta_vol(params, speed_rpm: float, p_man_pa: float) -> float:
    """The plant's volumetric efficiency eta_vol = phi(N) (s_m p - y_m) / p (thesis Eqs 3.15-3.16)."""
    from engine_plant_node.core import packed
    from engine_plant_node.core.manifold import normalised_air_charge_pa

    return float(normalised_air_charge_pa(float(p_man_pa), float(speed_rpm), packed(params))) / float(p_man_pa)


def _stats(err: np.ndarray) -> dict:
    err = np.asarray(err, float)
    if err.size == 0:
        return {"n": 0, "max_abs": None, "mean_abs": None}
    return {"n": int(err.size), "max_abs": float(np.max(np.abs(err))), "mean_abs": float(np.mean(np.abs(err)))}


def compare(cal, observed: np.ndarray, film_points: list[dict], params) -> dict:
    """Headline comparison (JSON-able). ``observed``: bool per ve node measured (not extrapolated);
    ``film_points``: per-point fit results {speed_rpm, p_man_pa, x, tau_s}."""
    ve = np.array(cal.ve_map)
    plant_ve = np.array([[plant_eta_vol(params, n, p) for p in cal.map_axis_pa] for n in cal.speed_axis_rpm])
    rel = ve / plant_ve - 1.0
    kappa, tau_f = params.fuel.kappa_film, params.fuel.tau_film_s
    xs = np.array([p["x"] for p in film_points])
    taus = np.array([p["tau_s"] for p in film_points])
    xm, tm = np.array(cal.film_fraction_map), np.array(cal.film_tau_map_s)
    return {
        "ve": {"rel_error_observed_nodes": _stats(rel[observed]),
               "rel_error_all_nodes": _stats(rel),
               "identified": ve.round(4).tolist(), "plant": plant_ve.round(4).tolist(),
               "observed": observed.tolist()},
        "film_fraction": {"plant": kappa, "points_abs_error": _stats(xs - kappa),
                          "map_abs_error": _stats(xm - kappa), "map_min": float(xm.min()), "map_max": float(xm.max())},
        "film_tau_s": {"plant": tau_f, "points_rel_error": _stats(taus / tau_f - 1.0),
                       "map_rel_error": _stats(tm / tau_f - 1.0), "map_min": float(tm.min()),
                       "map_max": float(tm.max())},
        "manifold_volume_m3": {"identified": cal.manifold_volume_m3, "plant": params.manifold.v_man_m3,
                               "rel_error": cal.manifold_volume_m3 / params.manifold.v_man_m3 - 1.0},
        "sensor_transport_deg": {"identified": cal.sensor_transport_deg, "plant": params.delays.lambda_total_deg,
                                 "rel_error": cal.sensor_transport_deg / params.delays.lambda_total_deg - 1.0},
        "sensor_tau_s": {"identified": cal.sensor_tau_s, "plant": params.delays.sensor_tau_s,
                         "rel_error": cal.sensor_tau_s / params.delays.sensor_tau_s - 1.0},
    }


def markdown(report: dict, made_by: str) -> str:
    """Short human-readable form of ``compare``'s result."""
    v, x, t = report["ve"], report["film_fraction"], report["film_tau_s"]
    lines = [f"# ECU calibration: identified vs plant", "", f"made by: `{made_by}`", "",
             "| quantity | identified | plant | error |", "|---|---|---|---|"]
    o = v["rel_error_observed_nodes"]
    lines.append(f"| ve at the {o['n']} measured grid nodes | map | eta_vol(N, p) | max {o['max_abs']:.2%}, "
                 f"mean {o['mean_abs']:.2%} |")
    lines.append(f"| film fraction X (map) | {x['map_min']:.3f}..{x['map_max']:.3f} | {x['plant']} | "
                 f"max abs {x['map_abs_error']['max_abs']:.3f} (points {x['points_abs_error']['max_abs']:.3f}) |")
    lines.append(f"| film tau (map) [s] | {t['map_min']:.3f}..{t['map_max']:.3f} | {t['plant']} | "
                 f"max {t['map_rel_error']['max_abs']:.1%} (points {t['points_rel_error']['max_abs']:.1%}) |")
    for key, unit in (("manifold_volume_m3", "m^3"), ("sensor_transport_deg", "deg"), ("sensor_tau_s", "s")):
        r = report[key]
        lines.append(f"| {key} [{unit}] | {r['identified']:.5g} | {r['plant']:.5g} | {r['rel_error']:+.2%} |")
    lines += ["", "ve nodes outside the measured MAP span of their speed are extrapolated (not compared above); "
              "see report.json for every node."]
    return "\n".join(lines) + "\n"
