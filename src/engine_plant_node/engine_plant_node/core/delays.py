"""Explicit transport-delay buffers (Eqs 3.47-3.49): ring buffers sampled every physics step."""
import math

from numba import njit


def buffer_length(max_delay_deg: float, min_speed_rpm: float, dt_s: float) -> int:
    """Samples needed to hold the longest delay at the slowest delay speed, plus interpolation margin."""
    return int(math.ceil(max_delay_deg / (6.0 * min_speed_rpm) / dt_s)) + 3


@njit(cache=True)
def delay_steps(delay_deg, speed_rpm, min_speed_rpm, dt_s):
    """Crank-angle delay as a number of physics steps, Eq 3.48: dt = dphi / (6 N)."""
    return delay_deg / (6.0 * max(speed_rpm, min_speed_rpm)) / dt_s


@njit(cache=True)
def read_delayed(buf, ch, head, steps):
    """Value of channel ``ch`` ``steps`` physics steps ago (linear interpolation); buf[ch, head] is 'now'."""
    n = buf.shape[1]
    s = min(max(steps, 0.0), n - 2.0)
    i = int(s)
    f = s - i
    i0 = head - i
    if i0 < 0:
        i0 += n
    i1 = i0 - 1
    if i1 < 0:
        i1 += n
    return (1.0 - f) * buf[ch, i0] + f * buf[ch, i1]
