"""``afr-bench report``: bag(s) -> PNG figures + a markdown metrics table (matplotlib, Agg backend).

Signals (from ``/engine/state`` on the simulated time axis ``time_s``): AFR = ``afr_cylinder`` (the in-cylinder
/exhaust AFR the thesis plots and the catalyst sees; ``--afr-source sensor`` uses the UEGO reading
``lambda_sensor`` x stoichiometric AFR instead), engine speed, manifold pressure, throttle, injected fuel;
``/plant/injector_cmd`` (controller command); ``/catalyst/state`` efficiencies (if not recorded they are computed
from the AFR with catalyst_node's appendix-D tables); ``/vehicle/state`` speeds when present.

Figures (several bags are overlaid, one colour per bag, as thesis Figs 5.23/6.28):
``afr.png`` AFR against the target (red) with the ±1 % band; ``lambda.png`` lambda (cylinder and sensor);
``engine.png`` speed, manifold pressure, throttle, injector command; ``catalyst.png`` NOx/HC/CO efficiencies
with running means; ``vehicle.png`` vehicle vs target speed (if recorded).
``report.md``: the metrics table (afr_bench.metrics, thesis definitions) and the figure list;
``metrics.json``: the same numbers for scripts.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import metrics as M
from .bag.reader import read_messages
from .bag.typestore import decode

STATE_FIELDS = ("step", "time_s", "engine_speed_rpm", "manifold_pressure_kpa", "throttle_deg", "injected_fuel_g_s",
                "fuel_command_g_s", "lambda_cylinder", "afr_cylinder", "lambda_sensor", "flags")
FLAG_FUEL_CUT, FLAG_STALL, FLAG_MISFIRE = 2, 8, 256


@dataclass
class RunData:
    """Arrays of one bag on the plant's step/time axis."""

    name: str
    bag: Path
    state: dict[str, np.ndarray]
    injector: dict[str, np.ndarray] = field(default_factory=dict)
    catalyst: dict[str, np.ndarray] = field(default_factory=dict)
    vehicle: dict[str, np.ndarray] = field(default_factory=dict)
    controller: str = ""
    catalyst_source: str = ""


# topic -> (RunData group, fields); one pass over the bag collects all four
RUN_TOPICS = {
    "/engine/state": ("state", STATE_FIELDS + ("fuel_source",)),
    "/plant/injector_cmd": ("injector", ("step", "fuel_mass_flow_g_s")),
    "/catalyst/state": ("catalyst", ("step", "afr", "nox_efficiency_pct", "hc_efficiency_pct", "co_efficiency_pct",
                                     "nox_mean_pct", "hc_mean_pct", "co_mean_pct")),
    "/vehicle/state": ("vehicle", ("step", "time_s", "target_speed_kmh", "vehicle_speed_kmh")),
}


def read_groups(bag: Path, validate_crcs: bool = True) -> dict[str, dict[str, np.ndarray]]:
    """The RUN_TOPICS fields of a bag as arrays per group, in one pass (message order, not de-duplicated)."""
    cols = {group: {f: [] for f in fields} for group, fields in RUN_TOPICS.values()}
    for m in read_messages(bag, list(RUN_TOPICS), validate_crcs=validate_crcs):
        group, fields = RUN_TOPICS[m.topic]
        msg = decode(m.typename, m.data)
        c = cols[group]
        for f in fields:
            c[f].append(getattr(msg, f))
    return {g: {f: np.asarray(v) for f, v in c.items()} for g, c in cols.items()}


