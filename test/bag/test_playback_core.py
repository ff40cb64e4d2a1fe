"""ROS-free playback scheduling and lockstep command lookup.

Success means: with a virtual clock, every message is published exactly at W0 + (t - B0)/rate; the start
offset skips earlier messages; looping repeats the bag with the period preserved; /clock ticks carry the
scaled bag time; the lockstep table returns the recorded bytes of step k, and holds (re-stamps) outside.
"""
import pytest

from afr_bench.bag import typestore as T
from afr_bench.bag.playback import CommandTable, TimedPlayback
from afr_bench.bag.reader import BagMessage
from bagtest_util import T0_NS, write_small_bag


class VClock:
    def __init__(self):
        self.t = 100.0

    def now(self):
        return self.t

    def sleep(self, dt):
        assert dt >= 0
        self.t += dt


def msgs(times_s):
    return lambda: [BagMessage("/x", "t", T0_NS + int(round(s * 1e9)), 0, bytes([i])) for i, s in enumerate(times_s)]


@pytest.mark.parametrize("rate", [1.0, 2.0, 0.5])
def test_timing_scaled_by_rate(rate):
    clk = VClock()
    times = [0.0, 0.01, 0.02, 0.5, 1.25]
    seen = []
    TimedPlayback(msgs(times), rate=rate, now=clk.now, sleep=clk.sleep).run(lambda m: seen.append(clk.t))
    assert seen == pytest.approx([100.0 + s / rate for s in times], abs=1e-9)


def test_start_offset_skips_and_rebases():
    clk = VClock()
    seen = []
    TimedPlayback(msgs([0.0, 0.3, 0.6, 0.9]), start_offset_s=0.5, now=clk.now, sleep=clk.sleep).run(
        lambda m: seen.append((m.data, clk.t)))
    assert [d for d, _ in seen] == [bytes([2]), bytes([3])]
    assert [t for _, t in seen] == pytest.approx([100.1, 100.4], abs=1e-9)


def test_loop_repeats_with_period():
    clk = VClock()
    seen = []
    st = TimedPlayback(msgs([0.0, 0.01, 0.02]), loop=True, max_loops=3, now=clk.now, sleep=clk.sleep).run(
        lambda m: seen.append(clk.t))
    assert st.loops == 3 and len(seen) == 9
    assert seen == pytest.approx([100.0 + 0.01 * i for i in range(9)], abs=1e-9)


def test_clock_ticks_carry_scaled_bag_time():
    clk = VClock()
    ticks = []
    TimedPlayback(msgs([0.0, 1.0]), rate=2.0, clock_hz=10.0, now=clk.now, sleep=clk.sleep).run(
        lambda m: None, lambda bag_ns: ticks.append((clk.t, bag_ns)))
    # 0.5 s of wall time at 10 Hz: ticks at wall 100.0 .. 100.5 (inclusive) carry bag time T0 + 2*(w - 100).
    assert len(ticks) == 6
    for w, b in ticks:
        assert (b - T0_NS) / 1e9 == pytest.approx(2.0 * (w - 100.0), abs=1e-6)


def test_ok_false_stops():
    clk = VClock()
    n = []
    TimedPlayback(msgs([0.0, 0.1, 0.2]), now=clk.now, sleep=clk.sleep).run(lambda m: n.append(1),
                                                                          ok=lambda: len(n) < 2)
    assert len(n) == 2


def test_invalid_options():
    for kw in (dict(rate=0), dict(start_offset_s=-1), dict(clock_hz=-1)):
        with pytest.raises(ValueError):
            TimedPlayback(msgs([0.0]), **kw)


def test_command_table_exact_and_hold(tmp_path):
    bag = tmp_path / "cmd"
    written = write_small_bag(bag, steps=50, skip={("/plant/throttle_cmd", 20)})
    tab = CommandTable(bag)
    assert tab.first_step == 0 and tab.last_step == 49
    data, exact = tab.lookup("/plant/throttle_cmd", 7)
    assert exact and data == written["/plant/throttle_cmd"][7]
    data, exact = tab.lookup("/plant/load_cmd", 49)
    assert exact and data == written["/plant/load_cmd"][49]
    # Step 20 of the throttle is missing: held from step 19, re-stamped to 20, otherwise equal.
    data, exact = tab.lookup("/plant/throttle_cmd", 20)
    held = T.decode("afr_hil_msgs/msg/ThrottleCommand", data)
    src = T.decode("afr_hil_msgs/msg/ThrottleCommand", written["/plant/throttle_cmd"][19])
    assert not exact and held.step == 20 and held.throttle_deg == src.throttle_deg
    assert tab.lookup("/plant/throttle_cmd", 60, hold=False) == (None, False)
    assert T.step_of("afr_hil_msgs/msg/ThrottleCommand", tab.lookup("/plant/throttle_cmd", 60)[0]) == 60
