"""The controller hand-over state machine (core/handover.py) without ROS: every transition and the races the DDS
tests found, with message delivery order and time under the test's control.

Success means: in lockstep every step gets exactly one command, and from the switch step on it comes from the
target; the target's first command is its own ``step`` after tracking every earlier applied command (bumpless);
a release that overtakes the arming, sensors that arrive before the confirmation, and a lagging graph view
(a peer is dead only when absent from the graph AND silent for PEER_DEAD_AFTER_S) never give a step two
commands; activation is refused while another live node is active; after a signal (also during start-up)
nothing is answered; a re-published step is answered with the cached command, never a second ``step``.
"""
from __future__ import annotations

from collections import defaultdict

import pytest

from afr_controller_node.core.handover import (BUFFER_STEPS, Activate, CallPeer, Deactivate, HandoverMachine, Log,
                                               PeerStatus, PublishCommand, PublishStatus, Reply)
from afr_hil_common.lockstep import PEER_DEAD_AFTER_S


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class FakeController:
    """Records calls; ``step`` answers a fuel that says who computed it and for which sensors."""

    def __init__(self, base: float):
        self.base = base
        self.steps: list[int] = []
        self.tracked: list[tuple[int, float]] = []

    def step(self, sensors, dt_s):
        self.steps.append(sensors)
        return self.base + sensors * 1e-6

    def track(self, sensors, applied, dt_s):
        self.tracked.append((sensors, applied))


class Net:
    """Controller machines on an in-memory bus: actions become queued events for the others (FIFO unless a
    test delivers a chosen event first); a lockstep plant publishes sensors and records the commands."""

    def __init__(self, **kinds):
        self.clock = Clock()
        self.m = {f"/{n}": HandoverMachine(f"/{n}", kind, FakeController(0.001 * (i + 1)), self.clock)
                  for i, (n, kind) in enumerate(kinds.items())}
        self.queue: list[tuple[str, str, object]] = []
        self.cmds: dict[int, list[str]] = defaultdict(list)
        self.replies: list[Reply] = []
        self.lifecycle: list[tuple[str, str]] = []
        self.graph = set(self.m)
        self.k = 0

    def ctrl(self, n: str) -> FakeController:
        return self.m[n].ctrl

    def emit(self, src: str, actions: list) -> None:
        for a in actions:
            if isinstance(a, PublishCommand):
                self.cmds[a.step].append(src)
                self.queue += [(o, "cmd", (a.step, a.fuel_kg_s, src)) for o in self.m if o != src]
            elif isinstance(a, PublishStatus):
                st = PeerStatus(src, self.m[src].kind, a.active, a.last_step)
                self.queue += [(o, "status", st) for o in self.m if o != src]
            elif isinstance(a, CallPeer):
                self.queue.append((a.node, "switch", (a.target, a.at_step)))
            elif isinstance(a, Reply):
                self.replies.append(a)
            elif isinstance(a, (Activate, Deactivate)):
                self.lifecycle.append((src, type(a).__name__))

    def handle(self, dest: str, kind: str, payload) -> None:
        m = self.m[dest]
        if kind == "sensors":
            out = m.on_sensors(payload, payload, 0.01)
        elif kind == "cmd":
            out = m.on_command(*payload)
        elif kind == "status":
            out = m.on_status(payload)
        else:
            out = m.on_switch(*payload)
        self.emit(dest, out)

    def deliver(self, dest: str | None = None, kind: str | None = None) -> bool:
        """Deliver the first queued event matching (dest, kind); False if there is none."""
        for i, (d, k, p) in enumerate(self.queue):
            if (dest is None or d == dest) and (kind is None or k == kind):
                del self.queue[i]
                self.handle(d, k, p)
                return True
        return False

    def flush(self) -> None:
        while self.deliver():
            pass

    def publish_sensors(self) -> int:
        k = self.k
        self.queue += [(n, "sensors", k) for n in self.m]
        self.k += 1
        return k

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.publish_sensors()
            self.flush()

    def tick(self, *names: str) -> None:
        for n in names or tuple(self.m):
            self.m[n].on_graph(self.graph)
            self.emit(n, self.m[n].on_tick())

    def activate(self, n: str) -> None:
        ok, out = self.m[n].on_lifecycle_activate()
        assert ok
        self.emit(n, out)
        self.flush()

    def switch(self, called: str, target: str, at_step: int = 0) -> None:
        self.emit(called, self.m[called].on_switch(target, at_step))


