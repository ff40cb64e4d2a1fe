"""Real-time clocking of the input node by the plant's steps (ROS-free state machine; the node feeds it events).

In real time the plant ticks on its own 100 Hz clock and applies the newest command it has. Two free-running
clocks would answer some plant steps twice and others never (the 60-min soak: 12 % missing, 13 % repeated),
and the profile would run ahead of the plant by the time the plant took to start. So:

- each new plant state step k is answered once, with step = k; a repeated or older state is not answered;
- the profile advances one control period per plant step: steps that never arrived are replayed through the
  profile first (``Answer.replay``); a jump of more than ``MAX_UNSEEN_STEPS`` is not replayed at all;
- step 0 after a later step, or a jump back of more than ``RESTART_BACK_STEPS``, is a restarted plant,
  answered afresh (the scenario goes on);
- before the first state nothing is answered while a plant (a state publisher) exists; with none for
  ``plant_wait_s`` the node's wall clock takes over (the no-plant use), as it does when the states stop for
  ``plant_silence_s`` after the last one (the plant ended or died: a run whose ``end:`` is the input node must
  still end); clock ticks answer with the newest state's step and count as plant steps when states return.

Times are the caller's monotonic clock [s]; profile time of an answer is ``k_rt * dt_s`` [s] where ``k_rt``
counts the profile's periods.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

RESTART_BACK_STEPS = 100  # a state this many steps before the last answered one = a restarted plant
MAX_UNSEEN_STEPS = 60000  # a forward jump beyond this (10 min at 100 Hz) is not replayed step by step


@dataclass(frozen=True)
class Replay:
    """Profile periods to run (and not publish) before an answer: plant steps that never arrived."""
    first_step: int   # plant step of the first replayed period
    first_k: int      # profile period index of the first replayed period (time = k * dt_s)
    count: int

    def periods(self, dt_s: float) -> list[tuple[int, float]]:
        """(plant step, profile time [s]) of each replayed period, in order."""
        return [(self.first_step + i, (self.first_k + i) * dt_s) for i in range(self.count)]


@dataclass(frozen=True)
class Answer:
    """Publish the profile's command for ``step`` at profile time ``time_s`` [s] (after ``replay``, if any)."""
    step: int
    time_s: float
    replay: Optional[Replay] = None
    restarted_after: Optional[int] = None   # the last answered step before a restarted plant's state
    dropped_unseen: int = 0                 # a jump too long to replay: steps skipped over without the profile
    previous: Optional[int] = None          # the step answered before this one (None: the first answer)


@dataclass(frozen=True)
class FreeRun:
    """The wall clock takes over from now on: start the timer (and answer its first tick now)."""
    why: str
    expected: bool   # no plant and ``plant_wait_s`` = 0: the no-plant use was asked for (log as info)


class RealtimeClock:
    """Which plant state or wall-clock tick is answered, with which step and profile time."""

    def __init__(self, dt_s: float, plant_wait_s: float, plant_silence_s: float, now_s: float) -> None:
        for name, v in (("dt_s", dt_s), ("plant_wait_s", plant_wait_s), ("plant_silence_s", plant_silence_s),
                        ("now_s", now_s)):
            if not math.isfinite(v) or v < 0.0 or (name == "dt_s" and v == 0.0):
                raise ValueError(f"{name}: must be finite and {'> 0' if name == 'dt_s' else '>= 0'}, got {v}")
        self.dt_s, self.plant_wait_s, self.plant_silence_s = dt_s, plant_wait_s, plant_silence_s
        self.k_rt = 0                     # profile periods run so far
        self.last_step: Optional[int] = None   # newest answered plant step
        self.newest_step: Optional[int] = None  # newest state received (answered or not)
        self.free_running = False
        self.ticks_since_state = 0        # wall-clock answers since the newest state
        self._wait_from_s = now_s
        self._state_t: Optional[float] = None

    def on_state(self, k: int, now_s: float) -> Optional[Answer]:
        """A plant state with step ``k`` arrived at ``now_s``: the answer to publish, or None (answered already).
        Any state ends free running (``free_running`` turns False: stop the wall clock)."""
        self._state_t, self.newest_step = now_s, k
        ticks, self.ticks_since_state = self.ticks_since_state, 0
        self.free_running = False
        previous = last = self.last_step
        restarted_after = None
        if last is not None and (k < last - RESTART_BACK_STEPS or (k == 0 and last > 0)):
            restarted_after, last = last, None
        if last is not None and k <= last:
            return None                   # a re-sent or late state
        unseen = 0 if last is None else k - last - 1 - ticks   # the clock's ticks stood for plant steps
        replay, dropped = None, 0
        if unseen > MAX_UNSEEN_STEPS:
            dropped = unseen
        elif unseen > 0:
            replay = Replay(last + 1, self.k_rt, unseen)
            self.k_rt += unseen
        self.last_step = k
        ans = Answer(k, self.k_rt * self.dt_s, replay, restarted_after, dropped, previous)
        self.k_rt += 1
        return ans

    @property
    def waiting_for_plant(self) -> bool:
        """No state yet and not free-running: ``on_check`` then needs to know whether a plant exists."""
        return self._state_t is None and not self.free_running

    def on_check(self, now_s: float, plant_exists: bool) -> Optional[FreeRun]:
        """Periodic check (every ~50 ms): whether the wall clock must take over; ``plant_exists``: a state
        publisher is matched (only read while ``waiting_for_plant``)."""
        if self.free_running:
            return None
        if self._state_t is None:
            if plant_exists:
                self._wait_from_s = now_s   # a plant exists and has not stepped yet: wait for it
                return None
            if now_s - self._wait_from_s < self.plant_wait_s:
                return None
            why, expected = f"no plant within {self.plant_wait_s:g} s", self.plant_wait_s == 0.0
        elif now_s - self._state_t > self.plant_silence_s:
            why = f"no plant state for {self.plant_silence_s:g} s after step {self.last_step} (it ended, or died)"
            expected = False
        else:
            return None
        self.free_running = True
        return FreeRun(why, expected)

    def on_tick(self) -> Optional[Answer]:
        """A wall-clock tick: the answer while free-running (newest state's step, or the clock's own count)."""
        if not self.free_running:
            return None
        step = self.newest_step if self.newest_step is not None else self.k_rt
        ans = Answer(step, self.k_rt * self.dt_s)
        self.k_rt += 1
        self.ticks_since_state += 1
        return ans
