"""The main demo: a drive cycle on the distributed bench with a live controller swap, then the report.

    python -m afr_bench.experiments.demo [--scenario scenarios/demo_cycle.yaml] [--out out/demo]
                                         [--bag bags/demo_cycle]

Reads the bench from the scenario file (the `afr-bench up` format; node parameters of ``engine_plant``,
``drive_cycle``, the afr_controller_node nodes, and the ``swap`` node's target and ``--at-step``), runs it with
bench.run_bench (every node its own OS process, lockstep, its own ROS domain, recorder first, plant last), the
swap by ``afr_controller_node.switch`` (what `afr-bench switch` runs) during the run, and at the end checks in the
bag that the controller changed exactly once, at the swap step, with no step lost, and writes the report (default out/demo/)
(afr_bench.report: figures, report.md, metrics.json) plus ``demo.md`` (metrics before/after the swap).
Exit 0 only if every node ran to the end and stopped cleanly, the swap succeeded and the bag confirms it.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from afr_bench import procs

from . import bench


def load_demo(path: Path) -> dict:
    """The demo bench from a scenario YAML (validated by afr_bench.cli.load_scenario)."""
    from afr_bench.cli import load_scenario

    sc = load_scenario(path)
    nodes = {n.name: n for n in sc.nodes}
    for need in ("engine_plant", "drive_cycle", "swap"):
        if need not in nodes:
            raise ValueError(f"{path}: node {need!r} missing")
    ctrls = [n for n in sc.nodes if n.pkg == "afr_controller_node"]
    if len(ctrls) < 2:
        raise ValueError(f"{path}: need two afr_controller_node nodes (active + standby)")
    active = [n for n in ctrls if n.parameters.get("autostart") == "activate"]
    if len(active) != 1:
        raise ValueError(f"{path}: exactly one controller needs autostart: activate")
    swap = list(nodes["swap"].cmd)
    try:
        target = swap[swap.index("afr_controller_node.switch") + 1]
        at_step = int(swap[swap.index("--at-step") + 1])
    except (ValueError, IndexError):
        raise ValueError(f"{path}: swap.cmd must be [python, -m, afr_controller_node.switch, TARGET, --at-step, N, "
                         "...]") from None
    plant = dict(nodes["engine_plant"].parameters)
    if not plant.get("duration_s"):
        raise ValueError(f"{path}: engine_plant.parameters.duration_s must be the cycle length [s]")
    return {"name": sc.name, "plant": plant, "drive": dict(nodes["drive_cycle"].parameters), "controllers": ctrls,
            "active": active[0].name, "target": target.lstrip("/"), "at_step": at_step,
            "timeout_s": float(sc.timeout_s or 600.0)}


def check_swap(bag: Path, before: str, after: str, at_step: int) -> tuple[bool, str]:
    """From the bag: injector commands come from ``before`` up to ``at_step - 1`` and from ``after`` from
    ``at_step`` on, exactly one command per step, no step missing."""
    from afr_bench.bag.reader import read_messages
    from afr_bench.bag.typestore import decode

    steps, src = [], []
    for m in read_messages(bag, ["/plant/injector_cmd"]):
        msg = decode(m.typename, m.data)
        steps.append(int(msg.step))
        src.append(msg.header.frame_id.lstrip("/").split("/")[-1])
    if not steps:
        return False, "no /plant/injector_cmd in the bag"
    s = np.asarray(steps)
    uniq, counts = np.unique(s, return_counts=True)
    if (counts > 1).any():
        return False, f"{int((counts > 1).sum())} step(s) with more than one injector command"
    missing = int(uniq[-1] - uniq[0] + 1 - uniq.size)
    if missing:
        return False, f"{missing} step(s) without an injector command"
    src = np.asarray(src)
    first_after = s[src == after]
    if first_after.size == 0:
        return False, f"no command from {after} (swap did not happen)"
    k = int(first_after.min())
    if (src[s < k] != before).any() or (src[s >= k] != after).any():
        return False, "commands from more than two sources / interleaved"
    if k != at_step:
        return False, f"swap at step {k}, requested {at_step}"
    return True, f"{before} -> {after} at step {k} (t = {k * 0.01:.2f} s), one command per step {uniq[0]}..{uniq[-1]}"


def main(argv: list[str] | None = None) -> int:
    root = bench.repo_root()
    ap = argparse.ArgumentParser(prog="afr-bench demo", description="drive cycle + live controller swap + report")
    ap.add_argument("--scenario", type=Path, default=root / "scenarios" / "demo_cycle.yaml")
    ap.add_argument("--out", type=Path, default=root / "out" / "demo", help="report directory")
    ap.add_argument("--bag", type=Path, default=root / "bags" / "demo_cycle", help="bag directory (replaced)")
    a = ap.parse_args(argv)
    try:
        d = load_demo(a.scenario)
    except ValueError as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 2
    bag, out = a.bag.resolve(), a.out.resolve()
    if bag.exists():
        if not (bag / "metadata.yaml").is_file() and any(bag.iterdir()) and not any(bag.glob("*.mcap")):
            print(f"demo: {bag} exists and is not a bag; not replacing it", file=sys.stderr)
            return 2
        shutil.rmtree(bag)
    if out.exists():
        shutil.rmtree(out)
    kinds = {n.name: str(n.parameters.get("controller", "pid")) for n in d["controllers"]}
    ctrls = [bench.NodeLaunch(n.name, bench.node_cmd("afr_controller_node", "afr_controller_node", n.name,
                                                     n.parameters)) for n in d["controllers"]]
    drive = bench.NodeLaunch("drive_cycle", bench.node_cmd("drive_cycle_node", "drive_cycle_node", "drive_cycle",
                                                           d["drive"]))
    dur = float(d["plant"]["duration_s"])
    print(f"[demo] {d['drive'].get('scenario')} ({dur:g} s simulated): plant, drive_cycle, "
          f"{', '.join(f'{k} ({v})' for k, v in kinds.items())}, catalyst, recorder -> {bag}; "
          f"swap {d['active']} -> {d['target']} at step {d['at_step']}", flush=True)
    swap_proc: dict = {}

    def during(domain: int, env: dict) -> str | None:
        cmd = [sys.executable, "-m", "afr_controller_node.switch", "/" + d["target"], "--at-step",
               str(d["at_step"]), "--timeout", str(d["timeout_s"])]
        swap_proc["p"] = procs.start_node("swap", cmd, out / "logs", env=env)
        print(f"[demo] running on ROS domain {domain}; swap requested for step {d['at_step']}", flush=True)
        return None

    t0 = time.monotonic()
    o = bench.run_bench(bag, out / "logs", controllers=ctrls, drive=drive, plant_params=d["plant"],
                        timeout_s=d["timeout_s"], during=during)
    sp = swap_proc.get("p")
    swap_ok = False
    if sp is not None:
        try:
            sp.wait(timeout=15.0)
        except Exception:
            pass
        sp.stop(timeout_s=2.0)
        swap_ok = sp.poll() == 0
        print(f"[demo] swap: {sp.log_text().strip().splitlines()[-1] if sp.log_text().strip() else '(no output)'} "
              f"({procs.describe_exit(sp.poll())})", flush=True)
    wall = time.monotonic() - t0
    print(f"[demo] bench: {'ok' if o.ok else 'FAILED: ' + o.message} ({wall:.0f} s wall, lossless bag: "
          f"{o.lossless}, plant {o.extra.get('real_time_factor')}x real time)", flush=True)
    if not (bag / "metadata.yaml").is_file():
        print(f"demo: no complete bag at {bag}; logs in {out / 'logs'}", file=sys.stderr)
        return 1
    bag_ok, bag_msg = check_swap(bag, d["active"], d["target"], d["at_step"])
    print(f"[demo] bag check: {'ok' if bag_ok else 'FAILED'}: {bag_msg}", flush=True)

    from afr_bench import metrics as M
    from afr_bench import report

    md_path, rows = report.build_report([bag], out, [d["name"]], 14.7, "cylinder", "none", 1.0)
    run = report.load_run(bag, d["name"])
    t_swap = d["at_step"] * 0.01
    halves = []
    for label, ts, te in ((f"{kinds[d['active']]} (1-{t_swap:g} s)", 1.0, t_swap),
                          (f"{kinds[d['target']]} ({t_swap:g}-{dur:g} s)", t_swap, None)):
        m = report.run_metrics(run, 14.7, "cylinder", None, ts, te, False)
        halves.append(M.RunMetrics(**{**m.as_dict(), "name": label, "efficiencies": m.efficiencies}))
    lines = [f"# Demo: {d['drive'].get('scenario')} with a live controller swap", "",
             f"- bag: `{bag}` (lossless: {o.lossless}); full report: `{md_path}`",
             f"- swap: {bag_msg}", f"- wall time {wall:.0f} s for {dur:g} s simulated", "",
             "## Before / after the swap", "", M.markdown_table(halves), "", "## Whole run", "",
             M.markdown_table(rows)]
    (out / "demo.md").write_text("\n".join(lines), encoding="utf-8")
    print(M.markdown_table(halves), end="")
    print(f"[demo] bag:    {bag}\n[demo] report: {md_path}\n[demo] summary: {out / 'demo.md'}", flush=True)
    ok = o.ok and swap_ok and bag_ok
    if not ok:
        print(f"demo: FAILED ({'; '.join(x for x in (o.message, '' if swap_ok else 'swap failed', '' if bag_ok else bag_msg) if x)}); "
              f"logs in {out / 'logs'}", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