def one_source_per_step(net: Net, steps) -> list[str]:
    srcs = []
    for k in steps:
        assert len(net.cmds[k]) == 1, f"step {k} has commands from {net.cmds[k]}"
        srcs.append(net.cmds[k][0])
    return srcs


@pytest.fixture
def net():
    n = Net(a="pid", b="nn")
    n.tick()
    n.flush()
    n.activate("/a")
    return n


# ------------------------------------------------------------------------------------------ the normal switch
def test_switch_now_hands_over_from_the_next_step_and_is_bumpless(net):
    net.step(10)
    net.switch("/a", "b")                      # by kind; S = last_step + 1 = 10, A already answered 9
    assert net.replies[-1] == Reply(True, "switching to /b at step 10", 10)
    assert ("/a", "Deactivate") in net.lifecycle and not net.m["/a"].active
    net.flush()
    assert net.m["/b"].active and ("/b", "Activate") in net.lifecycle
    net.step(10)
    assert one_source_per_step(net, range(20)) == ["/a"] * 10 + ["/b"] * 10
    # B tracked every command A applied, in step order, before its own first step
    assert [s for s, _ in net.ctrl("/b").tracked] == list(range(10))
    assert net.ctrl("/b").steps == list(range(10, 20)) and net.ctrl("/a").steps == list(range(10))
    # A is now the standby and tracks B
    assert [s for s, _ in net.ctrl("/a").tracked] == list(range(10, 20))


def test_a_release_status_before_the_released_command_and_the_arming(net):
    """Seen in the demo (ecu -> NN, two hand-overs in one run): A answers its last step k and releases; B gets the
    sensors of k and A's status {inactive, last_step: k} before A's command for k (another topic) and before the
    arming request. Success: B activates without answering k (the status says A answered it), from k + 1 on;
    every step has exactly one command (before the fix B answered k too)."""
    net.step(6)
    net.switch("/a", "/b", at_step=7)                       # A still answers 6, then releases
    k = net.publish_sensors()                               # step 6
    net.deliver("/a", "sensors")                            # A answers 6 and releases (status last_step 6)
    assert not net.m["/a"].active and net.m["/a"].status().last_step == k
    net.deliver("/b", "sensors")                            # B buffers step 6
    net.deliver("/b", "status")                             # A's release status overtakes its command ...
    net.deliver("/b", "switch")                             # ... and the arming request arrives
    assert net.m["/b"].active and net.cmds[k] == ["/a"]
    net.flush()
    net.step(2)
    assert one_source_per_step(net, range(9)) == ["/a"] * 7 + ["/b"] * 2


def test_switch_at_a_future_step_and_sensors_before_the_confirmation(net):
    net.step(5)
    net.switch("/a", "/b", at_step=8)
    assert net.replies[-1].switched_at_step == 8 and net.m["/a"].active   # A still answers 5..7
    net.flush()
    assert net.m["/b"].armed_from == "/a" and not net.m["/b"].active
    net.step(2)                                                           # 5, 6 from A
    k = net.publish_sensors()                                             # step 7: A answers and releases
    net.deliver("/a", "sensors")
    assert not net.m["/a"].active and net.m["/a"].status().last_step == 7
    net.deliver("/b", "sensors")
    net.deliver("/b", "cmd")                                              # B tracks A's step 7
    # the plant publishes step 8; B gets its sensors before A's confirming status
    k = net.publish_sensors()
    assert net.deliver("/b", "sensors") and not net.cmds[k]              # buffered: not confirmed yet
    assert net.deliver("/b", "status") and net.m["/b"].active            # confirmation: answer 8 at once
    assert net.cmds[k] == ["/b"]
    assert [s for s, _ in net.ctrl("/b").tracked] == list(range(8)) and net.ctrl("/b").steps == [8]
    net.flush()
    net.step(3)
    assert one_source_per_step(net, range(12)) == ["/a"] * 8 + ["/b"] * 4


