"""Real-time loop statistics: compute time per step, lateness against the schedule, missed deadlines."""
from __future__ import annotations

import numpy as np


class LoopStats:
    """Record one sample per control period (times from a monotonic clock, seconds)."""

    def __init__(self, period_s: float, capacity: int = 1_000_000):
        if not period_s > 0.0:
            raise ValueError(f"period_s: must be > 0, got {period_s}")
        self.period_s = period_s
        self._compute = np.zeros(capacity)
        self._late = np.zeros(capacity)
        self.n = 0
        self.missed = 0

    def record(self, scheduled_s: float, start_s: float, end_s: float) -> None:
        """A step scheduled at ``scheduled_s`` started at ``start_s`` and finished at ``end_s``.

        Missed deadline: the step finished after the next period began (scheduled + period).
        """
        if end_s > scheduled_s + self.period_s:
            self.missed += 1
        i = self.n % len(self._compute)
        self._compute[i] = end_s - start_s
        self._late[i] = start_s - scheduled_s
        self.n += 1

    def summary(self) -> dict:
        m = min(self.n, len(self._compute))
        if m == 0:
            return {"steps": 0, "missed_deadlines": 0, "compute_p50_ms": 0.0, "compute_p99_ms": 0.0,
                    "compute_max_ms": 0.0, "lateness_p50_ms": 0.0, "lateness_p99_ms": 0.0, "lateness_max_ms": 0.0}
        c, late = self._compute[:m] * 1e3, self._late[:m] * 1e3
        return {"steps": self.n, "missed_deadlines": self.missed,
                "compute_p50_ms": float(np.percentile(c, 50)), "compute_p99_ms": float(np.percentile(c, 99)),
                "compute_max_ms": float(c.max()), "lateness_p50_ms": float(np.percentile(late, 50)),
                "lateness_p99_ms": float(np.percentile(late, 99)), "lateness_max_ms": float(late.max())}
