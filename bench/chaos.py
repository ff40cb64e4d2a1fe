"""Chaos run (issue 15 item 5): NEDC on the distributed bench, every node SIGKILLed once and restarted.

Run: .venv/bin/python bench/chaos.py [--seed 1] [--sim-s 1180] [--controller pid] [--out DIR]
                                     [--kill controller,recorder,drive_cycle,catalyst,plant] [--json PATH]
                                     [--no-baseline]

The bench of afr_bench.experiments.bench (recorder, catalyst, one controller, drive_cycle_node with an input
journal, lockstep plant; each its own process on an exclusive ROS domain). A kill schedule drawn from ``--seed``:
the nodes in a random order, each SIGKILLed once at a random simulated time inside its own slot of the run (the
first half of the slot: the second half leaves room for the recovery; a kill also waits until the previous
recovery is complete), then restarted with the same command -- the recorder with ``--append`` into the same bag
after ``reindex`` of the crashed file. The plant, when listed, is killed last and not restarted: its state
(engine speed, manifold, wall film, sensor lags) lives only in that process, so the run ends there, stopped
cleanly and reported as such. docs/CHAOS.md explains each recovery and holds the measured table.

The same bench without kills runs alongside (its own domain, ``--no-baseline`` to skip it): the undisturbed
run leaves the band on NEDC's tip-ins too, so a lambda excursion counts against a kill only where that run is
inside the band at the same step.

Per kill the bag is analysed: recovery step, steps with lambda outside [0.8, 1.3] in the recovery window, steps
whose fuel came from a held command or the watchdog's fallback and steps without any fuel command, lost steps
(absent from the bag), and whether the bag read with rosbags Reader + AnyReader + mcap after reindex
(test/bag/interop_check.py). Exit 1 when a done-when criterion of the issue fails, 2 for usage errors.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import re
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
REPO = Path(__file__).resolve().parents[1]

NODES = ("controller", "recorder", "drive_cycle", "catalyst")
LAMBDA_BAND = (0.8, 1.3)
MAX_LAMBDA_OUT_PER_KILL = 5       # done-when: lambda in the band except <= 5 steps per kill
WATCHDOG_STEPS = 3                # the plant's watchdog takes the injector within 3 steps of the owner's silence
RECOVERY_TAIL_STEPS = 300         # the recovery window runs 3 s of simulated time past the recovery step
RECOVERY_SPACING_STEPS = 800      # next kill >= 8 s simulated after a restarted node is up: windows do not overlap
DT_S = 0.01                       # control period [s]
# no lambda (no fuel or no combustion): fuel cut, rev limiter, stall
NO_LAMBDA_FLAGS = 2 | 4 | 8
FLAG_WATCHDOG = 16
# the plant's per-step topics: their publisher is never restarted (the plant kill ends the run), so a crashed
# recorder's bag must have every step of them up to the crash; the other nodes' topics have holes while those are
# dead (by design) and after their restart (open: a restarted publisher's first messages, docs/CHAOS.md)
PREFIX_TOPICS = ("/engine/state", "/engine/sensors", "/engine/lambda")


@dataclass
class Kill:
    node: str
    at_s: float                          # drawn simulated time [s]
    kill_step: int | None = None         # plant step (from /clock) when SIGKILL was sent
    restart_wall_s: float | None = None  # kill -> restarted node ready [s of wall time]
    back_step: int | None = None         # plant step (from /clock) when the restarted node was ready
    recovery_step: int | None = None
    lambda_out: int | None = None        # steps outside LAMBDA_BAND in [kill_step, recovery_step + tail]
    lambda_out_back: int | None = None   # controller: of those, the steps from recovery_step on (its share)
    lambda_at_back: float | None = None  # controller: in-cylinder lambda at recovery_step (the state it took over)
    throttle_span_back: float | None = None  # controller: throttle command range [deg] over recovery_step +- 0.5 s
    held_steps: int = 0                  # steps that applied the previous command (watchdog hold)
    watchdog_steps: int = 0              # steps on the watchdog's fallback fuel
    no_command_steps: int = 0            # steps without any fuel (must stay 0)
    lost_steps: int = 0                  # /engine/state steps absent from the bag
    unrecorded_cmds: int = 0             # commands (injector; throttle for the input node) the plant applied
                                         # that the bag lacks
    watchdog_after: int | None = None    # controller: steps from the silence to the watchdog's fuel
    fuel_jump_pct: float | None = None   # controller: grant-back command vs the watchdog fuel before it
    prefix_lossless: bool | None = None  # recorder: the crashed bag (reindexed) has no gap up to the crash
    readable: bool | None = None         # recorder: the reindexed bag reads with every reader
    ok: bool = False
    problems: list[str] = field(default_factory=list)
    note: str = ""


@dataclass
class ChaosResult:
    seed: int
    sim_s: float
    bag: str
    kills: list[Kill] = field(default_factory=list)
    completed: bool = False              # the run reached its end (or its scheduled plant kill)
    final_step: int | None = None
    lost_steps: int = 0                  # total over the run
    lost_outside_recorder: int = 0       # must be 0: only a recorder crash may lose steps
    unrecorded_cmds: int = 0             # applied injector commands absent from the bag (must be 0)
    lambda_out_total: int = 0            # steps outside the band, all of the run
    lambda_out_baseline: int | None = None   # the same in the undisturbed run (None: no baseline)
    lambda_out_outside: int = 0          # kill-caused excursions away from every recovery window
    lambda_out_outside_after_controller: int = 0   # of those, after the controller's kill (a restarted
                                         # controller's state is not the undisturbed one's: later transients differ)
    no_command_steps: int = 0
    final_readable: bool | None = None
    wall_s: float = 0.0
    failures: list[str] = field(default_factory=list)
    message: str = ""


def schedule(seed: int, sim_s: float, nodes: list[str]) -> list[Kill]:
    """Each node once, in a seeded order, at a seeded time in the first half of its slot of [5 s, sim_s - 5 s];
    the plant (if listed) last."""
    rng = random.Random(seed)
    order = [n for n in nodes if n != "plant"]
    rng.shuffle(order)
    if "plant" in nodes:
        order.append("plant")
    t0, t1 = 5.0, sim_s - 5.0
    if not order:
        return []
    if t1 - t0 < 4.0 * len(order):
        raise ValueError(f"--sim-s {sim_s:g}: too short for {len(order)} kills (>= {10 + 4 * len(order)} s)")
    slot = (t1 - t0) / len(order)
    return [Kill(n, round(t0 + slot * (i + rng.uniform(0.0, 0.5)), 2)) for i, n in enumerate(order)]


# ------------------------------------------------------------------------------------------------ the run
class StepMonitor:
    """The plant's current step from /clock, best effort and depth 1: never a reader the lockstep waits for."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        from afr_bench import procs
        procs.apply_ros_env_to_self()
        self._rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node(f"chaos_monitor_{domain}", context=self.ctx)   # one per run (baseline too)
        self.step = -1
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(Clock, "/clock", self._on_clock, qos)
        self._ex = SingleThreadedExecutor(context=self.ctx)
        self._ex.add_node(self.node)
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._spin, daemon=True, name="chaos-monitor")
        self._t.start()

    def _on_clock(self, msg) -> None:
        self.step = max(self.step, int(round((msg.clock.sec + msg.clock.nanosec * 1e-9) / DT_S)))

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self._ex.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - context shut down under us
                return
            time.sleep(0.01)   # depth 1: the newest clock; ~70 wake-ups a second, not one per step

    def close(self) -> None:
        self._stop.set()
        self._t.join(2.0)
        try:
            self._ex.shutdown()
            self.node.destroy_node()
            self._rclpy.shutdown(context=self.ctx)
        except Exception:  # noqa: BLE001 - best effort at the end
            pass