def test_a_release_overtaking_the_arming(net):
    """A releases at once and its status reaches B before the arming request: B finds no active node and
    activates; it answers the newest step nobody answered, never one that A answered."""
    net.step(6)
    net.switch("/a", "/b")
    k = net.publish_sensors()                               # step 6, plant waiting (A released after 5)
    net.deliver("/b", "status")                             # A inactive, last_step 5: B is not armed yet
    assert not net.m["/b"].active
    net.deliver("/b", "sensors")
    assert not net.cmds[k]
    net.deliver("/b", "switch")                             # the arming request arrives last
    assert net.m["/b"].active and net.cmds[k] == ["/b"]
    assert net.replies[-1].message.startswith("no active controller")
    net.flush()
    net.step(2)
    assert one_source_per_step(net, range(9)) == ["/a"] * 6 + ["/b"] * 3


def test_no_active_node_switch_answers_nothing_already_answered():
    net = Net(a="pid", b="nn")
    net.tick()
    net.flush()
    net.activate("/a")
    net.step(3)
    # B has sensors and the applied command of step 2, A's inactive status overtook: B must not answer 2
    m = net.m["/b"]
    net.emit("/a", net.m["/a"].on_switch("/b", 0))
    net.queue = [e for e in net.queue if e[1] != "switch"]
    net.flush()
    m.on_sensors(2, 2, 0.01)                                 # a late duplicate delivery of step 2
    net.emit("/b", m.on_switch("/b", 0))
    assert m.active and net.cmds[2] == ["/a"]


def test_arming_request_before_the_release_never_answers_a_step_below_the_switch_step(net):
    """A releases after step 5 and asks B to take over from S = 6; B gets that request before A's last command
    and its release status, while its graph view has lost A and A has been silent (so A looks dead): B activates
    at once (nobody seems to drive) but must not answer step 5, which A answered; it answers from step 6 on."""
    net.step(5)                                             # steps 0..4 by A
    k = net.publish_sensors()                               # step 5: A answers it, B buffers it
    net.deliver("/a", "sensors")
    net.deliver("/b", "sensors")
    net.switch("/a", "/b")                                  # A: S = 6, releases after 5, calls B
    net.clock.t += 10.0                                     # A silent for B ...
    net.m["/b"].on_graph({"/b"})                            # ... and gone from B's graph view
    assert not net.m["/b"].alive("/a")
    net.deliver("/b", "switch")                             # the arming request overtakes A's command and status
    assert net.m["/b"].active
    assert net.cmds[k] == ["/a"]                            # B did not answer step 5
    net.m["/b"].on_graph(set(net.m))
    net.flush()
    net.step(2)
    assert one_source_per_step(net, range(8)) == ["/a"] * 6 + ["/b"] * 2


# ------------------------------------------------------------------------------------------ liveness
def test_peer_dead_only_when_absent_from_the_graph_and_silent(net):
    b, clock = net.m["/b"], net.clock
    assert b.alive("/a")
    b.on_graph(set())                                         # a lagging graph view: A looks gone ...
    clock.t += PEER_DEAD_AFTER_S - 0.1
    assert b.alive("/a")                                      # ... but it spoke (graph/status) within the window
    net.emit("/a", net.m["/a"].on_tick())                     # its once-a-second status
    net.flush()
    clock.t += PEER_DEAD_AFTER_S - 0.1
    assert b.alive("/a")
    clock.t += 0.2
    assert not b.alive("/a")                                  # absent AND silent for PEER_DEAD_AFTER_S
    b.on_graph({"/a"})
    clock.t += 100.0
    assert b.alive("/a")                                      # in the graph: alive however silent


def test_lagging_graph_does_not_let_the_armed_standby_take_over(net):
    net.step(3)
    b = net.m["/b"]
    net.emit("/b", b.on_switch("/b", 0))                      # armed from A, A still active
    net.queue = [e for e in net.queue if e[1] != "switch"]    # the request to A is lost
    assert b.armed_from == "/a"
    net.graph = {"/b"}                                        # graph view lags: A missing
    for _ in range(5):
        net.clock.t += 1.0
        net.tick()                                            # A's status keeps coming once a second
        net.flush()
        net.step()
    assert not b.active
    assert one_source_per_step(net, range(net.k)) == ["/a"] * net.k


