"""Pulse-test metrics (issue 13): per-edge peak |mu| and max |mu| 1-5 s after the edge, hand-computed cases."""
import numpy as np
import pytest

from afr_bench import metrics as M


def _record(mu_of_t, t_end=30.0, target=14.7):
    t = np.round(np.arange(0.0, t_end + 1e-9, 0.01), 2)
    return t, target * (1.0 + mu_of_t(t)), target


def test_peak_and_settled_windows_per_edge():
    # edge at 10 s: 8 % at 10.5 s (peak), 0.5 % at 11.0 s (first sample of the settled window), then 0;
    # edge at 20 s: -3 % at 20.2 s, -1.5 % at 24.99 s (inside 21-25 s), 2 % at 25.5 s (after the window)
    def mu(t):
        m = np.zeros_like(t)
        m[np.isclose(t, 10.5)] = 0.08
        m[np.isclose(t, 11.0)] = 0.005
        m[np.isclose(t, 20.2)] = -0.03
        m[np.isclose(t, 24.99)] = -0.015
        m[np.isclose(t, 25.5)] = 0.02
        return m
    t, afr, target = _record(mu)
    e1, e2 = M.pulse_edge_metrics(t, afr, target, (10.0, 20.0))
    assert (e1.peak_mu_pct, e1.settled_mu_pct) == pytest.approx((8.0, 0.5))
    assert (e2.peak_mu_pct, e2.settled_mu_pct) == pytest.approx((3.0, 1.5))


def test_invalid_samples_are_left_out_and_an_edge_without_data_is_an_error():
    t, afr, target = _record(lambda t: np.where(np.isclose(t, 12.0), 0.5, 0.0))
    valid = ~np.isclose(t, 12.0)          # e.g. a fuel-cut step
    (e,) = M.pulse_edge_metrics(t, afr, target, (10.0,), valid=valid)
    assert e.peak_mu_pct == pytest.approx(0.0) and e.settled_mu_pct == pytest.approx(0.0)
    with pytest.raises(ValueError, match="edge at 29.5"):
        M.pulse_edge_metrics(t, afr, target, (29.5,))   # its 1-5 s window lies beyond the record (ends 30 s)
