"""ecu vs its MPC variant (afr_bench.lab.mpc) on the issue-13 throttle pulse tests and the 5.3.3 step test.

Runs every variant in process (afr_bench.lab.sim.run, the lockstep reference), times each controller step
(time.perf_counter_ns around ``step``, the ECU base functions included), prints a markdown table and writes it
to out/mpc_study/mpc_study.md. Figures only, no assertions (test/controllers/test_mpc.py holds those).

Usage: .venv/bin/python -m afr_bench.lab.mpc_study [--horizons 5 10 20] [--rho 0.01] [--edges 6] [--out DIR]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

BUDGET_US = 10_000.0          # one control period
STEP_INITIAL = {"speed_rpm": 4600.0, "throttle_deg": 50.0}


class Timed:
    """Compute time of every ``step`` of a controller: wall [ns] and this thread's CPU time [ns] (the CPU time
    leaves out the other processes of a shared machine); counts the steps whose MPC plan had a bound active.
    Everything else is forwarded."""

    def __init__(self, inner):
        self.inner = inner
        self.wall_ns: list[int] = []
        self.cpu_ns: list[int] = []
        self.plan_bound_steps = 0

    def step(self, sensors, dt_s):
        w0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        u = self.inner.step(sensors, dt_s)
        self.cpu_ns.append(time.thread_time_ns() - c0)
        self.wall_ns.append(time.perf_counter_ns() - w0)
        last = getattr(getattr(self.inner, "film", None), "last", None)   # MPC only (HorizonFilm.last)
        if isinstance(last, dict) and (last.get("at_min") or last.get("at_max")):
            self.plan_bound_steps += 1
        return u

    def __getattr__(self, name):
        return getattr(self.inner, name)


def variants(horizons, exact_horizons, rho: float):
    """(label, factory): the ecu, then MPC variants (lin = cost (f/F - 1)^2, exact = (F/f - 1)^2 by 3 Gauss-Newton
    iterations; held / extrap air over the horizon; rho = move penalty)."""
    from afr_controller_node.core import make_controller

    from .mpc import MpcParams, make_mpc

    out = [("ecu", lambda: make_controller("ecu")),
           ("mpc N=10 held lin", lambda: make_mpc(MpcParams(10, 0.0, "held")))]
    out += [(f"mpc N={n} extrap lin", lambda n=n: make_mpc(MpcParams(n, 0.0, "extrapolated"))) for n in horizons]
    out += [(f"mpc N={n} extrap exact", lambda n=n: make_mpc(MpcParams(n, 0.0, "extrapolated", 3)))
            for n in exact_horizons]
    if rho > 0.0:
        out.append((f"mpc N=10 extrap exact rho={rho:g}", lambda: make_mpc(MpcParams(10, rho, "extrapolated", 3))))
    return out


def tests(n_edges: int):
    """(name, profile, initial, duration_s, pulse edges or None)."""
    from drive_cycle_node.core.profiles import CsvProfile, step_test

    from afr_bench.experiments import specs

    edges = specs.pulse_edges_s()[:n_edges]
    out = []
    for key, (rpm, low, _) in specs.PULSE_TESTS.items():
        dur = edges[-1] + specs.PULSE_TAIL_S
        out.append((key, CsvProfile(specs.pulse_csv(key), name=key), {"speed_rpm": rpm, "throttle_deg": low},
                    dur, edges))
    prof = step_test()
    out.append(("step_5_3_3", prof, STEP_INITIAL, prof.duration_s, None))
    return out


def run_one(make, profile, initial, duration_s):
    from afr_bench.lab import sim

    c = Timed(make())
    tr = sim.run(c, profile, duration_s=duration_s, initial=initial, want_sensors=False)
    return tr, c


def measure(name, tr, c: Timed, edges, u_ref):
    from afr_bench import metrics as M

    ffp = c.ffp
    cpu, wall = np.asarray(c.cpu_ns, float) * 1e-3, np.asarray(c.wall_ns, float) * 1e-3
    row = {"u0_steps": int(np.sum(tr.fuel_kg_s == 0.0)),
           "umax_steps": int(np.sum(tr.fuel_kg_s >= ffp.fuel_max_kg_s * (1 - 1e-9))),
           "plan_bound": c.plan_bound_steps, "cpu_us": cpu, "wall_us": wall,
           "du_g_s": float(np.max(np.abs(tr.fuel_kg_s - u_ref)) * 1e3) if u_ref is not None else 0.0}
    if edges is not None:
        e = M.pulse_edge_metrics(tr.time_s, tr.afr, ffp.desired_afr, edges)
        row["tip_in_peak"] = max(x.peak_mu_pct for x in e[0::2])
        row["tip_out_peak"] = max(x.peak_mu_pct for x in e[1::2]) if len(e) > 1 else float("nan")
        row["settled"] = max(x.settled_mu_pct for x in e)
    else:
        m = M.compute_run_metrics(name, tr.time_s, tr.afr, ffp.desired_afr, stoich_afr=ffp.afr_stoich,
                                  t_disturbance_s=20.0, t_start_s=20.0, t_end_s=40.0)
        row["max_err_afr"] = m.max_error_afr
        row["max_err_pct"] = abs(m.max_error_norm) * 100.0
        row["lam_int"] = m.lambda_error_integral_s
    return row


def _common(r) -> str:
    return (f"{r['u0_steps']} / {r['umax_steps']} | {r['plan_bound']} | {r['du_g_s']:.2e} | "
            f"{np.percentile(r['cpu_us'], 50):.0f} / {np.percentile(r['cpu_us'], 99):.0f} |")


def table(results: dict, test_names: list, pulse: dict) -> str:
    tail = "u=0 / u=max steps | plan bound steps | max\\|u - u_ecu\\| [g/s] | CPU p50 / p99 [us] |"
    lines = ["| test | variant | tip-in peak max\\|mu\\| [%] | tip-out peak [%] | max\\|mu\\| edge+1..5 s [%] | " + tail,
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for t in test_names:
        if not pulse[t]:
            continue
        for v, rows in results.items():
            r = rows[t]
            lines.append(f"| {t} | {v} | {r['tip_in_peak']:.3f} | {r['tip_out_peak']:.3f} | {r['settled']:.4f} | "
                         + _common(r))
    lines += ["", "| test | variant | max error [AFR] | max error [%] | error integration 20-40 s [lambda s] | "
              + tail, "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for t in test_names:
        if pulse[t]:
            continue
        for v, rows in results.items():
            r = rows[t]
            lines.append(f"| {t} | {v} | {r['max_err_afr']:.4f} | {r['max_err_pct']:.3f} | {r['lam_int']:.5f} | "
                         + _common(r))
    lines += ["", "| variant | steps | CPU p50 [us] | CPU p99 [us] | CPU max [us] | CPU p99 / 10 ms | "
              "wall p50 [us] | wall p99 [us] |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for v, rows in results.items():
        cpu = np.concatenate([rows[t]["cpu_us"] for t in test_names])
        wall = np.concatenate([rows[t]["wall_us"] for t in test_names])
        p99 = np.percentile(cpu, 99)
        lines.append(f"| {v} | {cpu.size} | {np.percentile(cpu, 50):.0f} | {p99:.0f} | {cpu.max():.0f} | "
                     f"{p99 / BUDGET_US:.3f} | {np.percentile(wall, 50):.0f} | {np.percentile(wall, 99):.0f} |")
    return "\n".join(lines)


def verdict(results: dict, test_names: list, pulse: dict) -> str:
    """Does any MPC variant beat the ecu on every metric of every test (by more than 1e-3 relative)?"""
    ecu = results["ecu"]
    keys = {True: ("tip_in_peak", "tip_out_peak", "settled"), False: ("max_err_pct", "lam_int")}
    wins = []
    for v, rows in results.items():
        if v == "ecu":
            continue
        better = worse = 0
        for t in test_names:
            for k in keys[pulse[t]]:
                a, b = rows[t][k], ecu[t][k]
                better += a < b * (1 - 1e-3)
                worse += a > b * (1 + 1e-3)
        wins.append(f"- {v}: better on {better}, worse on {worse} of "
                    f"{sum(len(keys[pulse[t]]) for t in test_names)} metrics (1e-3 relative margin)")
    return "\n".join(wins)


def facts(results: dict, test_names: list, pulse: dict) -> str:
    """The measured facts the reading below rests on (bound activity, command differences)."""
    ecu = results["ecu"]
    nopen = [v for v in results if v != "ecu" and "rho" not in v]
    out = []
    for t in test_names:
        du = max(results[v][t]["du_g_s"] for v in nopen) if nopen else 0.0
        held = [results[v][t]["du_g_s"] for v in nopen if "held" in v]
        out.append(f"- {t}: ecu injector at a bound on {ecu[t]['u0_steps']} (u = 0) / {ecu[t]['umax_steps']} "
                   f"(u = max) steps; MPC plans with a bound active: up to "
                   f"{max((results[v][t]['plan_bound'] for v in nopen), default=0)} steps; max |u - u_ecu| "
                   f"(rho = 0 variants) {du:.2e} g/s" + (f", held air {max(held):.2e} g/s" if held else ""))
    return "\n".join(out)


EXPLANATION = """\
Reading (physics). The ecu's film inverse is already the unconstrained optimum: the ZOH X-tau film has a direct
feed-through (1 - X tau (1 - a) / dt > 0), so each step's cylinder fuel is set exactly by that step's command, and
with no bound active the horizon's first command is the ecu's exact inverse (test_mpc.py: to 1e-9). A horizon can
only change anything by trading error between steps when a bound is (or is predicted to be) active.
- Pulse tests: neither injector bound is reached on any step (table: u=0 / u=max steps), so every rho = 0 MPC
  commands what the ecu commands (to rounding, column max|u - u_ecu|) and the metrics are identical; where an
  extrapolated plan foresees a bound a few steps ahead (column plan bound steps, 3000 rpm) the commands
  shift slightly with no effect on the peaks. The peaks start with the step of surprise (the throttle of step k
  acts over [t_k, t_k + 10 ms) while its fuel is computed from the sensors at t_k; held or extrapolated air, both
  for the last measured throttle, is blind to it for any horizon), but the tip-in excursion lasts several steps
  (1000 rpm, ecu: 56.6, 63.1, 39.6, 25.9, 17.6 % lean at 10.01 ... 10.05 s) with no bound active: each of those
  commands is the exact inverse of the ECU's own air and film models, so what remains is those models' error
  during the manifold fill -- an MPC over the same models inherits it unchanged.
