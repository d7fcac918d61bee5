"""Residual-based actuator-fault detection from the observer's lumped estimate (paper §6).

Residual (per channel, in N): r = LPF( M(q) z_hat ), the force-domain image of eq 58, so a
fault on one actuator shows on its own channel (z_hat itself is M^-1 delta_tau and spreads
over all channels).  The low-pass filter (time constant `filter_time`) removes the
remaining encoder-noise ripple.

Threshold: fixed per channel, declared in the scenario (N).  The fault-free residual peak
of each episode is reported beside it (metrics `residual_peak_before_fault`) so the margin
is visible; `deltaftc run` prints it.  A channel alarms when it stays above its threshold
for `hold_time`, and clears only below `release_ratio` x threshold (hysteresis, so a
residual sitting at the threshold does not chatter).  What an alarm means (actuator fault, or the echo of a sensor fault) is
decided by `deltaftc.diagnosis`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class DetectionParams:
    threshold: tuple[float, float, float] = (4.0, 4.0, 4.0)  # N per channel
    filter_time: float = 0.005  # s
    hold_time: float = 0.003  # s
    isolation_window: float = 0.1  # s
    release_ratio: float = 0.8  # hysteresis: an alarm clears below release_ratio * threshold


@dataclass
class Detector:
    params: DetectionParams
    dt: float
    residual: np.ndarray = field(default_factory=lambda: np.zeros(3))
    above_since: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    alarm_on: np.ndarray = field(default_factory=lambda: np.zeros(3, bool))
    alarms: list[tuple[float, int]] = field(default_factory=list)  # (time, 1-based channel) rising edges

    def update(self, t: float, force_estimate: np.ndarray) -> np.ndarray:
        """Feed M z_hat (N) at time t; returns the filtered residual."""
        a = self.dt / (self.params.filter_time + self.dt) if self.params.filter_time > 0 else 1.0
        self.residual = self.residual + a * (force_estimate - self.residual)
        thr = np.asarray(self.params.threshold)
        mag = np.abs(self.residual)
        over = mag > thr
        for i in range(3):
            if over[i]:
                if np.isnan(self.above_since[i]):
                    self.above_since[i] = t
                if not self.alarm_on[i] and t - self.above_since[i] >= self.params.hold_time - 1e-12:
                    self.alarm_on[i] = True
                    self.alarms.append((t, i + 1))
            else:
                self.above_since[i] = np.nan
                if mag[i] < self.params.release_ratio * thr[i]:
                    self.alarm_on[i] = False
        return self.residual

    def over_threshold(self) -> np.ndarray:
        return np.abs(self.residual) > np.asarray(self.params.threshold)
