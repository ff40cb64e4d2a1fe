"""Abnormal engine states made loud (issue 15 item 6): stall, engine-protection / rev limit, sustained misfire,
fuel cut and the injector watchdog, as episodes with a begin and an end.

The plant's per-step flags (layout.FLAG_*) say *that* a state holds; this monitor turns them into episodes (begin
time, end time, count, total duration) that the node logs, publishes on /plant/diagnostics, counts in its
summary and can end a run on (``fail_on``). Misfire counts only when it lasts ``misfire_sustain_steps`` control
steps in a row (a single rich step at a tip-out is a transient, not an abnormal state). ROS-free and pure.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from . import layout as L

# state name -> the flag that holds while it lasts
STATE_FLAGS = {"stall": L.FLAG_STALL, "rev_limit": L.FLAG_REV_LIMIT, "misfire": L.FLAG_MISFIRE,
               "fuel_cut": L.FLAG_FUEL_CUT, "watchdog": L.FLAG_WATCHDOG}
STATES = tuple(STATE_FLAGS)


@dataclass(frozen=True)
class Event:
    state: str          # one of STATES
    begins: bool        # True = the state began at time_s, False = it ended
    time_s: float       # simulated time of the first step with (begins) / without (ends) the state [s]
    duration_s: float   # ends: how long the episode lasted [s]; begins: 0


@dataclass
class _Track:
    run: int = 0                 # consecutive steps with the flag
    active: bool = False
    since_s: float = 0.0
    episodes: int = 0
    total_s: float = 0.0


@dataclass
class AbnormalStates:
    """Episodes of the abnormal states from the per-step flags (call ``update`` once per control step)."""

    period_s: float
    misfire_sustain_steps: int = 10       # 0.1 s at 100 Hz
    fail_on: tuple[str, ...] = ()
    tracks: dict = field(default_factory=lambda: {s: _Track() for s in STATES})
    failed: Event | None = None          # the first begin of a state in ``fail_on``

    def __post_init__(self) -> None:
        if not self.period_s > 0.0:
            raise ValueError(f"period_s: must be > 0, got {self.period_s}")
        if int(self.misfire_sustain_steps) != self.misfire_sustain_steps or self.misfire_sustain_steps < 1:
            raise ValueError(f"misfire_sustain_steps: must be an integer >= 1, got {self.misfire_sustain_steps}")
        bad = [s for s in self.fail_on if s not in STATES]
        if bad:
            raise ValueError(f"fail_on: unknown state(s) {bad} (known: {', '.join(STATES)})")

    def _need(self, state: str) -> int:
        return self.misfire_sustain_steps if state == "misfire" else 1

    def update(self, flags: int, time_s: float) -> list[Event]:
        """The flags of the state at ``time_s``; returns the episodes that began or ended with it."""
        events = []
        for s, bit in STATE_FLAGS.items():
            tr = self.tracks[s]
            if flags & bit:
                tr.run += 1
                if not tr.active and tr.run >= self._need(s):
                    tr.active = True
                    tr.since_s = time_s - (tr.run - 1) * self.period_s   # the episode began with its first step
                    tr.episodes += 1
                    ev = Event(s, True, tr.since_s, 0.0)
                    events.append(ev)
                    if s in self.fail_on and self.failed is None:
                        self.failed = ev
            else:
                tr.run = 0
                if tr.active:
                    tr.active = False
                    d = time_s - tr.since_s
                    tr.total_s += d
                    events.append(Event(s, False, time_s, d))
        return events

    def active(self) -> tuple[str, ...]:
        return tuple(s for s in STATES if self.tracks[s].active)

    def totals(self, now_s: float) -> dict[str, tuple[int, float]]:
        """state -> (episodes, total duration [s] including a still-open episode up to ``now_s``)."""
        return {s: (t.episodes, t.total_s + (now_s - t.since_s if t.active else 0.0)) for s, t in self.tracks.items()}

    def summary(self, now_s: float) -> str:
        parts = [f"{s} {n}x {d:.2f} s" for s, (n, d) in self.totals(now_s).items() if n]
        return ", ".join(parts) if parts else "none"


def describe(ev: Event) -> str:
    what = {"stall": "engine stalled", "rev_limit": "engine-protection speed limit", "misfire": "sustained misfire",
            "fuel_cut": "fuel cut (zero fuel command)", "watchdog": "injector watchdog fuel"}[ev.state]
    if ev.begins:
        return f"{what}: begins at t = {ev.time_s:.2f} s"
    return f"{what}: ends at t = {ev.time_s:.2f} s after {ev.duration_s:.2f} s"
