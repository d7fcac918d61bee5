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
decided by `deltaftc.fdi.diagnosis`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from deltaftc._jit import jitable


@dataclass(frozen=True)
class DetectionParams:
    threshold: tuple[float, float, float] = (4.0, 4.0, 4.0)  # N per channel
    filter_time: float = 0.005  # s
    hold_time: float = 0.003  # s
    isolation_window: float = 0.1  # s
    release_ratio: float = 0.8  # hysteresis: an alarm clears below release_ratio * threshold


class DetectorLaw(NamedTuple):
    """Parameter record of `detect`."""

    gain: float  # per-step gain of the residual filter
    threshold: tuple[float, float, float]  # N per channel
    hold_time: float  # s
    release_ratio: float


@dataclass
class Detector:
    params: DetectionParams
    dt: float
    residual: np.ndarray = field(default_factory=lambda: np.zeros(3))
    above_since: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    alarm_on: np.ndarray = field(default_factory=lambda: np.zeros(3, bool))
    alarms: list[tuple[float, int]] = field(default_factory=list)  # (time, 1-based channel) rising edges

    @property
    def gain(self) -> float:
        """Per-step gain of the first-order residual filter (1: no filter)."""
        return self.dt / (self.params.filter_time + self.dt) if self.params.filter_time > 0 else 1.0

    def law(self) -> DetectorLaw:
        """The parameter record `detect` reads (made once per parameter object)."""
        p = self.params
        if self.__dict__.get("_law_of") is not p:
            thr = tuple(float(x) for x in p.threshold)
            self._law = DetectorLaw(self.gain, thr, float(p.hold_time), float(p.release_ratio))  # type: ignore[arg-type]
            self._law_of = p
        return self._law

    def update(self, t: float, force_estimate: np.ndarray) -> np.ndarray:
        """Feed M z_hat (N) at time t; returns the filtered residual."""
        res, above, on = self.residual.tolist(), self.above_since.tolist(), self.alarm_on.tolist()
        fe = np.asarray(force_estimate, float).tolist()
        rose = detect(t, fe, self.law(), res, above, on)
        for i in range(3):
            if rose[i]:
                self.alarms.append((t, i + 1))
        self.residual, self.above_since, self.alarm_on = np.array(res), np.array(above), np.array(on, bool)
        return self.residual

    def over_threshold(self) -> np.ndarray:
        """Which channels' residuals are over their thresholds now."""
        return np.array(exceeds(self.residual, self.law().threshold))


@jitable
def exceeds(residual, threshold):
    """|residual| > threshold per channel (3-tuple of bools)."""
    return abs(residual[0]) > threshold[0], abs(residual[1]) > threshold[1], abs(residual[2]) > threshold[2]


@jitable
def detect(t, fe, p, residual, above_since, alarm_on):
    """One period of `Detector.update` on its arrays (updated in place): returns which channels' alarms rose."""
    u0 = _detect_channel(0, t, fe, p, residual, above_since, alarm_on)
    u1 = _detect_channel(1, t, fe, p, residual, above_since, alarm_on)
    u2 = _detect_channel(2, t, fe, p, residual, above_since, alarm_on)
    return u0, u1, u2


@jitable
def _detect_channel(i, t, fe, p, residual, above_since, alarm_on):
    r, above, on, rose = detector_channel(
        t, residual[i], fe[i], p.gain, p.threshold[i], above_since[i], alarm_on[i], p.hold_time, p.release_ratio
    )
    residual[i], above_since[i], alarm_on[i] = r, above, on
    return rose


@jitable
def detector_channel(t, r, fe, a, thr, above, alarm, hold, release):
    """One channel of `Detector.update`: filter the force estimate fe into the residual r, then
    the threshold, hold and hysteresis logic.  Returns (r, above_since, alarm_on, alarm rose)."""
    r = r + a * (fe - r)
    mag = abs(r)
    rose = False
    if mag > thr:
        if above != above:  # NaN: not above the threshold until now
            above = t
        if not alarm and t - above >= hold - 1e-12:
            alarm = rose = True
    else:
        above = math.nan
        if mag < release * thr:
            alarm = False
    return r, above, alarm, rose
