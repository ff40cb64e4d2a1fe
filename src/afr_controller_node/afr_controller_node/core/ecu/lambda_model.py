"""The ECU's model of the lambda sensor: what it should read if the ECU's air and fuel models were right.

Smith-predictor idea in multiplicative form. Each step the ECU stores its *uncorrected* model lambda of the step
just burnt, lambda_m[j] = a_post[j] / (f_model[j] AFR_s): air from the observed MAP at both ends of the step, and
the cylinder fuel its film model gives for the command actually applied. The model sensor is that history read at
the speed-dependent dead time T_d = transport_deg / (6 N) (fractional, interpolated) through the first-order lag
tau_s -- the calibration's numbers in the bench's one sensor model (afr_hil_common.lambda_sensor_model, Eq 3.49).

If the true air is (1 + e) a_post and the true cylinder fuel f_model / (1 + d), the sensor reads
(1 + e)(1 + d) x the model sensor: the ratio measured / model estimates the fuel-path error with no dead time
in the comparison (the trim applied at the time of the burn is inside both, so it cancels). The trim that fixes
it is c = ratio - 1; the loop that learns c therefore has no delay inside it and can be fast without oscillating.
"""
from __future__ import annotations

import math

from afr_hil_common.lambda_sensor_model import DELAY_MIN_SPEED_RPM, lag_decay, lag_step, transport_delay_s

LAMBDA_CAP = 10.0   # model lambda with no fuel (fuel cut): a finite "very lean"


class LambdaModel:
    """Ring buffer of model lambda per control step + delayed first-order model sensor."""

    def __init__(self, transport_deg: float, tau_s: float, dt_s: float, min_speed_rpm: float = DELAY_MIN_SPEED_RPM,
                 max_delay_s: float = 0.5):
        self.transport_deg = float(transport_deg)
        self.tau_s = float(tau_s)
        self.dt_s = float(dt_s)
        self.min_speed_rpm = float(min_speed_rpm)
        longest_s = transport_delay_s(self.transport_deg, self.min_speed_rpm, self.min_speed_rpm)
        self.n = int(math.ceil(max(max_delay_s, longest_s) / dt_s)) + 3
        self.decay = lag_decay(self.dt_s, self.tau_s)
        self.reset()

    def reset(self) -> None:
        self.buf = [1.0] * self.n
        self.head = 0            # slot of the newest entry
        self.sensor = 1.0        # model sensor (lag state) [-]
        self.primed = False
        self.delayed = 1.0       # last delayed model lambda read (before the lag)

    def prime(self, lam: float) -> None:
        """Fill the history and the lag with a steady model lambda (start-up: no transient of our own)."""
        self.buf = [lam] * self.n
        self.sensor = lam
        self.primed = True

    def delay_steps(self, speed_rpm: float) -> float:
        """Eq 3.49 dead time in control steps at ``speed_rpm``."""
        return transport_delay_s(self.transport_deg, speed_rpm, self.min_speed_rpm) / self.dt_s

    def push(self, lam_model: float, speed_rpm: float) -> float:
        """Store the model lambda of the step that just ended and advance the model sensor; returns it.

        Entry j is the mean over [t_j, t_j+1); the sensor's lag input over the step that just ended is the
        cylinder lambda T_d earlier, centred T_d + dt/2 before now, i.e. entry ``head - T_d/dt`` (fractional).
        """
        lam = min(max(lam_model, 0.0), LAMBDA_CAP)
        self.head = (self.head + 1) % self.n
        self.buf[self.head] = lam
        s = min(max(self.delay_steps(speed_rpm), 0.0), self.n - 2.0)
        i = int(s)
        f = s - i
        i0 = (self.head - i) % self.n
        i1 = (i0 - 1) % self.n
        self.delayed = (1.0 - f) * self.buf[i0] + f * self.buf[i1]
        self.sensor = lag_step(self.sensor, self.delayed, self.decay)
        return self.sensor

    def mean_delay_s(self, speed_rpm: float) -> float:
        """Dead time + lag time constant [s] (the centroid of the sensor's impulse response)."""
        return self.delay_steps(speed_rpm) * self.dt_s + self.tau_s