def test_armed_standby_takes_over_from_a_dead_peer_on_the_tick(net):
    net.step(3)
    b = net.m["/b"]
    net.emit("/b", b.on_switch("/b", 0))
    net.queue = [e for e in net.queue if e[1] != "switch"]
    del net.m["/a"]                                           # A dies: no status, gone from the graph
    net.graph = {"/b"}
    k = net.publish_sensors()
    net.flush()
    assert not net.cmds[k]
    net.clock.t += PEER_DEAD_AFTER_S - 0.5
    net.tick("/b")
    assert not b.active                                       # not yet: A spoke less than PEER_DEAD_AFTER_S ago
    net.clock.t += 1.0
    net.tick("/b")
    assert b.active and net.cmds[k] == ["/b"]                # the waiting step is answered at once


# ------------------------------------------------------------------------------------------ safety and requests
def test_activation_refused_while_another_live_node_is_active(net):
    ok, out = net.m["/b"].on_lifecycle_activate()
    assert not ok and isinstance(out[0], Log) and "/a is active" in out[0].text
    del net.m["/a"]
    net.graph = {"/b"}
    net.clock.t += PEER_DEAD_AFTER_S + 1
    net.m["/b"].on_graph(net.graph)
    ok, out = net.m["/b"].on_lifecycle_activate()             # A is dead: its stale "active" does not block
    assert ok and net.m["/b"].active and isinstance(out[0], PublishStatus) and out[0].active


def test_switch_request_answers(net):
    a, b = net.m["/a"], net.m["/b"]
    assert a.on_switch("lqr", 0) == [Reply(False, "unknown or ambiguous target 'lqr'")]
    assert a.on_switch("/a", 0) == [Reply(True, "already active", 0)]
    assert b.on_switch("/b", 0)[0] == CallPeer("/a", "/b", 0)          # standby target: arms, asks A
    assert b.on_switch("a", 0)[0] == CallPeer("/a", "/a", 0)           # standby, other target: forwards to A
    net.step(2)
    out = a.on_switch("/b", 5)
    assert out[-1] == Reply(True, "switching to /b at step 5", 5) and a.active
    assert a.on_switch("/b", 9) == [Reply(True, "hand-over already in progress", 5)]
    three = Net(a="pid", b="nn", c="nn")
    three.tick()
    three.flush()
    assert three.m["/a"].on_switch("nn", 0)[0].success is False        # two nodes run nn: ambiguous
    del net.m["/b"]
    a.on_lifecycle_deactivate()
    ok, _ = a.on_lifecycle_activate()
    net.graph = {"/a"}
    net.clock.t += PEER_DEAD_AFTER_S + 1
    a.on_graph(net.graph)
    assert a.on_switch("/b", 0) == [Reply(False, "target /b is not a live controller node")]


def test_external_deactivate_cancels_a_pending_release(net):
    a = net.m["/a"]
    net.step(2)
    a.on_switch("/b", 10)
    out = a.on_lifecycle_deactivate()                          # `ros2 lifecycle set` in between
    assert isinstance(out[0], PublishStatus) and not out[0].active
    assert a.release_after is None and a.handover_target is None
    assert a.on_lifecycle_deactivate() == []                   # idempotent (also after its own release)


def test_signal_during_start_up_answers_nothing_afterwards():
    net = Net(a="pid", b="nn")
    a = net.m["/a"]                                            # configured, waiting for autostart activation
    out = a.on_shutdown()
    assert out == [PublishStatus(False, 0, 0.0)]
    ok, _ = a.on_lifecycle_activate()                          # the pending autostart activation
    assert not ok and not a.active
    assert a.on_sensors(0, 0, 0.01) == [] and a.on_command(0, 1e-3, "/b") == [] and a.on_tick() == []
    assert a.on_switch("/a", 0) == [Reply(False, "shutting down")]
    assert a.ctrl.steps == [] and a.ctrl.tracked == []


# ------------------------------------------------------------------------------------------ steps
def test_repeated_step_is_answered_from_the_cache(net):
    """The plant re-publishes a step whose samples got lost: same command, the controller is not stepped."""
    a = net.m["/a"]
    net.step(3)
    first = [o for o in a.on_sensors(3, 3, 0.01)]
    again = a.on_sensors(3, 3, 0.01)
    assert again == first and len(again) == 1 and isinstance(again[0], PublishCommand)
    assert a.ctrl.steps == [0, 1, 2, 3]


def test_command_from_another_node_while_active_is_counted(net):
    out = net.m["/a"].on_command(4, 1e-3, "/b")
    assert net.m["/a"].double_publish_seen == 1 and out[0].level == "error"
    assert net.m["/a"].on_command(4, 1e-3, "/a") == []         # its own command, echoed by the middleware


