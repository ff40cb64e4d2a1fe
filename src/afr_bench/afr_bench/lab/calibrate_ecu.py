"""`afr-bench calibrate-ecu`: identify the `ecu` controller's calibration on the bench, as a calibrator would.

    afr-bench calibrate-ecu [--quick] [--out PATH] [--install] [--engine PLANT.yaml]

Experiments (dyno speed mode on the in-process bench, afr_bench.lab.ident.excite); the fits see only sensor
records and the injector's own commands (afr_bench.lab.ident.maps / film), never the plant's parameters:
1. VE map: steady points over speeds x throttles (closed to WOT); at steady state MAF = port air, so
   ve = MAF 4 pi R T / (V_d p omega); bilinear least squares on a regular MAP axis.
2. Manifold volume: the throttle steps between those points; dp/dt vs R T (MAF - port air(ve)), Eq 3.13.
3. Film and sensor: open-loop fuel steps (+-6 %, lambda ~ 0.94..1.06) at constant air at 5 MAP levels per
   speed; global transport_deg and sensor_tau_s, per-point X, tau, offset (afr_bench.lab.ident.film);
   the per-point X and tau are gridded into the maps by the same regularised bilinear least squares.
Writes the calibration YAML (made_by = this command line, a source per field) and report.json / report.md
(identified vs plant values: the report, a bench tool, reads the plant parameters; the fit does not).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from afr_bench.lab.ident import AFR_STOICH, DISPLACEMENT_M3, GAS_CONSTANT_J_KG_K
from afr_bench.lab.ident.excite import HOLD, TRACK, Segment, run_test, segment_starts
from afr_bench.lab.ident.film import FilmPoint, fit_film
from afr_bench.lab.ident.maps import MapFit, fit_manifold_volume, fit_map, steady_point, steady_ve
from afr_controller_node.core.ecu.calibration import EcuCalibration, interp2, write_calibration

DT_S = 0.01
DEFAULT_OUT = "out/ecu_calibration/ecu_calibration.yaml"
STEP_FRACTION = 0.06          # fuel steps +-6 %: lambda 0.94..1.06, well inside the sensor's 0.8..1.3
FILM_SETTLE_S, FILM_FREEZE_S, FILM_STEP_S, FILM_SKIP_S = 2.0, 1.5, 1.2, 0.8


@dataclass(frozen=True)
class Design:
    """Experiment grid (speeds are the map's speed breakpoints; the MAP axis is regular)."""
    speeds_rpm: tuple
    map_axis_pa: tuple
    ve_throttles_deg: tuple   # >= 2 deg: below 1 deg the plant's overrun fuel cut would act
    film_points_per_speed: int
    target_passes: int = 2    # VE runs aimed at the MAP nodes after the sweep
    map_reg: float = 1e-3     # second-difference weight of the ve map (fixes nodes between sparse points)
    film_reg: float = 1.0     # the same for the gridded film maps (few points per speed)


FULL = Design((800.0, 1200.0, 1600.0, 2000.0, 2500.0, 3000.0, 3500.0, 4000.0, 5000.0, 6000.0),
              tuple(np.arange(10e3, 100e3 + 1, 5e3)),
              (2.0, 6.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0, 18.0, 20.0, 22.0, 25.0, 30.0, 35.0,
               45.0, 60.0, 90.0), 5)
QUICK = Design((1000.0, 2500.0, 4500.0), tuple(np.arange(10e3, 100e3 + 1, 10e3)),
               (2.0, 8.0, 10.0, 12.0, 14.0, 16.0, 20.0, 25.0, 35.0, 90.0), 2)


def hold_s(speed_rpm: float) -> float:
    """Throttle hold of the VE tests: the manifold settles with ~1/N (slowest at low speed)."""
    return float(np.clip(3000.0 / speed_rpm, 1.0, 3.5))


def zigzag(values) -> list:
    """low, high, next low, next high ...: large throttle steps of both signs for the manifold experiment."""
    v = sorted(values)
    out = []
    while v:
        out.append(v.pop(0))
        if v:
            out.append(v.pop())
    return out


def throttle_for_map(points, targets_pa) -> list[float]:
    """The throttle that gives each target MAP at this speed, interpolated in the measured (MAP, throttle)
    pairs (MAP rises with throttle at a held speed): the calibrator's way to put points on the map's nodes."""
    pairs = sorted((p.p_man_pa, th) for th, p in points)
    mp, th = [pairs[0][0]], [pairs[0][1]]
    for p, t in pairs[1:]:
        if p > mp[-1] + 1.0 and t > th[-1]:
            mp.append(p)
            th.append(t)
    return [float(np.interp(t, mp, th)) for t in targets_pa]


def _steady_run(params, n: float, throttles, order, log_points: list) -> object:
    steps = int(round(hold_s(n) / DT_S))
    segs = [Segment(th, steps, TRACK) for th in order(throttles)]
    rec = run_test(params, n, segs, DT_S)
    starts = segment_starts(segs)
    win = max(int(0.3 * steps), 20)
    for s, seg in zip(starts[1:], segs):
        pt = steady_point(rec, s - win, s, label=f"{n:g} rpm {seg.throttle_deg:.3g} deg")
        if pt is not None:
            log_points.append((seg.throttle_deg, pt))
    return rec


def ve_sweep(params, design: Design, log) -> tuple[list, list]:
    """Experiment 1 (+ the records of experiment 2) per speed: a zig-zag throttle sweep (big steps both ways:
    the manifold records), then two passes aimed at the MAP nodes inside the measured span; returns
    (points [(throttle, SteadyPoint)], sweep records)."""
    points, records = [], []
    axis = np.asarray(design.map_axis_pa)
    for n in design.speeds_rpm:
        here: list = []
        records.append(_steady_run(params, n, design.ve_throttles_deg, zigzag, here))
        if len(here) < 2:
            warnings.warn(f"ve tests {n:g} rpm: fewer than 2 steady points, speed left to the map's regulariser",
                          RuntimeWarning, stacklevel=2)
            points += here
            continue
        for _ in range(design.target_passes):
            lo, hi = min(p.p_man_pa for _, p in here), max(p.p_man_pa for _, p in here)
            targets = axis[(axis > lo) & (axis < hi)]
            if len(targets):
                _steady_run(params, n, throttle_for_map(here, targets), sorted, here)
        points += here
        log(f"  ve tests {n:6.0f} rpm: {len(here)} steady points, MAP "
            f"{min(p.p_man_pa for _, p in here) / 1e3:.1f}..{max(p.p_man_pa for _, p in here) / 1e3:.1f} kPa")
    return points, records


def film_throttles(points, speed_rpm: float, count: int) -> list[float]:
    """Throttles whose steady MAP (from the VE sweep) is nearest to ``count`` levels spread over the span."""
    here = sorted(((p.p_man_pa, th) for th, p in points if abs(p.speed_rpm - speed_rpm) < 1.0))
    targets = np.linspace(here[0][0], here[-1][0], count + 2)[1:-1] if count > 1 else [np.median([h[0] for h in here])]
    chosen = []
    for tgt in targets:
        th = min(here, key=lambda h: abs(h[0] - tgt) + (1e9 if h[1] in chosen else 0.0))[1]
        chosen.append(th)
    return sorted(chosen)


def film_tests(params, design: Design, points, log) -> list[FilmPoint]:
    """Experiment 3: at each point settle (fuel tracks MAF), freeze, then fuel steps +a, -a, 0."""
    n_set, n_frz, n_stp = (int(round(s / DT_S)) for s in (FILM_SETTLE_S, FILM_FREEZE_S, FILM_STEP_S))
    out = []
    for n in design.speeds_rpm:
        if sum(abs(p.speed_rpm - n) < 1.0 for _, p in points) < 2:
            continue      # no steady MAP span measured at this speed (warned by ve_sweep)
        ths = film_throttles(points, n, design.film_points_per_speed)
        segs = []
        for th in ths:
            segs += [Segment(th, n_set, TRACK), Segment(th, n_frz, HOLD, 1.0),
                     Segment(th, n_stp, HOLD, 1.0 + STEP_FRACTION), Segment(th, n_stp, HOLD, 1.0 - STEP_FRACTION),
                     Segment(th, n_stp, HOLD, 1.0)]
        rec = run_test(params, n, segs, DT_S)
        starts = segment_starts(segs)
        for i, th in enumerate(ths):
            k0, k1 = starts[5 * i + 1], starts[5 * i + 5]
            pt = steady_point(rec, k0, k1, tol=5e-3, label=f"film {n:g} rpm {th:g} deg")
            if pt is None:
                continue
            w = rec.window(k0, k1)
            out.append(FilmPoint(pt.speed_rpm, pt.p_man_pa, pt.maf_kg_s, w.fuel_kg_s.copy(),
                                 w.lambda_sensor.copy(), f"{n:g} rpm {th:g} deg"))
        log(f"  film tests {n:6.0f} rpm: throttles {', '.join(f'{t:g}' for t in ths)} deg")
    return out


def grid_points(design: Design, speeds, maps, values, what: str) -> MapFit:
    """Per-point film results onto the map grid (regularised bilinear least squares); fewer than 4 points
    cannot fix a bilinear surface: a constant map at their mean, with a warning."""
    if len(values) >= 4:
        return fit_map(design.speeds_rpm, design.map_axis_pa, speeds, maps, values, design.film_reg)
    warnings.warn(f"film {what}: only {len(values)} point(s), constant map at their mean", RuntimeWarning,
                  stacklevel=2)
    table = np.full((len(design.speeds_rpm), len(design.map_axis_pa)), float(np.mean(values)))
    return MapFit(table, float(np.std(values)), len(values), np.zeros(table.shape, bool))


def identify(params, design: Design, made_by: str, log=print) -> tuple[EcuCalibration, dict, dict]:
    """Run the experiments on the bench (``params`` only runs the plant) and fit; returns (cal, sources, info)."""
    t0 = time.perf_counter()
    points, records = ve_sweep(params, design, log)
    ve_n = np.array([p.speed_rpm for _, p in points])
    ve_p = np.array([p.p_man_pa for _, p in points])
    ve_v = np.array([steady_ve(p) for _, p in points])
    ve_fit = fit_map(design.speeds_rpm, design.map_axis_pa, ve_n, ve_p, ve_v, design.map_reg)
    ve_table = np.clip(ve_fit.table, 0.05, 2.0)
    ve_tuple = tuple(tuple(r) for r in ve_table)

    def ve_fn(n, p):
        return interp2(design.speeds_rpm, design.map_axis_pa, ve_tuple, n, p)

    vol = fit_manifold_volume(records, ve_fn)
    log(f"  ve map: {ve_fit.n_points} points, rms {ve_fit.rms:.4f}; V_man {vol.v_man_m3 * 1e3:.3f} l "
        f"({vol.n_samples} samples, rel rms {vol.rel_rms:.3f})")
    fpts = film_tests(params, design, points, log)
    ff = fit_film(fpts, DT_S, int(round(FILM_SKIP_S / DT_S)))
    fn = np.array([p.speed_rpm for p in ff.points])
    fp = np.array([p.p_man_pa for p in ff.points])
    x_fit = grid_points(design, fn, fp, ff.x, "X")
    t_fit = grid_points(design, fn, fp, ff.tau_s, "tau")
    log(f"  film fit: {len(ff.points)} points, transport {ff.transport_deg:.1f} deg, sensor tau "
        f"{ff.sensor_tau_s * 1e3:.1f} ms, lambda rms {ff.rms:.2e}")
    def rows(table, lo, hi, digits):   # rounded far below the fit's accuracy: a readable file
        return tuple(tuple(float(v) for v in r) for r in np.round(np.clip(table, lo, hi), digits))

    cal = EcuCalibration(
        made_by=made_by, speed_axis_rpm=tuple(design.speeds_rpm), map_axis_pa=tuple(design.map_axis_pa),
        ve_map=rows(ve_table, 0.05, 2.0, 5), film_fraction_map=rows(x_fit.table, 0.0, 0.95, 4),
        film_tau_map_s=rows(t_fit.table, 1e-3, 10.0, 4), manifold_volume_m3=float(f"{vol.v_man_m3:.5g}"),
        sensor_transport_deg=round(ff.transport_deg, 2), sensor_tau_s=round(ff.sensor_tau_s, 5),
        displacement_m3=DISPLACEMENT_M3, gas_constant_j_kg_k=GAS_CONSTANT_J_KG_K, afr_stoich=AFR_STOICH)
    film_exp = (f"open-loop fuel steps +-{STEP_FRACTION:.0%} at constant air (dyno speed mode) at {len(ff.points)} "
                f"speed x throttle points; least squares (scipy TRF) of the X-tau film + dead time + first-order "
                f"sensor model on {ff.n_samples} lambda samples, rms {ff.rms:.2e}")
    sources = {
        "made_by": "the command line that ran the identification",
        "speed_axis_rpm": "experiment grid: the dyno speeds of the tests",
        "map_axis_pa": (f"experiment grid: regular MAP axis {design.map_axis_pa[0] / 1e3:g}.."
                        f"{design.map_axis_pa[-1] / 1e3:g} kPa (the measured span per speed is in the report)"),
        "ve_map": (f"identified: {ve_fit.n_points} steady speed-mode points (speeds x throttles "
                   f"{min(design.ve_throttles_deg):g}..{max(design.ve_throttles_deg):g} deg), ve = MAF 4 pi R T / "
                   f"(V_d p omega) (Eq 3.14 at MAF = port air), bilinear least squares on this grid (second-difference "
                   f"weight {design.map_reg:g}), rms residual {ve_fit.rms:.4f}; nodes outside a speed's measured "
                   f"MAP span are extrapolated"),
        "film_fraction_map": f"identified: per-point X from {film_exp}; gridded by regularised bilinear least "
                             f"squares (weight {design.film_reg:g}), rms {x_fit.rms:.3f}",
        "film_tau_map_s": f"identified: per-point tau from {film_exp}; gridded as the X map, rms {t_fit.rms:.3f} s",
        "manifold_volume_m3": (f"identified: throttle steps of the ve sweep, dp/dt (MAP central differences) vs "
                               f"R T (MAF - port air(ve map)) (Eq 3.13), least squares on {vol.n_samples} "
                               f"transient samples, relative rms {vol.rel_rms:.3f}"),
        "sensor_transport_deg": f"identified (global over all points): {film_exp}",
        "sensor_tau_s": f"identified (global over all points): {film_exp}",
        "displacement_m3": "data sheet: Mitsubishi 4G64 2351 cm^3 (not identified)",
        "gas_constant_j_kg_k": "data sheet: gas constant of dry air 287 J/(kg K) (not identified)",
        "afr_stoich": "data sheet: gasoline stoichiometric AFR 14.68, the lambda sensor's reference (not identified)",
    }
    info = {"observed": ve_fit.observed, "seconds": time.perf_counter() - t0,
            "film_points": [{"label": p.label, "speed_rpm": p.speed_rpm, "p_man_pa": p.p_man_pa, "x": float(x),
                             "tau_s": float(t), "offset": float(c), "rms": float(r)}
                            for p, x, t, c, r in zip(ff.points, ff.x, ff.tau_s, ff.c, ff.rms_points)],
            "ve_rms": ve_fit.rms, "film_rms": ff.rms, "v_man_rel_rms": vol.rel_rms}
    return cal, sources, info


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="afr-bench calibrate-ecu", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="coarse grid (3 speeds, 2 film points each; ~1/10 the time)")
    ap.add_argument("--out", default=DEFAULT_OUT, help=f"calibration YAML (default {DEFAULT_OUT}); report.json/md "
                                                       "are written next to it")
    ap.add_argument("--install", action="store_true",
                    help="also write the shipped afr_controller_node/config/ecu_calibration.yaml")
    ap.add_argument("--engine", default=None, help="plant YAML the bench runs (default: packaged 4G64)")
    args = ap.parse_args(argv)
    from engine_plant_node.core import load_engine_params

    from afr_bench.lab.ident.compare import compare, markdown

    made_by = "afr-bench calibrate-ecu" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv))
    params = load_engine_params(args.engine)
    print(f"calibrate-ecu: {'quick' if args.quick else 'full'} design", flush=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cal, sources, info = identify(params, QUICK if args.quick else FULL, made_by,
                                      log=lambda s: print(s, flush=True))
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    out = write_calibration(args.out, cal, sources)
    report = compare(cal, info.pop("observed"), info["film_points"], params)
    report.update({"made_by": made_by, "warnings": [str(w.message) for w in caught], **info})
    (out.parent / "report.json").write_text(json.dumps(report, indent=1), encoding="utf-8")
    (out.parent / "report.md").write_text(markdown(report, made_by), encoding="utf-8")
    print(f"wrote {out}, {out.parent / 'report.json'}, {out.parent / 'report.md'} ({info['seconds']:.0f} s)")
    if args.install:
        shipped = Path(str(resources.files("afr_controller_node"))) / "config" / "ecu_calibration.yaml"
        write_calibration(shipped, cal, sources)
        print(f"installed {shipped}")
    print(markdown(report, made_by))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
