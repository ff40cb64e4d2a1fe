"""The live hand-over between controller nodes as a ROS-free state machine (the node is only its adapter).

Events in: sensors of step k, an injector command seen on the wire, a peer's status, a switch request, the
1 s timer tick, a graph view (the node names the middleware currently sees), lifecycle transitions requested
from outside. Time comes from an injected monotonic clock [s]. Actions out (a list, to be executed in order):
``Activate``/``Deactivate`` (lifecycle), ``PublishCommand`` for step k, ``PublishStatus``, ``CallPeer``
(a peer's switch service, fire and forget), ``Log`` and, for a switch request, a final ``Reply``. The machine
owns the controller (anything with ``step``/``track``): it steps it for the steps it answers and tracks the
applied command of every other step, so a take-over is bumpless.

Protocol (docs/ARCHITECTURE.md, README "Node and live hand-over"):
1. The request reaches the active node A (a standby that is called forwards it to A).
2. A picks the switch step S = max(at_step, last_step + 1), answers the steps < S, releases right after S-1
   (status {active: false, last_step: S-1}) and asks the target B to arm.
3. B, armed, becomes active when A's status confirms A is inactive, or A is dead, and answers the first
   pending step after A's last one. If A's confirmation overtakes the arming request, B sees no active peer
   and activates at once. So no step gets two commands, and in lockstep none gets none.
A peer is dead only when it is absent from the graph AND silent for PEER_DEAD_AFTER_S: the graph view lags
under load (a live active node once looked gone and two nodes answered the same steps); every node publishes
its status once a second, so silence is the stronger evidence.
A step re-published by the plant (a lost sample) is answered from the cached command: never step twice.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable

from afr_hil_common.lockstep import PEER_DEAD_AFTER_S

BUFFER_STEPS = 200   # a standby keeps at most this many unmatched sensor/command samples


@dataclass(frozen=True)
class PeerStatus:
    """What a peer's /controller/status says (duck-typed: a ControllerStatus message has the same fields)."""

    node_name: str
    controller: str
    active: bool
    last_step: int


@dataclass(frozen=True)
class Activate:
    """Make the lifecycle active (enables the injector publisher); the machine already counts itself active."""


@dataclass(frozen=True)
class Deactivate:
    """Make the lifecycle inactive; the machine already counts itself inactive."""


@dataclass(frozen=True)
class PublishCommand:
    step: int
    fuel_kg_s: float


@dataclass(frozen=True)
class PublishStatus:
    active: bool
    last_step: int
    last_command_kg_s: float


@dataclass(frozen=True)
class CallPeer:
    """Call ``node``'s switch service with (target, at_step)."""

    node: str
    target: str
    at_step: int


@dataclass(frozen=True)
class Log:
    level: str   # "info" | "error"
    text: str


@dataclass(frozen=True)
class Reply:
    """The answer to a switch request (always the last action of ``on_switch``)."""

    success: bool
    message: str
    switched_at_step: int = 0


