"""Abnormal-state episodes from the plant flags (engine_plant_node.core.abnormal): begin/end times, the misfire
sustain rule, totals and the fail_on trigger, with hand-computed timings at 100 Hz."""
import pytest

from engine_plant_node.core import layout as L
from engine_plant_node.core.abnormal import AbnormalStates, describe


def _feed(mon, flag_steps, n=100, dt=0.01):
    events = []
    for k in range(n):
        f = 0
        for flag, (a, b) in flag_steps:
            if a <= k < b:
                f |= flag
        events += mon.update(f, round(k * dt, 10))
    return events


def test_a_stall_episode_has_its_begin_end_and_duration():
    mon = AbnormalStates(0.01)
    ev = _feed(mon, [(L.FLAG_STALL, (20, 50))])
    assert [(e.state, e.begins, e.time_s) for e in ev] == [("stall", True, 0.2), ("stall", False, 0.5)]
    assert ev[1].duration_s == pytest.approx(0.3)
    assert mon.totals(1.0)["stall"] == (1, pytest.approx(0.3))
    assert "engine stalled: begins at t = 0.20 s" == describe(ev[0])


def test_misfire_counts_only_when_sustained_and_dates_from_its_first_step():
    mon = AbnormalStates(0.01, misfire_sustain_steps=10)
    ev = _feed(mon, [(L.FLAG_MISFIRE, (10, 19)),       # 9 steps: a transient, no episode
                     (L.FLAG_MISFIRE, (40, 60))])      # 20 steps: one episode from 0.40 s
    assert [(e.begins, e.time_s) for e in ev] == [(True, 0.4), (False, 0.6)]
    assert mon.totals(1.0)["misfire"] == (1, pytest.approx(0.2))


def test_an_open_episode_counts_up_to_now_and_fail_on_names_the_first_trigger():
    mon = AbnormalStates(0.01, fail_on=("stall",))
    _feed(mon, [(L.FLAG_FUEL_CUT, (5, 8)), (L.FLAG_STALL, (30, 100))])
    assert mon.failed is not None and mon.failed.state == "stall" and mon.failed.time_s == pytest.approx(0.3)
    assert mon.active() == ("stall",)
    assert mon.totals(0.99)["stall"] == (1, pytest.approx(0.69))
    assert mon.summary(0.99) == "stall 1x 0.69 s, fuel_cut 1x 0.03 s"


def test_invalid_settings_are_rejected_with_their_name():
    with pytest.raises(ValueError, match="fail_on"):
        AbnormalStates(0.01, fail_on=("stal",))
    with pytest.raises(ValueError, match="misfire_sustain_steps"):
        AbnormalStates(0.01, misfire_sustain_steps=0)
