"""The real-time input clocking protocol (drive_cycle_node/core/realtime_clock.py), without DDS.

Success: each new plant step is answered once with its own step number; the profile time of an answer is the
number of plant periods covered (replayed holes and wall-clock ticks included); restarts, the wait for a plant
and the fall-back to the wall clock happen exactly at the stated thresholds.
"""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drive_cycle_node.core.realtime_clock import (MAX_UNSEEN_STEPS, RESTART_BACK_STEPS, FreeRun, RealtimeClock,
                                                  Replay)

DT = 0.01


def clock(wait_s=10.0, silence_s=0.5):
    return RealtimeClock(DT, wait_s, silence_s, now_s=0.0)


def test_nothing_is_answered_before_the_first_state_and_each_new_step_once():
    c = clock()
    assert c.on_tick() is None                      # not free-running: the timer has nothing to say
    assert c.on_check(5.0, plant_exists=True) is None
    got = [c.on_state(k, 5.0 + 0.01 * i) for i, k in enumerate([0, 1, 1, 2, 3])]
    assert [a.step if a else None for a in got] == [0, 1, None, 2, 3]   # the re-sent 1 is not answered
    assert [a.time_s for a in got if a] == pytest.approx([0.0, DT, 2 * DT, 3 * DT])


def test_step_0_after_a_later_step_is_a_restarted_plant_and_the_scenario_goes_on():
    c = clock()
    for k in range(5):
        c.on_state(k, 1.0)
    a = c.on_state(0, 2.0)
    assert a.step == 0 and a.restarted_after == 4 and a.replay is None
    assert a.time_s == pytest.approx(5 * DT)                   # not rewound
    b = c.on_state(1, 2.01)
    assert b.step == 1 and b.restarted_after is None and b.time_s == pytest.approx(6 * DT)


def test_a_hole_is_replayed_through_the_profile_before_the_answer():
    c = clock()
    for k in (0, 1, 2):
        c.on_state(k, 1.0)
    a = c.on_state(6, 1.05)
    assert a.replay == Replay(first_step=3, first_k=3, count=3)
    assert a.step == 6 and a.time_s == pytest.approx(6 * DT)
    assert c.k_rt == 7


def test_older_and_repeated_states_are_not_answered_and_a_long_jump_back_is_a_restart():
    c = clock()
    for k in range(0, 301):
        c.on_state(k, 1.0)
    assert c.on_state(300, 1.0) is None                        # re-sent
    assert c.on_state(300 - RESTART_BACK_STEPS, 1.0) is None   # late, within the restart threshold
    a = c.on_state(300 - RESTART_BACK_STEPS - 1, 1.0)          # further back: another plant
    assert a.restarted_after == 300 and a.step == 199 and a.replay is None
    assert a.time_s == pytest.approx(301 * DT)


def test_it_waits_while_a_plant_exists_and_runs_on_its_clock_after_plant_wait_s_without_one():
    c = clock(wait_s=10.0)
    assert c.on_check(100.0, plant_exists=True) is None        # a plant that has not stepped: wait for ever
    assert c.on_check(109.9, plant_exists=False) is None       # 9.9 s without one
    fr = c.on_check(110.0, plant_exists=False)
    assert isinstance(fr, FreeRun) and not fr.expected and "10 s" in fr.why
    assert c.on_check(110.05, plant_exists=False) is None      # already free-running
    ticks = [c.on_tick() for _ in range(3)]
    assert [t.step for t in ticks] == [0, 1, 2]                # no plant step yet: the clock's own count
    assert [t.time_s for t in ticks] == pytest.approx([0.0, DT, 2 * DT])


def test_plant_wait_zero_is_the_requested_no_plant_use():
    fr = clock(wait_s=0.0).on_check(0.0, plant_exists=False)
    assert fr is not None and fr.expected


def test_silence_hands_over_to_the_clock_whose_ticks_count_as_plant_steps():
    c = clock(silence_s=0.5)
    for k in range(10):
        c.on_state(k, 1.0 + k * DT)
    t_last = 1.0 + 9 * DT
    assert c.on_check(t_last + 0.5, plant_exists=True) is None
    fr = c.on_check(t_last + 0.51, plant_exists=True)
    assert fr is not None and "after step 9" in fr.why
    ticks = [c.on_tick() for _ in range(4)]
    assert [t.step for t in ticks] == [9] * 4                  # stamped with the newest state's step
    assert [t.time_s for t in ticks] == pytest.approx([10 * DT, 11 * DT, 12 * DT, 13 * DT])
    a = c.on_state(14, 2.0)                                    # 4 ticks stood for steps 10..13
    assert not c.free_running and c.on_tick() is None
    assert a.replay is None and a.time_s == pytest.approx(14 * DT)
    b = c.on_state(17, 2.01)
    assert b.replay == Replay(15, 15, 2) and b.time_s == pytest.approx(17 * DT)