class HandoverMachine:
    def __init__(self, fqn: str, kind: str, controller: Any, clock: Callable[[], float],
                 watchdog_fuel: Callable[[Any], float] | None = None):
        """``watchdog_fuel(sensors) -> kg/s``: the fuel the plant's watchdog applies to a step nobody answered
        (the bench's documented fallback: stoichiometric fuel from the air-flow meter); None = not tracked."""
        self.fqn, self.kind, self.ctrl, self.clock = fqn, kind, controller, clock
        self.watchdog_fuel = watchdog_fuel
        self.active = False
        self.shut_down = False
        self.last_step = -1                # last step answered or tracked
        self.last_command_kg_s = 0.0
        self.answered: tuple[int, float] | None = None   # (step, fuel) this node last published
        self.sensors_buf: dict[int, tuple[Any, float]] = {}
        self.cmd_buf: dict[int, float] = {}
        self.release_after: int | None = None
        self.handover_target: str | None = None
        self.armed_from: str | None = None  # standby: activate once this node confirms it is inactive
        self.peers: dict[str, Any] = {}
        self.peer_seen: dict[str, float] = {}   # last time a peer was in the graph or sent a status [s]
        self.graph: frozenset[str] = frozenset()
        self.others_last_step = -1          # last step answered by another node
        self.answer_from = 0                # active: the first step this node answers (older ones were another's)
        self.double_publish_seen = 0

    # ---------------------------------------------------------------------------------------------- queries
    def status(self) -> PublishStatus:
        return PublishStatus(self.active, max(self.last_step, 0), self.last_command_kg_s)

    def alive(self, fqn: str) -> bool:
        if fqn in self.graph:
            return True
        return self.clock() - self.peer_seen.get(fqn, -1e18) < PEER_DEAD_AFTER_S

    def live_active_peers(self) -> list[str]:
        return [n for n, st in self.peers.items() if n != self.fqn and st.active and self.alive(n)]

    def resolve(self, target: str) -> str | None:
        """A node name (with or without the leading '/') or a controller kind run by exactly one live node."""
        t = target.strip()
        if not t:
            return None
        cands = {self.fqn: self.kind, **{n: st.controller for n, st in self.peers.items()}}
        for name in cands:
            if t == name or "/" + t.lstrip("/") == name:
                return name
        by_kind = [n for n, k in cands.items() if k == t and (n == self.fqn or self.alive(n))]
        return by_kind[0] if len(by_kind) == 1 else None

    # ----------------------------------------------------------------------------------------------- events
    def on_graph(self, names: Iterable[str]) -> list:
        self.graph = frozenset(names)
        now = self.clock()
        for n in self.graph:
            self.peer_seen[n] = now
        return []

    def on_sensors(self, k: int, sensors: Any, dt_s: float) -> list:
        if self.shut_down:
            return []
        if not self.active:
            self.sensors_buf[k] = (sensors, dt_s)
            self._track_pending()
            return self._maybe_take_over()
        if self.answered is not None and self.answered[0] == k:
            return [PublishCommand(k, self.answered[1])]   # a re-published step: same answer, no second step
        if k < self.answer_from:
            # a step the previous node answered, still queued here (a standby lagging behind the plant when it
            # took over): never answer it (a double command seen in a demo); track it with that node's command
            # while this node has not stepped yet (afterwards a track would reach the controller out of order)
            if self.answered is None or self.answered[0] < self.answer_from:
                self.sensors_buf[k] = (sensors, dt_s)
                self._track_pending()
            return []
        self._track_pending(before_step=k)
        self._track_watchdog(before_step=k, current=(sensors, dt_s))
        self.sensors_buf = {j: v for j, v in self.sensors_buf.items() if j > k}
        out = [self._answer(k, sensors, dt_s)]
        if self.release_after is not None and k >= self.release_after:
            out += self._release()
        return out

    def on_command(self, k: int, fuel_kg_s: float, source: str) -> list:
        if source == self.fqn or self.shut_down:
            return []
        self.others_last_step = max(self.others_last_step, k)
        if self.active and k < self.answer_from:   # the previous node's late command for its own step
            if self.answered is None or self.answered[0] < self.answer_from:
                self.cmd_buf[k] = fuel_kg_s
                self._track_pending(before_step=self.answer_from)
            return []
        if self.active:
            self.double_publish_seen += 1
            return [Log("error", f"another controller ({source}) answered step {k} while active")]
        self.cmd_buf[k] = fuel_kg_s
        self._track_pending()
        return []

    def on_status(self, st: Any) -> list:
        if st.node_name == self.fqn:
            return []
        self.peers[st.node_name] = st
        self.peer_seen[st.node_name] = self.clock()
        if not st.active:
            # a released node's last step was answered by it, even if its command (another topic) has not arrived
            # yet: never answer it again (the release status may overtake both the command and the arming)
            self.others_last_step = max(self.others_last_step, int(st.last_step))
        if not self.active and self.armed_from == st.node_name and not st.active:
            return self._maybe_take_over()
        return []

    def on_tick(self) -> list:
        if self.shut_down:
            return []
        out: list = [self.status()]
        if not self.active and self.armed_from is not None and not self.alive(self.armed_from):
            out += self._maybe_take_over()
        return out

    def on_lifecycle_activate(self) -> tuple[bool, list]:
        """An activation requested from outside (autostart, ``ros2 lifecycle set``): refused while another live
        node reports itself active. A take-over the machine started itself is already active: accepted."""
        if self.active:
            return True, []
        if self.shut_down:
            return False, [Log("error", "refusing to activate: shutting down")]
        others = self.live_active_peers()
        if others:
            return False, [Log("error", f"refusing to activate: {others[0]} is active")]
        return True, self._become_active(take_over=False)[1:]   # the lifecycle is activating: no Activate action

    def on_lifecycle_deactivate(self) -> list:
        if not self.active:
            return []
        self.active = False
        self.release_after = self.handover_target = None
        return [self.status(), Log("info", f"inactive after step {self.last_step}")]

    def activation_failed(self) -> list:
        """The lifecycle refused an ``Activate`` this machine asked for: count as inactive again."""
        self.active = False
        return [self.status(), Log("error", "lifecycle activation failed")]

    def on_shutdown(self) -> list:
        """A signal or the end of the process (also during start-up): publish nothing more than this status."""
        self.shut_down = True
        self.active = False
        self.armed_from = self.release_after = self.handover_target = None
        return [self.status()]

    def on_switch(self, target: str, at_step: int) -> list:
        name = self.resolve(target)
        if name is None:
            return [Reply(False, f"unknown or ambiguous target {target!r}")]
        if self.shut_down:
            return [Reply(False, "shutting down")]
        if name == self.fqn:
            return self._switch_to_me(at_step)
        if not self.active:
            active = self.live_active_peers()
            via = active[0] if active else name
            return [CallPeer(via, name, max(at_step, 0)), Reply(True, f"forwarded to {via}")]
        if self.handover_target == name:
            return [Reply(True, "hand-over already in progress", self.release_after + 1)]
        if name not in self.peers or not self.alive(name):
            return [Reply(False, f"target {name} is not a live controller node")]
        s = max(int(at_step), self.last_step + 1)
        self.handover_target, self.release_after = name, s - 1
        out: list = [CallPeer(name, name, s)]
        if self.last_step >= self.release_after:
            out += self._release()
        return out + [Reply(True, f"switching to {name} at step {s}", s)]

    # --------------------------------------------------------------------------------------------- internals
    def _switch_to_me(self, at_step: int) -> list:
        if self.active:
            return [Reply(True, "already active", self.last_step + 1)]
        # the switch step S is the contract: the releasing node answers every step < S (its request carries S),
        # so never answer one of those, even when its release status and last command have not arrived yet and
        # a lagging graph view makes it look gone (a double command seen under CPU starvation)
        self.others_last_step = max(self.others_last_step, int(at_step) - 1)
        active = self.live_active_peers()
        if active:
            self.armed_from = active[0]
            return [CallPeer(active[0], self.fqn, max(at_step, 0)),
                    Reply(True, f"armed; hand-over requested from {active[0]}")]
        # Nobody drives the injector: the previous node released just before this request arrived (its
        # confirmation overtook the arming), or it died and the plant's watchdog drives. Activate now and answer
        # the newest step if nobody answered it (the plant waits on it); older buffered steps are not answered.
        out = self._become_active()
        newest = max(self.sensors_buf, default=None)
        if newest is not None and newest > self.others_last_step and newest not in self.cmd_buf:
            out += self._answer_buffered(newest)
        self.sensors_buf.clear()
        return out + [Reply(True, "no active controller: active from the next step", self.last_step + 1)]

    def _maybe_take_over(self) -> list:
        """Standby, armed: become active once the previous active node confirmed (or died); answer its pending
        step at once (its sensors may have arrived before the confirmation)."""
        if self.active or self.armed_from is None:
            return []
        st = self.peers.get(self.armed_from)
        confirmed = (st is not None and not st.active) or not self.alive(self.armed_from)
        if not confirmed or self.live_active_peers():
            return []
        pending = [j for j in self.sensors_buf if j not in self.cmd_buf and j > self.others_last_step]
        out = self._become_active()
        if pending:
            out += self._answer_buffered(max(pending))
        return out

    def _become_active(self, take_over: bool = True) -> list:
        """``take_over``: from another node (hand-over): its steps up to ``others_last_step`` are not answered."""
        self.active = True
        self.armed_from = None
        self.answer_from = self.others_last_step + 1 if take_over else 0
        return [Activate(), self.status(), Log("info", f"active from step {max(self.last_step + 1, self.answer_from)}")]

    def _release(self) -> list:
        """Active -> inactive after the last step this node answers (hand-over step 2)."""
        target = self.handover_target
        self.active = False
        self.release_after = self.handover_target = None
        return [Log("info", f"releasing to {target} after step {self.last_step}"), Deactivate(), self.status(),
                Log("info", f"inactive after step {self.last_step}")]

    def _answer(self, k: int, sensors: Any, dt_s: float) -> PublishCommand:
        fuel = float(self.ctrl.step(sensors, dt_s))
        self.last_step, self.last_command_kg_s, self.answered = k, fuel, (k, fuel)
        return PublishCommand(k, fuel)

    def _answer_buffered(self, k: int) -> list:
        self._track_pending(before_step=k)
        self._track_watchdog(before_step=k, current=self.sensors_buf[k])
        s, dt = self.sensors_buf.pop(k)
        return [self._answer(k, s, dt)]

    def _track_watchdog(self, before_step: int, current: tuple[Any, float] | None = None) -> None:
        """Before this node drives step ``before_step``: if the newest earlier step it holds sensors of got no
        command from anybody (a restarted node, or the active node died: the plant's watchdog fuelled it), track
        that step with the watchdog's fuel, so the first command continues from the fuel the engine has (a
        restarted PID at idle came back +43 %: docs/CHAOS.md). Steps up to ``others_last_step`` are another
        node's, whose command may still be on its way: never these. The step right after the last applied command
        this node knows is tracked with that command (the plant holds it there; a silent owner's up to its
        ``watchdog_steps`` - 1 steps, a plant parameter the ECU side does not know: one is assumed). A fresh node
        that holds no earlier step (it came up while the plant waited on this one) tracks this step's own sensors
        (``current``)."""
        if self.watchdog_fuel is None:
            return
        gaps = [j for j in self.sensors_buf
                if max(self.last_step, self.others_last_step) < j < before_step and j not in self.cmd_buf]
        if gaps:
            j = max(gaps)
            s, dt = self.sensors_buf.pop(j)
        elif current is not None and self.last_step < 0 and self.others_last_step < before_step - 1:
            j, (s, dt) = before_step - 1, current
        else:
            return
        if self.last_step >= 0 and j == self.last_step + 1:
            # the plant holds the last command for the first step without one (a late successor after a release,
            # a silent owner: afr_hil_common.injector_arbiter ``holds``); the fallback fuel only comes after it
            fuel = self.last_command_kg_s
        else:
            fuel = float(self.watchdog_fuel(s))
        if not math.isfinite(fuel):   # no air-flow reading: nothing to continue from
            return
        self.ctrl.track(s, fuel, dt)
        self.last_step, self.last_command_kg_s = j, fuel

    def _track_pending(self, before_step: int | None = None) -> None:
        """Track every buffered (sensors j, applied command j) pair in step order (j < before_step)."""
        for j in sorted(self.sensors_buf):
            if before_step is not None and j >= before_step:
                break
            if j in self.cmd_buf:
                s, dt = self.sensors_buf.pop(j)
                applied = self.cmd_buf.pop(j)
                self.ctrl.track(s, applied, dt)
                self.last_step = max(self.last_step, j)
                self.last_command_kg_s = applied
        newest = max(self.sensors_buf, default=-1)
        for buf in (self.sensors_buf, self.cmd_buf):
            for j in [j for j in buf if j < newest - BUFFER_STEPS]:
                del buf[j]