READY = {"recorder": "[record] recording", "catalyst": "catalyst_node:", "controller": "configured",
         "drive_cycle": "scenario"}


def _shm_clean() -> None:
    """Remove the Fast DDS shared-memory segments a SIGKILLed node left (test/conftest.py: leftovers slow down
    the discovery of the restarted node). Only segments whose owner is dead are removed."""
    tool = Path(sys.prefix) / "bin" / "fastdds"
    if tool.exists():
        import subprocess
        subprocess.run([str(tool), "shm", "clean"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       timeout=30, check=False)


def _interop_check(bag: Path) -> tuple[bool, str]:
    sys.path.insert(0, str(REPO / "test" / "bag"))
    try:
        from interop_check import check
        check(bag)
        return True, ""
    except AssertionError as exc:
        return False, f"interop check: {exc}"
    except Exception as exc:  # noqa: BLE001 - an unreadable bag is a result, not a crash of the chaos run
        return False, f"interop check: {exc.__class__.__name__}: {exc}"


def _nedc():
    from afr_bench.experiments import specs
    return next(t for t in specs.EXPERIMENTS["cycles"].tests if t.name == "nedc")


def _commands(out: Path, controller: str) -> dict[str, list[str]]:
    """The bench's node commands for NEDC (as afr-bench experiments runs it), the input node with a journal."""
    from afr_bench.experiments import bench
    test = _nedc()
    return {
        "recorder": bench.recorder_cmd(out / "bag"),
        "catalyst": bench.node_cmd("catalyst_node", "catalyst_node", "catalyst"),
        "controller": bench.controller_cmd("afr_controller", controller, "activate", None, test.desired_afr),
        "drive_cycle": bench.node_cmd("drive_cycle_node", "drive_cycle_node", "drive_cycle", {
            "scenario": test.scenario, "mode": "lockstep", "journal": str(out / "drive_cycle.journal"),
            **test.drive}),
    }


def _plant_params(sim_s: float) -> dict:
    return {"watchdog_steps": WATCHDOG_STEPS, "duration_s": float(sim_s), **_nedc().plant}


def baseline(sim_s: float, out: Path, controller: str = "pid") -> str:
    """The same bench without kills into ``out``: the reference lambda trace. '' when it completed."""
    res = run(0, sim_s, out, [], controller, with_baseline=False, analyse_bag=False, log=lambda s: None)
    return "" if res.completed else f"baseline run failed: {res.message}"


def run(seed: int, sim_s: float, out: Path, kills: list[str], controller: str = "pid",
        timeout_s: float | None = None, restart_delay_s: float = 0.5, with_baseline: bool = True,
        analyse_bag: bool = True, log=print) -> ChaosResult:
    """One chaos run into ``out`` (bag ``out/bag``, logs ``out/logs``); see the module docstring.

    ``with_baseline``: the same bench without kills runs alongside (``out/baseline``, its own ROS domain); lambda
    excursions are then counted against it (steps outside the band where the undisturbed run is inside)."""
    from afr_bench import domains, procs
    from afr_bench.bag import gaps
    from afr_bench.bag.reindex import reindex
    from afr_bench.experiments import bench

    t_wall = time.monotonic()
    out.mkdir(parents=True, exist_ok=True)
    bag, log_dir = out / "bag", out / "logs"
    if bag.exists():
        raise FileExistsError(f"{bag}: exists (choose another --out)")
    plan = schedule(seed, sim_s, kills)
    res = ChaosResult(seed, sim_s, str(bag), plan)
    base_err: list[str] = []
    base_th = None
    if with_baseline:
        base_th = threading.Thread(target=lambda: base_err.append(baseline(sim_s, out / "baseline", controller)),
                                   daemon=True, name="chaos-baseline")
        base_th.start()
    cmds = _commands(out, controller)
    timeout_s = timeout_s or 120.0 + 2.0 * sim_s
    with domains.domain() as dom:
        env = procs.ros_env(domain_id=dom)
        env["RCUTILS_COLORIZED_OUTPUT"] = "0"
        live: dict[str, procs.NodeProcess] = {}
        every: list[procs.NodeProcess] = []
        lives: dict[str, int] = {}

        def start(name: str, cmd: list[str]) -> procs.NodeProcess:
            lives[name] = lives.get(name, 0) + 1
            p = procs.start_node(name if lives[name] == 1 else f"{name}.{lives[name]}", cmd, log_dir, env=env)
            live[name] = p
            every.append(p)
            return p

        monitor = None
        try:
            for name in ("recorder", "catalyst", "controller", "drive_cycle"):
                start(name, cmds[name])
            for name in list(live):
                # the controller active before step 0: else the plant fuels step 0 from its watchdog or not,
                # depending on a race, and two runs of the same bench differ from step 1 on
                needle = "active from step" if name == "controller" else READY[name]
                if not bench.wait_for_line(live[name], needle, 90.0):
                    res.message = f"{name} did not start ({procs.describe_exit(live[name].poll())})"
                    return res
            monitor = StepMonitor(dom)
            time.sleep(0.5)
            # as bench.run_bench: every reader matched before step 0, a generous injector wait
            plant_params = {"mode": "lockstep", "min_state_readers": 3, "min_sensors_readers": 2,
                            "injector_timeout_s": 2.0, **_plant_params(sim_s)}
            start("plant", bench.node_cmd("engine_plant_node", "engine_plant_node", "engine_plant", plant_params))
            deadline = time.monotonic() + timeout_s
            ended = ""

            def run_over() -> str:
                p, d = live["plant"], live["drive_cycle"]
                if p.poll() is not None:
                    return f"plant {procs.describe_exit(p.poll())}"
                if d.poll() is not None and d.poll() != 0:
                    return f"drive_cycle {procs.describe_exit(d.poll())}"
                if time.monotonic() > deadline:
                    return f"timeout after {timeout_s:.0f} s"
                return ""

            checks: list[threading.Thread] = []
            not_before = 0   # plant step: the previous recovery's window is over
            for k in plan:
                target = max(int(round(k.at_s / DT_S)), not_before)
                if k.node == "plant":   # the last event: before the run's own end even when recoveries ran late
                    target = min(target, int(round(sim_s / DT_S)) - 200)
                while monitor.step < target and not (ended := run_over()):
                    time.sleep(0.02)
                if ended:
                    k.note = f"not killed: the run ended first ({ended})"
                    break
                k.kill_step = monitor.step
                victim = live[k.node]
                t_kill = time.monotonic()
                victim.signal(signal.SIGKILL)
                victim.popen.wait(10)
                _shm_clean()
                log(f"[chaos] step {k.kill_step} (t = {k.kill_step * DT_S:.2f} s): SIGKILL {k.node}")
                if k.node == "plant":
                    k.note = ("the plant's state (engine, manifold, wall film, sensor lags) died with it: the run "
                              "ends here, stopped cleanly (not restarted)")
                    k.restart_wall_s = 0.0
                    ended = "plant killed (scheduled last event)"
                    break
                time.sleep(restart_delay_s)   # a supervisor's restart delay
                cmd = cmds[k.node]
                if k.node == "recorder":
                    # the restart waits for the repair only; the crashed part's gaps are read while the run goes
                    # on (the appending recorder writes the whole bag's recording.json at its close)
                    (bag / gaps.SIDECAR_NAME).unlink(missing_ok=True)
                    doc = reindex(bag, log=lambda s: log(f"[chaos] reindex: {s}"), gap_report=False)
                    crashed = [bag / f for f in doc["rosbag2_bagfile_information"]["relative_file_paths"]]
                    life = lives["recorder"]
                    cmd = cmd + ["--append"]
                p = start(k.node, cmd)
                needle = "resumed at plant step" if k.node == "drive_cycle" else READY[k.node]
                if not bench.wait_for_line(p, needle, 90.0):
                    k.note = f"restart failed ({procs.describe_exit(p.poll())}): {p.log_text()[-300:]}"
                    ended = f"{k.node} restart failed"
                    break
                k.restart_wall_s = round(time.monotonic() - t_kill, 2)
                k.back_step = monitor.step
                # the node is up; its recovery (grant back, first output) follows within about a second of wall
                not_before = monitor.step + RECOVERY_SPACING_STEPS
                if k.node == "recorder":   # the crashed part, repaired, read by every reader (while the run goes on)
                    def _check(k=k, crashed=crashed, life=life):
                        rep = gaps.report_of_files(crashed)
                        k.prefix_lossless = all(rep["topics"].get(t, {}).get("missing_steps", 1) == 0
                                                for t in PREFIX_TOPICS)
                        (out / f"recording_before_kill_{life}.json").write_text(json.dumps(rep, indent=1))
                        k.readable, why = _interop_check(bag)
                        if why:
                            k.note += why
                    th = threading.Thread(target=_check, daemon=True)
                    th.start()
                    checks.append(th)
                if k.node == "drive_cycle":
                    m = re.search(r"resumed at plant step (\d+)", p.log_text())
                    k.recovery_step = int(m.group(1)) if m else None
                log(f"[chaos] {k.node} restarted ({k.restart_wall_s:.1f} s wall)")
            while not ended:
                ended = run_over()
                time.sleep(0.2)
            plant_rc = live["plant"].poll()
            planned_plant_kill = ended.startswith("plant killed")
            res.completed = (plant_rc == 0 or planned_plant_kill) and not any(
                "restart failed" in k.note for k in plan)
            res.message = "" if res.completed else ended
            # Orderly stop as bench.run_bench: inputs first, the recorder drains and closes the bag.
            bench._wait_recorder_idle(bag)
            procs.stop_all([live[n] for n in ("plant", "drive_cycle", "controller") if live[n].running()], 10.0)
            for th in checks:   # the crashed part's check reads metadata.yaml: done before the recorder rewrites it
                th.join(600.0)
            live["recorder"].stop(timeout_s=180.0)   # appended: the gap report re-reads the whole bag
            if not live["recorder"].exited_cleanly():
                res.failures.append(f"recorder did not close the bag ({procs.describe_exit(live['recorder'].poll())})")
            procs.stop_all([live["catalyst"]], 5.0)
        finally:
            if monitor is not None:
                monitor.close()
            procs.stop_all(every, timeout_s=5.0)
    if not analyse_bag:
        res.wall_s = round(time.monotonic() - t_wall, 1)
        return res
    res.final_readable, why = _interop_check(bag)
    if why:
        res.failures.append(f"final bag: {why}")
    base_bag = None
    if base_th is not None:
        base_th.join(timeout_s)
        if base_err and base_err[0]:
            res.failures.append(base_err[0])
        elif base_err:
            base_bag = out / "baseline" / "bag"
    analyse(res, bag, base_bag)
    res.wall_s = round(time.monotonic() - t_wall, 1)
    return res


# ------------------------------------------------------------------------------------------------ analysis
def _load(bag: Path) -> dict:
    from afr_bench.bag.reader import topic_arrays
    fields = ("time_s", "lambda_cylinder", "flags", "fuel_source", "injected_fuel_g_s", "fuel_command_g_s")
    st = topic_arrays(bag, "/engine/state", ["step", *fields])
    steps, first = np.unique(st["step"].astype(np.int64), return_index=True)   # republished steps once
    out = {"steps": steps, **{f: st[f][first] for f in fields}}
    inj = topic_arrays(bag, "/plant/injector_cmd", ["step", "fuel_mass_flow_g_s"])
    out["inj"] = dict(zip(inj["step"].astype(np.int64).tolist(), inj["fuel_mass_flow_g_s"].tolist()))
    th = topic_arrays(bag, "/plant/throttle_cmd", ["step", "throttle_deg"])
    out["throttle"], first = np.unique(th["step"].astype(np.int64), return_index=True)
    out["throttle_deg"] = th["throttle_deg"][first]
    out["catalyst"] = np.unique(topic_arrays(bag, "/catalyst/state", ["step"])["step"].astype(np.int64))
    return out


def _gap_after(present: np.ndarray, start: int) -> tuple[int, int] | None:
    """The first run of missing steps at or after ``start`` in the sorted array ``present`` (inclusive)."""
    later = present[present >= start]
    if later.size == 0:
        return None
    if later[0] > start:
        return start, int(later[0]) - 1
    d = np.flatnonzero(np.diff(later) > 1)
    if d.size == 0:
        return None
    return int(later[d[0]]) + 1, int(later[d[0] + 1]) - 1


def _gaps(present: np.ndarray) -> list[tuple[int, int]]:
    """Every run of missing steps (inclusive) between 0 and the last step of the sorted array ``present``."""
    out = []
    for i in np.flatnonzero(np.diff(np.concatenate(([-1], present))) > 1).tolist():
        out.append((int(present[i - 1]) + 1 if i else 0, int(present[i]) - 1))
    return out


def _fuel_class(d: dict, recorder_gaps: list[tuple[int, int]]) -> dict[int, str]:
    """Fuel of step j (applied over [t_j, t_j+1), reported in the state of step j+1): command | unrecorded | held |
    watchdog | none. ``unrecorded``: the plant applied a new command from its owner (fuel_source names it and the
    commanded fuel changed) that the bag lacks; ``held``: the previous command again (the watchdog's hold, the
    commanded fuel bit-identical). Classified only where the bag has the states of j and j+1 and the injector
    topic was recorded (around a recorder crash the topics' recordings stop and resume a few steps apart)."""
    steps, src = d["steps"], d["fuel_source"]
    have = set(steps.tolist())
    inj_steps = np.array(sorted(d["inj"]), dtype=np.int64)
    blind: set[int] = set()
    for g0, g1 in recorder_gaps:
        before = inj_steps[inj_steps < g0]
        after = inj_steps[inj_steps > g1]
        lo = int(before[-1]) + 1 if before.size else 0
        hi = int(after[0]) - 1 if after.size else int(steps[-1])
        blind.update(range(lo, hi + 1))
    out = {}
    cmd = d["fuel_command_g_s"]
    for i, k in enumerate(steps.tolist()):
        j = k - 1
        if j < 0 or j not in have or j in blind:
            continue
        s = str(src[i])
        if j in d["inj"]:
            out[j] = "command"
        elif s == "watchdog" or int(d["flags"][i]) & FLAG_WATCHDOG:
            out[j] = "watchdog"
        elif not s:
            out[j] = "none"
        elif i > 0 and steps[i - 1] == j and cmd[i] == cmd[i - 1]:
            out[j] = "held"
        else:
            out[j] = "unrecorded"
    return out


def _lambda_out(d: dict) -> np.ndarray:
    """Per state of ``d``: lambda judged (combustion, t >= 1 s: step 0 has none yet) and outside LAMBDA_BAND."""
    lam, flags, t = d["lambda_cylinder"], d["flags"].astype(np.int64), d["time_s"]
    judged = (t >= 1.0) & ((flags & NO_LAMBDA_FLAGS) == 0)
    return judged & ~((lam >= LAMBDA_BAND[0]) & (lam <= LAMBDA_BAND[1]))


def analyse(res: ChaosResult, bag: Path, base_bag: Path | None = None) -> None:
    """Fill the per-kill figures and the failures of the done-when criteria from the bag.

    With ``base_bag`` (the same run without kills) a lambda excursion counts only where the undisturbed run is
    inside the band at that step: NEDC's tip-ins take the in-cylinder lambda out of the band on an undisturbed
    bench too (docs/CHAOS.md), and those are not the kills' doing.
    """
    d = _load(bag)
    steps = d["steps"]
    if steps.size == 0:
        res.failures.append("the bag holds no /engine/state")
        return
    res.final_step = int(steps[-1])
    lost = np.setdiff1d(np.arange(0, res.final_step + 1), steps)
    res.lost_steps = int(lost.size)
    outside = _lambda_out(d)
    res.lambda_out_total = int(outside.sum())
    same: dict[int, float] = {}
    if base_bag is not None:
        b = _load(base_bag)
        b_out = dict(zip(b["steps"].tolist(), _lambda_out(b).tolist()))
        res.lambda_out_baseline = int(sum(b_out.values()))
        same = dict(zip(b["steps"].tolist(), b["lambda_cylinder"].tolist()))
        outside = outside & np.array([not b_out.get(k, False) for k in steps.tolist()], dtype=bool)
    rec_gaps = {}
    for k in res.kills:
        if k.node == "recorder" and k.kill_step is not None:
            # the gap of the crash: it ends after the kill step and began before it (the open chunk, up to the
            # flush interval of wall time, died with the recorder) or just after it (the kill lags the monitor)
            g = next((g for g in _gaps(steps) if g[1] >= k.kill_step - 1 and g[0] <= k.kill_step + 100), None)
            if g is not None:
                rec_gaps[id(k)] = g
    fuel = _fuel_class(d, list(rec_gaps.values()))
    # throttle steps missing from the bag where the plant's state of the next step is there (the plant steps only
    # with a throttle command), away from the recorder's crashes
    rec_blind = set()
    for g0, g1 in rec_gaps.values():
        before, after = d["throttle"][d["throttle"] < g0], d["throttle"][d["throttle"] > g1]
        rec_blind.update(range(int(before[-1]) + 1 if before.size else 0, int(after[0]) if after.size else g1 + 1))
    have = set(steps.tolist())
    unrecorded_thr = set(np.setdiff1d(steps[:-1], d["throttle"]).tolist()) - rec_blind
    unrecorded_thr = {j for j in unrecorded_thr if j + 1 in have}
    in_window = np.zeros(steps.size, dtype=bool)
    # the recorder's crash gaps first: the open chunk that died with it reaches back before its kill, into an
    # earlier kill's window, and those steps are the recorder's loss, not that kill's
    recorder_lost: set[int] = {j for g0, g1 in rec_gaps.values() for j in range(g0, g1 + 1)}
    lost_not_rec = np.array([s for s in lost.tolist() if s not in recorder_lost], dtype=np.int64)
    first_ctl = min([c.kill_step for c in res.kills if c.node == "controller" and c.kill_step is not None],
                    default=None)
    for k in res.kills:
        if k.kill_step is None:
            continue
        ks = k.kill_step
        if k.node == "recorder" and id(k) in rec_gaps:
            g = rec_gaps[id(k)]
            k.lost_steps = g[1] - g[0] + 1
            k.recovery_step = g[1] + 1
        elif k.node == "recorder":   # no gap: the writers' transient-local history covered the recorder's absence
            k.recovery_step = k.back_step
        elif k.node == "controller":
            applied = ("command", "unrecorded")
            silent = [j for j in range(ks, res.final_step) if fuel.get(j) not in (None, *applied)]
            if silent:
                s0 = silent[0]
                back = next((j for j in range(s0, res.final_step) if fuel.get(j) in applied), None)
                k.recovery_step = back
                wd = next((j for j in range(s0, back or res.final_step) if fuel.get(j) == "watchdog"), None)
                k.watchdog_after = None if wd is None else wd - s0 + 1
                if wd is None and back is not None and back - s0 < WATCHDOG_STEPS:
                    k.note += f"back after {back - s0} held step(s), before the watchdog was due; "
                i = int(np.searchsorted(steps, back)) if back is not None else steps.size
                if i + 1 < steps.size and steps[i] == back and steps[i + 1] == back + 1:
                    # state `back` carries the fuel of step back-1 (watchdog or held), state back+1 the new command
                    before, new = float(d["injected_fuel_g_s"][i]), float(d["fuel_command_g_s"][i + 1])
                    if before > 0:
                        k.fuel_jump_pct = round(100.0 * (new - before) / before, 1)
            else:   # the restarted node answered within the plant's injector wait: no step lost its command
                k.recovery_step = ks
                k.note += ("no silent step after the kill: back before the watchdog was due (the plant waited for "
                           "the step's command); ")
        elif k.node == "catalyst":
            g = _gap_after(d["catalyst"], ks - 5)
            k.recovery_step = None if g is None else g[1] + 1
            if g is not None:
                k.note += f"/catalyst/state absent for steps {g[0]}..{g[1]}, restarted from its initial state; "
        hi = (k.recovery_step if k.recovery_step is not None else ks) + RECOVERY_TAIL_STEPS
        w = (steps >= ks) & (steps <= hi)
        in_window |= w
        k.lambda_out = int((outside & w).sum())
        if k.node == "controller" and k.recovery_step is not None:
            k.lambda_out_back = int((outside & w & (steps >= k.recovery_step)).sum())
            at = np.flatnonzero(steps == k.recovery_step)
            k.lambda_at_back = round(float(d["lambda_cylinder"][at[0]]), 3) if at.size else None
            near = np.abs(d["throttle"] - k.recovery_step) <= round(0.5 / DT_S)
            if near.any():
                k.throttle_span_back = round(float(np.ptp(d["throttle_deg"][near])), 2)
            k.note += f"{k.lambda_out_back} of them from the recovery on; "
        if same and k.node in ("drive_cycle", "recorder", "catalyst") and (first_ctl is None or first_ctl > ks):
            # nothing before this window changed the engine's inputs, up to the controller's kill: there the run
            # must be the undisturbed one
            wc = w if first_ctl is None else w & (steps < first_ctl)
            pairs = [(same[s], v) for s, v in zip(steps[wc].tolist(), d["lambda_cylinder"][wc].tolist()) if s in same]
            cut = (f" (up to the controller's kill at step {first_ctl})"
                   if first_ctl is not None and first_ctl <= hi else "")
            if pairs:
                eq = all(x == y for x, y in pairs)
                k.note += f"lambda bit-identical to the undisturbed run in the window: {eq}{cut}; "
            else:   # e.g. the recorder back only after the controller's kill: nothing recorded to compare
                k.note += f"lambda bit-identical to the undisturbed run in the window: not comparable, no step{cut}; "
        cls = [fuel.get(j) for j in range(ks, hi + 1)]
        k.held_steps, k.watchdog_steps = cls.count("held"), cls.count("watchdog")
        # unrecorded commands up to the next kill: the restarted node's first messages may outlast the window
        until = min([c.kill_step for c in res.kills if c.kill_step is not None and c.kill_step > ks],
                    default=res.final_step)
        k.unrecorded_cmds = sum(1 for j in range(ks, until) if fuel.get(j) == "unrecorded")
        if k.node == "drive_cycle":   # the plant stepped on: it had a throttle command for every step it published
            k.unrecorded_cmds += len(unrecorded_thr & set(range(ks, until)))
        k.no_command_steps = cls.count("none")
        if k.node != "recorder":
            k.lost_steps = int(((lost_not_rec >= ks) & (lost_not_rec <= hi)).sum())
        k.problems = _kill_problems(k)
        k.ok = not k.problems
    res.lost_outside_recorder = int(lost_not_rec.size)
    res.lambda_out_outside = int((outside & ~in_window).sum())
    ctl = [k.kill_step for k in res.kills if k.node == "controller" and k.kill_step is not None]
    if ctl:
        res.lambda_out_outside_after_controller = int((outside & ~in_window & (steps >= min(ctl))).sum())
    res.no_command_steps = sum(1 for c in fuel.values() if c == "none")
    res.unrecorded_cmds = sum(1 for c in fuel.values() if c == "unrecorded") + len(unrecorded_thr)
    _criteria(res)


def _kill_problems(k: Kill) -> list[str]:
    """The done-when criteria this kill breaks (empty: none)."""
    if k.kill_step is None:
        return ["not killed: " + (k.note.strip("; ") or "the run ended first")]
    out = []
    if "restart failed" in k.note:
        out.append(k.note.strip("; "))
    if (k.lambda_out or 0) > MAX_LAMBDA_OUT_PER_KILL:
        out.append(f"{k.lambda_out} steps with lambda outside {LAMBDA_BAND} (allowed {MAX_LAMBDA_OUT_PER_KILL})")
    if k.no_command_steps:
        out.append(f"{k.no_command_steps} steps without a fuel command")
    if k.node == "controller":
        early = k.watchdog_after is None and k.recovery_step is not None and "before the watchdog was due" in k.note
        if not early and (k.watchdog_after is None or k.watchdog_after > WATCHDOG_STEPS):
            out.append(f"watchdog took the injector after {k.watchdog_after} steps (allowed {WATCHDOG_STEPS})")
        if k.recovery_step is None:
            out.append("the restarted controller never took the grant back")
    if k.node == "recorder" and not (k.prefix_lossless and k.readable):
        out.append(f"crashed bag: lossless up to the crash {k.prefix_lossless}, readable after reindex {k.readable}")
    if k.node != "recorder" and k.lost_steps:
        out.append(f"{k.lost_steps} steps missing from the bag")
    if k.unrecorded_cmds:
        out.append(f"{k.unrecorded_cmds} applied commands missing from the bag")
    return out


def _criteria(res: ChaosResult) -> None:
    f = res.failures
    if not res.completed:
        f.append(f"the run did not complete: {res.message}")
    for k in res.kills:
        if k.kill_step is None and not k.problems:
            k.problems = _kill_problems(k)
        f += [f"kill of {k.node}: {why}" for why in k.problems]
    n_kills = sum(1 for k in res.kills if k.kill_step is not None)
    caused = res.lambda_out_outside + sum(k.lambda_out or 0 for k in res.kills)
    if caused > MAX_LAMBDA_OUT_PER_KILL * n_kills:
        f.append(f"{caused} step(s) with lambda outside {LAMBDA_BAND} caused by {n_kills} kill(s) "
                 f"(allowed {MAX_LAMBDA_OUT_PER_KILL} per kill; {res.lambda_out_outside} away from the recoveries)")
    if res.no_command_steps:
        f.append(f"{res.no_command_steps} step(s) without a fuel command")
    if res.lost_outside_recorder:
        f.append(f"{res.lost_outside_recorder} step(s) missing from the bag outside the recorder's crash")
    if res.unrecorded_cmds:
        f.append(f"{res.unrecorded_cmds} command(s) the plant applied are missing from the bag (a restarted "
                 f"publisher's first messages, before the recorder matched it)")
    if not res.final_readable:
        f.append("the final bag is not readable by every reader")


def table(res: ChaosResult) -> str:
    head = ("| node | kill step | restart [s wall] | recovery step | λ out | held | watchdog | no cmd | lost | "
            "unrecorded cmds | other |\n|---|---|---|---|---|---|---|---|---|---|---|\n")
    rows = []
    for k in res.kills:
        other = []
        if k.watchdog_after is not None:
            other.append(f"watchdog after {k.watchdog_after} step(s)")
        if k.fuel_jump_pct is not None:
            other.append(f"grant-back fuel step {k.fuel_jump_pct:+.1f} %")
        if k.prefix_lossless is not None:
            other.append(f"crashed part lossless: {k.prefix_lossless}, readable after reindex: {k.readable}")
        if k.note:
            other.append(k.note.strip("; "))
        rows.append(f"| {k.node} | {k.kill_step} | {k.restart_wall_s} | {k.recovery_step} | {k.lambda_out} | "
                    f"{k.held_steps} | {k.watchdog_steps} | {k.no_command_steps} | {k.lost_steps} | "
                    f"{k.unrecorded_cmds} | "
                    f"{'; '.join(other)} {'' if k.ok else '**FAIL**'} |")
    base = ("no baseline" if res.lambda_out_baseline is None else
            f"undisturbed run {res.lambda_out_baseline}, so caused by the kills: in the recovery windows "
            f"{sum(k.lambda_out or 0 for k in res.kills)}, elsewhere {res.lambda_out_outside}")
    foot = (f"\nseed {res.seed}, {res.sim_s:g} s NEDC, final step {res.final_step}, completed {res.completed}; "
            f"lost steps {res.lost_steps} (outside the recorder crash: {res.lost_outside_recorder}); steps with λ "
            f"outside {LAMBDA_BAND}: {res.lambda_out_total} ({base}); steps without fuel command "
            f"{res.no_command_steps}; final bag readable after the run: {res.final_readable}; wall {res.wall_s:.0f} s\n"
            f"λ out: steps outside the band in the window [kill, recovery + {RECOVERY_TAIL_STEPS}] where the "
            f"undisturbed run is inside; held / watchdog / no cmd: fuel of the steps in that window; lost: steps "
            f"missing from the bag\n")
    return head + "\n".join(rows) + foot


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--sim-s", type=float, default=1180.0, help="simulated seconds of NEDC (default: all 1180)")
    ap.add_argument("--controller", default="pid", help="pid | fuzzy_pid | nn")
    ap.add_argument("--kill", default=",".join(NODES + ("plant",)),
                    help="comma-separated nodes to kill once each (the plant, if listed, last)")
    ap.add_argument("--out", type=Path, default=None, help="output directory (default out/chaos_seed<N>)")
    ap.add_argument("--json", type=Path, default=None, help="write the result as JSON here")
    ap.add_argument("--no-baseline", action="store_true",
                    help="no undisturbed run alongside (lambda excursions then count against the absolute band)")
    a = ap.parse_args(argv)
    kills = [n.strip() for n in a.kill.split(",") if n.strip()]
    bad = [n for n in kills if n not in NODES + ("plant",)]
    if bad or len(set(kills)) != len(kills):
        print(f"chaos: --kill: each of {NODES + ('plant',)} at most once, got {kills}", file=sys.stderr)
        return 2
    out = a.out or REPO / "out" / f"chaos_seed{a.seed}"
    try:
        res = run(a.seed, a.sim_s, out, kills, controller=a.controller, with_baseline=not a.no_baseline)
    except (ValueError, FileExistsError) as exc:
        print(f"chaos: {exc}", file=sys.stderr)
        return 2
    print(table(res))
    for f in res.failures:
        print(f"FAIL: {f}")
    if a.json:
        a.json.write_text(json.dumps(asdict(res), indent=2))
    return 1 if res.failures else 0


if __name__ == "__main__":
    sys.exit(main())