def _dedupe_by_step(d: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Keep the first message of every step, in step order (a re-published step must not count twice)."""
    if not d or d["step"].size == 0:
        return d
    steps = d["step"].astype(np.int64)
    _, idx = np.unique(steps, return_index=True)
    return {k: v[idx] for k, v in d.items()}


def run_from_groups(bag: Path, groups: dict[str, dict[str, np.ndarray]], name: str | None = None) -> RunData:
    """RunData from ``read_groups`` arrays: de-duplicated by step; the controller = the most frequent fuel source."""
    state = _dedupe_by_step(dict(groups["state"]))
    if state["step"].size == 0:
        raise ValueError(f"{bag}: no /engine/state messages (the report needs the plant state)")
    run = RunData(name=name or Path(bag).name, bag=Path(bag), state=state)
    src = state.pop("fuel_source")
    if src.size:
        vals, counts = np.unique(src, return_counts=True)
        run.controller = str(vals[np.argmax(counts)])
    run.injector = _dedupe_by_step(groups["injector"])
    run.catalyst = _dedupe_by_step(groups["catalyst"])
    run.vehicle = _dedupe_by_step(groups["vehicle"])
    return run


def load_run(bag: Path, name: str | None = None) -> RunData:
    """One bag -> RunData (one CRC-checked pass; experiments/rundata.py adds a cache for repeated reports)."""
    return run_from_groups(Path(bag), read_groups(Path(bag)), name)


def _stoich(run: RunData) -> float:
    a, lam = run.state["afr_cylinder"], run.state["lambda_cylinder"]
    ok = np.isfinite(a) & np.isfinite(lam) & (lam > 0.2) & (a > 1)
    return float(np.median(a[ok] / lam[ok])) if ok.any() else M.STOICH_AFR


def afr_signal(run: RunData, source: str) -> np.ndarray:
    if source == "cylinder":
        return run.state["afr_cylinder"].astype(float)
    return run.state["lambda_sensor"].astype(float) * _stoich(run)


def _on_state_axis(run: RunData, d: dict[str, np.ndarray], key: str) -> np.ndarray | None:
    """``d[key]`` aligned to the state's steps (NaN where missing), or None if ``d`` is empty."""
    if not d or d["step"].size == 0:
        return None
    out = np.full(run.state["step"].size, np.nan)
    pos = np.searchsorted(run.state["step"], d["step"])
    ok = (pos < out.size) & (run.state["step"][np.clip(pos, 0, out.size - 1)] == d["step"])
    out[pos[ok]] = d[key][ok]
    return out


def efficiencies(run: RunData, afr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Per-step NOx/HC/CO efficiencies: recorded /catalyst/state, else computed from the AFR (appendix D)."""
    rec = [_on_state_axis(run, run.catalyst, k) for k in ("nox_efficiency_pct", "hc_efficiency_pct",
                                                          "co_efficiency_pct")]
    if rec[0] is not None and np.isfinite(rec[0]).mean() > 0.95:
        run.catalyst_source = "/catalyst/state"
        return tuple(rec)
    try:
        from catalyst_node.core import CatalystModel
    except ImportError:
        return None
    run.catalyst_source = "computed from the AFR (catalyst_node appendix-D tables)"
    a = np.where(np.isnan(afr), 30.0, afr)
    return CatalystModel().efficiencies(a)


def detect_disturbance(run: RunData, min_step_deg: float = 2.0) -> float | None:
    """Time [s] of the largest throttle step (>= ``min_step_deg`` within one control period), else None."""
    thr, t = run.state["throttle_deg"].astype(float), run.state["time_s"].astype(float)
    if thr.size < 2:
        return None
    d = np.abs(np.diff(thr))
    i = int(np.argmax(d))
    return float(t[i + 1]) if d[i] >= min_step_deg else None


def _lambda_burn_max() -> float:
    """The plant's lean flammability limit [-] (a zero-fuel step leaner than this is no combustion)."""
    from engine_plant_node.core import load_engine_params
    return float(load_engine_params().torque.lambda_burn_max)


def run_metrics(run: RunData, target_afr: float, afr_source: str, t_disturbance_s, t_start_s, t_end_s,
                include_fuel_cut: bool, pulse_edges_s: tuple = ()) -> M.RunMetrics:
    t = run.state["time_s"].astype(float)
    afr = afr_signal(run, afr_source)
    valid = np.isfinite(afr)
    if not include_fuel_cut:
        flags = run.state["flags"].astype(np.int64)
        # not a combustion AFR: a stalled engine, or a zero fuel command whose charge does not burn (an overrun cut
        # once the film has dried). A zero command at a tip-out while the wall film still feeds a burnable charge
        # (the ecu's film inverse closes the injector there) is combustion and counts.
        lam = run.state["lambda_cylinder"].astype(float)
        no_burn = ((flags & FLAG_FUEL_CUT) != 0) & (((flags & FLAG_MISFIRE) != 0) | ~(lam <= _lambda_burn_max()))
        valid &= ((flags & FLAG_STALL) == 0) & ~no_burn
    eff = efficiencies(run, afr)
    kw = {}
    if eff is not None:
        ok = valid & np.all([np.isfinite(e) for e in eff], axis=0)
        kw = dict(nox_pct=eff[0][ok], hc_pct=eff[1][ok], co_pct=eff[2][ok]) if ok.any() else {}
        if kw and (t_start_s is not None or t_end_s is not None):
            w = ok & (t >= (t_start_s if t_start_s is not None else -np.inf)) & (
                t <= (t_end_s if t_end_s is not None else np.inf))
            kw = dict(nox_pct=eff[0][w], hc_pct=eff[1][w], co_pct=eff[2][w]) if w.any() else {}
    m = M.compute_run_metrics(run.name, t, afr, target_afr, stoich_afr=_stoich(run),
                              t_disturbance_s=t_disturbance_s, t_start_s=t_start_s, t_end_s=t_end_s,
                              valid=valid, **kw)
    if pulse_edges_s:
        edges = M.pulse_edge_metrics(t, afr, target_afr, pulse_edges_s, valid=valid)
        m = dataclasses.replace(m, pulse_settled_mu_pct=max(e.settled_mu_pct for e in edges),
                                pulse_peak_mu_pct=max(e.peak_mu_pct for e in edges),
                                notes=m.notes + tuple(f"edge {e.time_s:g} s: peak {e.peak_mu_pct:.2f} %, "
                                                      f"1-5 s {e.settled_mu_pct:.2f} %" for e in edges))
    return m


# ------------------------------------------------------------------------------------------------- figures
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _xlim(ax, t_start_s, t_end_s):
    if t_start_s is not None or t_end_s is not None:
        ax.set_xlim(left=t_start_s, right=t_end_s)


def make_figures(runs: list[RunData], out: Path, target_afr: float, afr_source: str, t_start_s=None,
                 t_end_s=None, dpi: int = 110) -> list[Path]:
    plt = _plt()
    files: list[Path] = []
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]

    def save(fig, name):
        p = out / name
        fig.tight_layout()
        fig.savefig(p, dpi=dpi)
        plt.close(fig)
        files.append(p)

    # AFR against target with the ±1 % band (thesis Figs 5.23, 6.28: red = ideal AFR).
    fig, ax = plt.subplots(figsize=(10, 4.5))
    t_all = np.concatenate([r.state["time_s"] for r in runs]).astype(float)
    ax.axhspan(target_afr * (1 - M.SETTLING_BAND), target_afr * (1 + M.SETTLING_BAND), color="0.85",
               label="±1 % band")
    for i, r in enumerate(runs):
        ax.plot(r.state["time_s"], afr_signal(r, afr_source), lw=0.9, color=colours[i % len(colours)],
                label=f"{r.name} ({r.controller})" if r.controller else r.name)
    ax.axhline(target_afr, color="red", lw=1.0, label=f"target {target_afr:g}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"AFR ({afr_source}) [-]")
    ax.set_title("Air/fuel ratio")
    allv = np.concatenate([afr_signal(r, afr_source) for r in runs])
    allv = allv[np.isfinite(allv) & (allv > 0.6 * target_afr) & (allv < 1.6 * target_afr)]  # no fuel-cut spikes
    lo, hi = (allv.min(), allv.max()) if allv.size else (target_afr, target_afr)
    span = max(hi - lo, 0.05 * target_afr)
    ax.set_ylim(min(lo, target_afr) - 0.1 * span, max(hi, target_afr) + 0.1 * span)
    ax.set_xlim(t_all.min(), t_all.max())
    _xlim(ax, t_start_s, t_end_s)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    save(fig, "afr.png")

    # Lambda: in-cylinder (solid) and sensor (dashed).
    fig, ax = plt.subplots(figsize=(10, 4))
    ax.axhspan(1 - M.SETTLING_BAND, 1 + M.SETTLING_BAND, color="0.85")
    for i, r in enumerate(runs):
        c = colours[i % len(colours)]
        ax.plot(r.state["time_s"], r.state["lambda_cylinder"], lw=0.9, color=c, label=f"{r.name} cylinder")
        ax.plot(r.state["time_s"], r.state["lambda_sensor"], lw=0.8, ls="--", color=c, label=f"{r.name} sensor")
    ax.axhline(target_afr / M.STOICH_AFR, color="red", lw=1.0)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("lambda [-]")
    _xlim(ax, t_start_s, t_end_s)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    save(fig, "lambda.png")

    # Engine: speed, manifold pressure, throttle, injector command.
    fig, axs = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    for i, r in enumerate(runs):
        c, t = colours[i % len(colours)], r.state["time_s"]
        axs[0].plot(t, r.state["engine_speed_rpm"], lw=0.9, color=c, label=r.name)
        axs[1].plot(t, r.state["manifold_pressure_kpa"], lw=0.9, color=c)
        axs[2].plot(t, r.state["throttle_deg"], lw=0.9, color=c)
        inj = _on_state_axis(r, r.injector, "fuel_mass_flow_g_s")
        if inj is not None:
            axs[3].plot(t, inj, lw=0.9, color=c, label=f"{r.name} command")
        axs[3].plot(t, r.state["injected_fuel_g_s"], lw=0.7, ls=":", color=c, label=f"{r.name} injected")
    for ax, lab in zip(axs, ("speed [rpm]", "manifold pressure [kPa]", "throttle [deg]", "fuel [g/s]")):
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axs[0].legend(loc="best", fontsize=8)
    axs[3].legend(loc="best", fontsize=7)
    axs[-1].set_xlabel("time [s]")
    _xlim(axs[-1], t_start_s, t_end_s)
    save(fig, "engine.png")

    # Catalyst efficiencies with running means.
    fig, axs = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for i, r in enumerate(runs):
        eff = efficiencies(r, afr_signal(r, "cylinder"))
        if eff is None:
            continue
        c, t = colours[i % len(colours)], r.state["time_s"]
        for ax, e in zip(axs, eff):
            ax.plot(t, e, lw=0.6, color=c, alpha=0.6, label=f"{r.name}")
            ok = np.isfinite(e)
            run_mean = np.full(e.size, np.nan)
            run_mean[ok] = np.cumsum(e[ok]) / np.arange(1, ok.sum() + 1)
            ax.plot(t, run_mean, lw=1.4, color=c, ls="--", label=f"{r.name} running mean")
    for ax, lab in zip(axs, ("NOx", "HC", "CO")):
        ax.set_ylabel(f"{lab} efficiency [%]")
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
    axs[0].legend(loc="best", fontsize=7)
    axs[-1].set_xlabel("time [s]")
    _xlim(axs[-1], t_start_s, t_end_s)
    save(fig, "catalyst.png")

    if any(r.vehicle and r.vehicle["step"].size for r in runs):
        fig, ax = plt.subplots(figsize=(10, 4))
        drawn_target = False
        for i, r in enumerate(runs):
            if not r.vehicle or not r.vehicle["step"].size:
                continue
            c = colours[i % len(colours)]
            if not drawn_target:
                ax.plot(r.vehicle["time_s"], r.vehicle["target_speed_kmh"], color="red", lw=1.0, label="cycle")
                drawn_target = True
            ax.plot(r.vehicle["time_s"], r.vehicle["vehicle_speed_kmh"], color=c, lw=0.9, label=r.name)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("vehicle speed [km/h]")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        _xlim(ax, t_start_s, t_end_s)
        save(fig, "vehicle.png")
    return files


# --------------------------------------------------------------------------------------------------- main
def _jsonable(x):
    if isinstance(x, float) and (math.isinf(x) or math.isnan(x)):
        return str(x)
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def build_report(bags: list[Path], out: Path, names: list[str] | None = None, target_afr: float = M.STOICH_AFR,
                 afr_source: str = "cylinder", disturbance: str | None = "auto", t_start_s=None, t_end_s=None,
                 include_fuel_cut: bool = False, figures: bool = True) -> tuple[Path, list[M.RunMetrics]]:
    if names and len(names) != len(bags):
        raise ValueError(f"--names: {len(names)} names for {len(bags)} bags")
    runs = [load_run(b, names[i] if names else None) for i, b in enumerate(bags)]
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    dist_notes = []
    for r in runs:
        if disturbance in (None, "none"):
            td = None
        elif disturbance == "auto":
            td = detect_disturbance(r)
            dist_notes.append(f"{r.name}: disturbance "
                              + (f"at {td:.2f} s (largest throttle step)" if td is not None else "not detected"))
        else:
            td = float(disturbance)
        rows.append(run_metrics(r, target_afr, afr_source, td, t_start_s, t_end_s, include_fuel_cut))
    files = make_figures(runs, out, target_afr, afr_source, t_start_s, t_end_s) if figures else []
    lines = [f"# AFR run report: {', '.join(r.name for r in runs)}", ""]
    lines += [f"- `{r.name}`: bag `{r.bag}`, controller `{r.controller or '?'}`, {r.state['step'].size} steps, "
              f"catalyst: {r.catalyst_source or 'n/a'}" for r in runs]
    lines += [f"- AFR signal: `{afr_source}`; target AFR {target_afr:g}; window "
              f"[{t_start_s if t_start_s is not None else 'start'}, {t_end_s if t_end_s is not None else 'end'}] s"
              + ("" if include_fuel_cut else "; fuel-cut/stall steps excluded")]
    lines += [f"- {n}" for n in dist_notes]
    lines += ["", "## Metrics", "", M.markdown_table(rows).rstrip(), ""]
    lines += ["Definitions: `afr_bench/metrics.py` (thesis sections 5.3.3, 5.6, 6.6; tables 5.3-5.5, 6.7-6.9). "
              "Output error integration = sum |lambda - lambda_d| x 0.01 s (the thesis's unit).", ""]
    for r in rows:
        for n in r.notes:
            lines.append(f"- note ({r.name}): {n}")
    if files:
        lines += ["", "## Figures", ""] + [f"![{p.stem}]({p.name})" for p in files]
    md_path = out / "report.md"
    md_path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    (out / "metrics.json").write_text(json.dumps(_jsonable([r.as_dict() for r in rows]), indent=2),
                                      encoding="utf-8")
    return md_path, rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="afr-bench report", description="Bag(s) -> PNG figures + markdown metrics.")
    ap.add_argument("bags", nargs="+", type=Path, help="bag directories (several: overlaid comparison)")
    ap.add_argument("--out", type=Path, default=None,
                    help="output directory (default <bag>/report, or out/compare_<names> for several bags)")
    ap.add_argument("--names", nargs="+", help="labels for the bags (default: directory names)")
    ap.add_argument("--target-afr", type=float, default=M.STOICH_AFR,
                    help="desired AFR (default 14.7; 14.664 for the catalyst tests)")
    ap.add_argument("--afr-source", choices=["cylinder", "sensor"], default="cylinder",
                    help="AFR signal: in-cylinder (default) or the UEGO sensor reading")
    ap.add_argument("--disturbance-s", default="auto",
                    help="time of the disturbance for the settling time [s], 'auto' (largest throttle step) or "
                         "'none'")
    ap.add_argument("--t-start-s", type=float, default=None, help="metrics window start [s]")
    ap.add_argument("--t-end-s", type=float, default=None, help="metrics window end [s]")
    ap.add_argument("--include-fuel-cut", action="store_true", help="keep fuel-cut/stall steps in the metrics")
    ap.add_argument("--no-figures", action="store_true", help="metrics only")
    a = ap.parse_args(argv)
    if a.disturbance_s not in ("auto", "none"):
        try:
            float(a.disturbance_s)
        except ValueError:
            print(f"report: --disturbance-s: {a.disturbance_s!r} is not a number, 'auto' or 'none'", file=sys.stderr)
            return 2
    out = a.out or (a.bags[0] / "report" if len(a.bags) == 1 else
                    Path("out") / ("compare_" + "_".join(a.names or [b.name for b in a.bags])))
    try:
        md_path, rows = build_report(a.bags, out, a.names, a.target_afr, a.afr_source, a.disturbance_s,
                                     a.t_start_s, a.t_end_s, a.include_fuel_cut, figures=not a.no_figures)
    except ValueError as exc:
        print(f"report: {exc}", file=sys.stderr)
        return 2
    print(M.markdown_table(rows), end="")
    print(f"[report] {md_path}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