def test_standby_tracks_each_applied_command_once_its_sensors_arrive_and_bounds_its_buffers():
    m = HandoverMachine("/b", "nn", FakeController(1e-3), Clock())
    m.on_command(0, 1e-3, "/a")                               # a command may overtake its sensors
    m.on_command(1, 2e-3, "/a")
    assert m.ctrl.tracked == []
    m.on_sensors(0, 0, 0.01)
    m.on_sensors(1, 1, 0.01)
    assert m.ctrl.tracked == [(0, 1e-3), (1, 2e-3)] and m.status().last_step == 1
    assert m.status().last_command_kg_s == 2e-3 and m.ctrl.steps == []
    for k in range(2, 2 + 3 * BUFFER_STEPS):                   # sensors without commands (e.g. no active node)
        m.on_sensors(k, k, 0.01)
    assert len(m.sensors_buf) <= BUFFER_STEPS + 1


def test_a_standby_lagging_behind_the_plant_takes_over_without_answering_old_steps(net):
    """B's queue lags: A answers steps up to 5 and releases (S = 6); B takes over on A's release status while the
    sensors of steps 3..5 (and A's commands for them) still wait in B's queues. B must not answer 3..5 (A did),
    tracks them with A's commands, answers from 6 on; nothing is reported as a double publish."""
    net.step(3)                                             # 0..2 by A, B in step
    for _ in range(3):                                      # steps 3..5: only A sees them
        k = net.publish_sensors()
        net.deliver("/a", "sensors")
    net.switch("/a", "/b", 6)                               # A released after 5 (its last_step), asks B for S = 6
    net.deliver("/b", "switch")                             # B armed: A still looks active to it
    net.deliver("/b", "status")                             # A inactive, last_step 5: B takes over
    assert net.m["/b"].active and not net.cmds[6]
    net.flush()                                             # B's lagging queue: sensors 3..5, A's commands 3..5
    assert [net.cmds[j] for j in (3, 4, 5)] == [["/a"]] * 3
    assert net.m["/b"].double_publish_seen == 0
    assert [t[0] for t in net.ctrl("/b").tracked][-3:] == [3, 4, 5]   # tracked in order before its first step
    net.step(2)
    assert one_source_per_step(net, range(8)) == ["/a"] * 6 + ["/b"] * 2


# ------------------------------------------------------------------------------- steps the plant's watchdog fuelled
def watchdog_fuel(sensors) -> float:
    return 0.5 + sensors * 1e-3     # stands in for MAF / AFR_stoich of the step's sensors


def test_a_restarted_node_tracks_the_watchdog_fuel_before_its_first_command():
    """A node restarted while the plant's watchdog fuels (nobody answered steps 0..9): on autostart=activate its
    controller tracks the newest such step with the watchdog's fuel before it steps (docs/CHAOS.md: a restarted
    PID came back +43 % at idle). Success: exactly one track, (9, watchdog fuel of 9), then its own step 10."""
    m = HandoverMachine("/b", "pid", FakeController(1e-3), Clock(), watchdog_fuel=watchdog_fuel)
    for k in range(10):
        assert m.on_sensors(k, k, 0.01) == []                # standby, no command from anybody
    ok, _ = m.on_lifecycle_activate()
    assert ok
    out = m.on_sensors(10, 10, 0.01)
    assert m.ctrl.tracked == [(9, watchdog_fuel(9))] and m.ctrl.steps == [10]
    assert [a.step for a in out if isinstance(a, PublishCommand)] == [10]


def test_a_standby_switched_in_after_the_active_node_died_continues_from_the_watchdog_fuel():
    """A answered 0..4 and died; nobody answered 5 and 6 (the plant held A's command, then fuelled on its
    watchdog) and B, switched in, answers 7 (the waiting step). Success: B tracked A's commands 0..4, then step 6
    (not the step right after A's last: the machine assumes one held step) with the watchdog's fuel, then
    stepped 7."""
    net = Net(a="pid", b="nn")
    net.m["/b"].watchdog_fuel = watchdog_fuel
    net.tick()
    net.flush()
    net.activate("/a")
    net.step(5)
    del net.m["/a"]
    net.graph = {"/b"}
    for _ in range(3):
        net.publish_sensors()
    net.flush()
    net.clock.t += PEER_DEAD_AFTER_S + 1.0
    net.tick("/b")
    net.switch("/b", "/b")
    b = net.ctrl("/b")
    assert b.tracked == [(k, 0.001 + k * 1e-6) for k in range(5)] + [(6, watchdog_fuel(6))]
    assert b.steps == [7] and net.cmds[7] == ["/b"]