def test_a_jump_of_max_unseen_is_replayed_and_one_more_is_not():
    c = clock()
    c.on_state(0, 1.0)
    a = c.on_state(MAX_UNSEEN_STEPS + 1, 1.01)                 # exactly MAX_UNSEEN_STEPS unseen
    assert a.replay == Replay(1, 1, MAX_UNSEEN_STEPS) and a.dropped_unseen == 0
    c = clock()
    c.on_state(0, 1.0)
    a = c.on_state(MAX_UNSEEN_STEPS + 2, 1.01)
    assert a.replay is None and a.dropped_unseen == MAX_UNSEEN_STEPS + 1
    assert a.time_s == pytest.approx(DT) and a.previous == 0      # the log names the step it jumped from
    assert c.on_state(MAX_UNSEEN_STEPS + 3, 1.02).previous == MAX_UNSEEN_STEPS + 2


def test_replay_periods_give_each_step_its_profile_time():
    assert Replay(first_step=3, first_k=7, count=3).periods(DT) == [(3, 7 * DT), (4, 8 * DT), (5, 9 * DT)]
    assert Replay(5, 5, 0).periods(DT) == []


def test_any_state_ends_free_running_even_one_answered_already():
    c = clock(silence_s=0.5)
    for k in range(5):
        c.on_state(k, 1.0)
    assert c.on_check(2.0, plant_exists=True) is not None and c.free_running
    assert not c.waiting_for_plant
    assert c.on_state(3, 2.01) is None                          # late: not answered ...
    assert not c.free_running and c.on_tick() is None           # ... but the plant clocks the node again


def test_a_restart_while_the_clock_ran_is_answered_afresh_on_the_scenario_s_time():
    c = clock(silence_s=0.5)
    for k in range(10):
        c.on_state(k, 1.0)
    c.on_check(2.0, plant_exists=False)
    for _ in range(3):
        c.on_tick()
    a = c.on_state(0, 3.0)                                      # a new plant
    assert a.restarted_after == 9 and a.step == 0 and a.replay is None
    assert a.time_s == pytest.approx(13 * DT)                   # 10 plant steps + 3 ticks ran the profile


def test_waiting_for_plant_only_before_the_first_state():
    c = clock(wait_s=0.0)
    assert c.waiting_for_plant
    c.on_check(0.0, plant_exists=False)                          # free-running: no longer waiting
    assert not c.waiting_for_plant
    c2 = clock()
    c2.on_state(0, 0.0)
    assert not c2.waiting_for_plant


@pytest.mark.parametrize("key,args", [("plant_wait_s", (DT, math.nan, 0.5)), ("plant_silence_s", (DT, 1.0, -1.0)),
                                      ("dt_s", (0.0, 1.0, 0.5)), ("plant_wait_s", (DT, math.inf, 0.5))])
def test_bad_parameters_raise_naming_the_key(key, args):
    with pytest.raises(ValueError, match=key):
        RealtimeClock(*args, now_s=0.0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.booleans(), st.integers(0, RESTART_BACK_STEPS)), max_size=80))
def test_any_arrival_order_answers_each_step_once_on_the_plant_s_time(events):
    """A plant at steps 0, 1, 2, ... whose states arrive with holes (advance 0-3), repeats and late old ones
    (lag up to RESTART_BACK_STEPS): the answered steps strictly increase, and after each answer the profile has
    run exactly step + 1 periods (one per plant step)."""
    c = clock()
    k, answered = 0, []
    a = c.on_state(0, 0.0)
    answered.append(a.step)
    for adv, late, lag in events:
        k += adv
        sent = max(k - lag, 1) if late and k >= 1 else k   # a late state: never 0 (that is a restart)
        a = c.on_state(sent, 0.0)
        prev = answered[-1]
        assert (a is not None) == (sent > prev), (sent, prev)   # new steps always, old ones never
        if a is not None:
            assert a.step == sent and a.restarted_after is None
            if sent > prev + 1:
                assert a.replay == Replay(prev + 1, prev + 1, sent - prev - 1)
            else:
                assert a.replay is None
            answered.append(a.step)
            assert c.k_rt == a.step + 1 and a.time_s == pytest.approx(a.step * DT)