- 5.3.3 step (50 -> 15 deg, 130 -> 60 N m at 4600 rpm): after the step the wanted fuel falls below the film's
  evaporation and the injector is closed for some steps (the zero-injection bound); the film alone over-fuels.
  While the bound is active u = 0 is optimal for every horizon (each rich residual grows with every gram
  injected). What a horizon can add is to see the saturation *coming*: with the air extrapolated (the observer's
  closed-form manifold emptying for the closed throttle) the plan injects less than the exact inverse in the
  steps before the bound, leaving less film to evaporate into the rich phase -- a small trade of a slightly lean
  step now for a less rich step later. With the air held the horizon sees no saturation coming and equals the
  ecu. The exact lambda cost (F/f - 1)^2 rates lean errors as the sensor does; the linearised (f/F - 1)^2 bounds
  the lean penalty by 1 and, when strongly saturated, can close the injector altogether (test_mpc.py).
- A move penalty trades tracking for smoother commands. With the air extrapolated it front-loads the rising fuel
  of a tip-in (it injects a little more at the first informed step to make the later moves smaller), which by
  accident offsets part of the model's under-fuelling (tip-in peak -1 to -2 points), while the tip-outs and the
  settling get slightly worse: no net gain, and not a property of the optimiser.
What would remove the large peaks is information and model accuracy, not optimisation: the throttle (or pedal)
command of step k before its fuel is computed (drive-by-wire preview), and an air prediction that is right
during the manifold fill.
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizons", type=int, nargs="+", default=[5, 10, 20], help="horizon lengths [steps]")
    ap.add_argument("--exact-horizons", type=int, nargs="*", default=[10, 20],
                    help="horizon lengths of the exact-lambda-cost variants [steps]")
    ap.add_argument("--rho", type=float, default=0.01, help="move penalty of the extra N=10 variant (0 = none)")
    ap.add_argument("--edges", type=int, default=6, help="pulse edges to run (even: tip-in + tip-out pairs)")
    ap.add_argument("--out", default="out/mpc_study", help="output directory")
    a = ap.parse_args(argv)
    vs = variants(a.horizons, a.exact_horizons, a.rho)
    ts = tests(max(1, min(a.edges, 6)))
    pulse = {t[0]: t[4] is not None for t in ts}
    results: dict = {v: {} for v, _ in vs}
    t_start = time.time()
    for name, prof, init, dur, edges in ts:
        u_ref = None
        for v, make in vs:
            tr, c = run_one(make, prof, init, dur)
            results[v][name] = measure(name, tr, c, edges, u_ref)
            if v == "ecu":
                u_ref = tr.fuel_kg_s
            print(f"  {name:14s} {v:28s} done ({time.time() - t_start:.0f} s)", flush=True)
    names = [t[0] for t in ts]
    body = table(results, names, pulse)
    head = ("# ecu vs MPC variant (afr_bench.lab.mpc_study)\n\n"
            f"Command: `.venv/bin/python -m afr_bench.lab.mpc_study {' '.join(argv or [])}`; pulse tests "
            f"(afr_bench.experiments.specs.PULSE_TESTS) with {len(ts[0][4])} edges (tip-in = low -> high), "
            "the 5.3.3 step test (20-40 s). mu = AFR/AFR_d - 1. Compute: this thread's CPU time "
            "(time.thread_time_ns) of each controller step, ECU base functions included; wall time "
            "(perf_counter_ns) also given -- on a shared machine it includes other processes' load.\n\n"
            "MPC (afr_bench.lab.mpc): the ecu with its one-step film inverse replaced by a plan over N steps; "
            "lin cost sum (f_j/F_j - 1)^2, exact cost sum (F_j/f_j - 1)^2 (= lambda/lambda_d - 1, 3 Gauss-Newton "
            "iterations), + rho sum ((u_j - u_{j-1})/F_0)^2; 0 <= u <= 12 g/s hard; scipy.optimize.lsq_linear "
            "(BVLS; casadi is not installed). Air over the horizon: held = the step's predicted air held, "
            "extrap = the observer's held-throttle closed-form manifold solution per step.\n")
    text = (f"{head}\n{body}\n\n## Verdict (against the ecu)\n{verdict(results, names, pulse)}\n\n"
            f"## Bounds\n{facts(results, names, pulse)}\n\n{EXPLANATION}")
    print(text)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "mpc_study.md").write_text(text, encoding="utf-8")
    print(f"written: {out / 'mpc_study.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