def test_a_hand_over_between_live_nodes_never_tracks_the_watchdog_fuel(net):
    """Every step has a command: a take-over tracks the commands only (the watchdog fuel is for steps nobody
    answered). Success: B's tracked fuels are A's, none is the watchdog's, also when B got A's release status and
    the sensors of A's last step before A's command (the command is on its way: not a watchdog step)."""
    for m in net.m.values():
        m.watchdog_fuel = watchdog_fuel
    net.step(6)
    net.switch("/a", "/b", at_step=7)
    k = net.publish_sensors()                               # step 6: A answers and releases
    net.deliver("/a", "sensors")
    net.deliver("/b", "sensors")
    net.deliver("/b", "status")
    net.deliver("/b", "switch")
    net.flush()
    net.step(3)
    assert one_source_per_step(net, range(10)) == ["/a"] * 7 + ["/b"] * 3
    fuels = [f for _, f in net.ctrl("/b").tracked]
    assert fuels and all(abs(f - 0.5) > 0.1 for f in fuels) and k == 6


def test_a_fresh_node_up_while_the_plant_waits_tracks_that_steps_sensors_first():
    """Restarted while the plant waits on step 20 (the only sensors it gets): it tracks step 20's sensors with
    the watchdog's fuel, then steps 20. A node that stepped before (last_step >= 0) never does this for a
    skipped step (the plant held its command there). Success: tracked [(20, wd(20))] then step 20; none later."""
    m = HandoverMachine("/b", "pid", FakeController(1e-3), Clock(), watchdog_fuel=watchdog_fuel)
    assert m.on_lifecycle_activate()[0]
    out = m.on_sensors(20, 20, 0.01)
    assert m.ctrl.tracked == [(20, watchdog_fuel(20))] and m.ctrl.steps == [20]
    assert [a.step for a in out if isinstance(a, PublishCommand)] == [20]
    m.on_sensors(22, 22, 0.01)                                # step 21 never arrived
    assert m.ctrl.tracked == [(20, watchdog_fuel(20))] and m.ctrl.steps == [20, 22]


def test_a_fresh_node_at_the_first_step_of_a_run_tracks_nothing():
    m = HandoverMachine("/a", "pid", FakeController(1e-3), Clock(), watchdog_fuel=watchdog_fuel)
    assert m.on_lifecycle_activate()[0]
    m.on_sensors(0, 0, 0.01)
    assert m.ctrl.tracked == [] and m.ctrl.steps == [0]


def test_a_late_release_status_step_is_tracked_with_the_held_command(net):
    """Review find: A answers 6 and releases (switch step 7); B gets A's command 6, then the sensors of 7 and 8
    before A's release status. The plant held A's command 6 for step 7 (nobody answered it: the arbiter holds the
    last command for the step after a release) and B answers 8. Success: B tracks step 7 with A's command 6, not
    the watchdog's fuel (which would undo B's alignment on A: a trim-sized bump)."""
    for m in net.m.values():
        m.watchdog_fuel = watchdog_fuel
    net.step(6)
    net.switch("/a", "/b", at_step=7)
    net.publish_sensors()                                   # step 6
    net.deliver("/a", "sensors")                            # A answers 6 and releases
    net.deliver("/b", "sensors")
    net.deliver("/b", "switch")                             # B armed
    net.deliver("/b", "cmd")                                # A's command 6
    net.publish_sensors()                                   # step 7: nobody answers (B is not confirmed yet)
    net.publish_sensors()                                   # step 8
    net.deliver("/b", "sensors")
    net.deliver("/b", "sensors")
    net.flush()                                             # A's status: B takes over, answers 8
    b = net.ctrl("/b")
    a6 = 0.001 + 6 * 1e-6
    assert b.tracked[-1] == (7, a6) and all(abs(f - 0.5) > 0.1 for _, f in b.tracked)
    assert net.cmds[8] == ["/b"] and not net.cmds[7]
