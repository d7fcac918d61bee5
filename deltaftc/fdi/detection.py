"""Residual generation and evaluation for actuator faults (paper §6; the design: fdi/README.md).

Residual (per channel, N): the lumped force delta = M q'' + C q' + G - tau that the STW-TOSM
observer reconstructs, read from its *equivalent output injection* (Edwards, Spurgeon & Patton,
Automatica 36, 2000): over one control period the observer's velocity moves by

    x2_hat(k) - x2_hat(k-1) = dt (N + g1 |v|^1/2 sign(v) + z_hat)      (eq 51, N = M^-1 (tau - C x2_hat - G))

so  M (x2_hat(k) - x2_hat(k-1)) / dt + C(x2_hat(k-1)) x2_hat(k-1) + G - tau(k-1)  is M times the
injection plus z_hat: the lumped term in force units, channel by channel.  Unlike M z_hat, whose
channels each move at the rate bound gamma0 of eq 51 (so M z_hat mixes a one-channel fault over
all channels while z_hat converges), it follows a fault within a few milliseconds on its own
channel.  A first-order filter (`filter_time`) removes the encoder-noise ripple.

Evaluation: each channel alarms when its residual leaves the fault-free band widened by the
threshold, [lo(t) - thr, hi(t) + thr] (`deltaftc.fdi.threshold`: the band of the uncertainty set
along the reference; thr the noise margin of a designed false-alarm rate), for `hold_time`; the
alarm clears once the residual is back within [lo - rho thr, hi + rho thr] (rho = `release_ratio`).
What an alarm means (actuator fault, the echo of a sensor fault, a change, the end of a fault) is
decided by `deltaftc.fdi.actuator`.

The accommodation estimate that ftc_hinf compensates is the observer's own M z_hat, filtered
(`estimate_filter_time`): the slow, converged estimate of eq 58.

Detectors are a registry (`DETECTORS`, the scenario's ``[detection] type``): the built-in ``band``
(`Detector`) and the plug-ins other installed packages register in the entry-point group
``deltaftc.detectors`` (`deltaftc.plugins`).  A plug-in subclasses `Detector`, keeps its constructor
and overrides `update`, leaving in `state` what the actuator decisions read: ``residual`` (N),
``alarm_on`` (bool per channel), ``estimate`` (N, what an accommodating controller compensates),
and appending the rising alarms to `alarms`; its ``[detection.options]`` table arrives as
`options` (its `Params` dataclass when it declares one, else the dict).  It runs in the Python
engine only (`deltaftc.engine.kernel.unsupported_reason` says so when the compiled engine is asked for).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

import numpy as np

from deltaftc._jit import jitable
from deltaftc.fdi.threshold import Uncertainty, noise_margin
from deltaftc.model.robot import mv, xw
from deltaftc.plugins import DETECTOR_GROUP, discover


@dataclass(frozen=True)
class DetectionParams:
    threshold: tuple[float, float, float] | None = None  # N per channel beyond the band; None: designed
    noise_std: float = 0.25  # N, fault-free residual noise (measured: fdi/README.md)
    unmodelled: float = 0.3  # N, fault-free mismatch the uncertainty set does not explain (measured)
    false_alarm_rate: float = 1.0  # per hour of fault-free operation: the design target of the threshold
    filter_time: float = 0.01  # s, residual filter
    estimate_filter_time: float = 0.005  # s, filter of the accommodation estimate M z_hat
    hold_time: float = 0.003  # s
    isolation_window: float = 0.08  # s after a detection before the isolation is decided
    release_ratio: float = 0.5  # an alarm clears within the band + release_ratio * threshold
    clear_time: float = 0.05  # s an isolated channel must stay inside the band to be cleared
    mismatch_hold: float = 0.2  # s over +-threshold, inside the band: a suspected mismatch
    change_time: float = 0.5  # s, time constant of the level an isolated channel's changes are measured from
    change_hold: float = 0.03  # s a change must persist (longer than the accommodation's transient)
    authority_time: float = 0.2  # s an isolated channel's command stays beyond the limit: unrecoverable
    window: float = 0.05  # s, band envelope (the residual's lag)
    reconstructed_noise_std: float = (
        1.8  # N, residual noise of a channel whose reading comes from the camera (measured)
    )
    coupled_noise_std: float = 0.6  # N, the other channels' meanwhile (measured: fdi/README.md)
    valid_error: float = 0.003  # m: beyond this tracking error the band (along the reference) no longer holds
    uncertainty: Uncertainty = field(default_factory=Uncertainty)

    @property
    def margin(self) -> tuple[float, float, float]:
        """The threshold in use (N per channel): declared, or designed (`noise_margin`)."""
        if self.threshold is not None:
            return self.threshold
        m = noise_margin(self.noise_std, self.unmodelled, self.false_alarm_rate, self.filter_time)
        return (m, m, m)

    def noise_widening(self, noise_std: float) -> tuple[float, float, float]:
        """N per channel the limits widen by when the residual's noise is `noise_std` instead of
        the design value (the threshold of the same false-alarm rate, less the one in use)."""
        m = noise_margin(noise_std, self.unmodelled, self.false_alarm_rate, self.filter_time)
        return tuple(max(0.0, m - x) for x in self.margin)  # type: ignore[return-value]


class DetectorLaw(NamedTuple):
    """Parameter record of `detect`."""

    gain: float  # per-step gain of the residual filter
    estimate_gain: float  # per-step gain of the accommodation estimate's filter
    threshold: tuple[float, float, float]  # N per channel beyond the band
    hold_time: float  # s
    release_ratio: float
    mismatch_hold: float  # s
    dt: float  # s, control period


class DetectorState(NamedTuple):
    """What the detector carries from one period to the next (arrays, updated in place)."""

    residual: np.ndarray  # (3,) N, the filtered injection residual
    estimate: np.ndarray  # (3,) N, LPF(M z_hat), what ftc_hinf compensates
    above_since: np.ndarray  # (3,) s the residual left the alarm limits (NaN: inside)
    alarm_on: np.ndarray  # (3,) bool
    outside_nominal: np.ndarray  # (3,) s the residual is over +-threshold while inside the band (NaN: not)
    suspect: np.ndarray  # (3,) bool: over +-threshold inside the band for mismatch_hold (rising once per stretch)
    prev_qd: np.ndarray  # (3,) the observer velocity of the previous period
    lo: np.ndarray  # (n, 3) N, fault-free band, lower edge
    hi: np.ndarray  # (n, 3) N, upper edge
    split: np.ndarray  # (n, 4, 3) the band without the platform-side mass, and phi_p's range (`payload_split`)
    payload: np.ndarray  # (2,) kg, the platform-side mass interval the band accepts (the declared one, until
    #   an out-of-model verdict replaces it with the estimate)


def _gain(dt: float, tau: float) -> float:
    return dt / (tau + dt) if tau > 0 else 1.0


@dataclass
class Detector:
    """The detector of one episode: its parameter record (`law`) and state (`state`), which both
    engines hand to `detect`; `alarms` lists the rising edges (time, 1-based channel); `options`: a
    plug-in's ``[detection.options]`` (module docstring)."""

    name: ClassVar[str] = "band"
    params: DetectionParams
    dt: float
    lo: np.ndarray | None = None  # (n, 3) band; None: [0, 0] (one row per period)
    hi: np.ndarray | None = None
    n: int = 1
    alarms: list[tuple[float, int]] = field(default_factory=list)
    options: Any = None

    def __post_init__(self) -> None:
        z = np.zeros((self.n, 3))
        lo = z if self.lo is None else np.ascontiguousarray(self.lo, float)
        hi = z.copy() if self.hi is None else np.ascontiguousarray(self.hi, float)
        nan3 = np.full(3, np.nan)
        self.state = DetectorState(
            np.zeros(3), np.zeros(3), nan3.copy(), np.zeros(3, np.bool_), nan3.copy(), np.zeros(3, np.bool_),
            np.zeros(3), lo, hi, np.zeros((self.n, 4, 3)), np.zeros(2),
        )  # fmt: skip
        p = self.params
        self.law = DetectorLaw(
            _gain(self.dt, p.filter_time), _gain(self.dt, p.estimate_filter_time),
            tuple(float(x) for x in p.margin), float(p.hold_time), float(p.release_ratio), float(p.mismatch_hold),
            float(self.dt),
        )  # fmt: skip

    def payload_split(self, split: np.ndarray, dmp: tuple[float, float]) -> None:
        """Give the out-of-model test its band without the platform-side mass (`payload_split`:
        (n, 4, 3)) and the declared interval of that mass (kg); without it the test never runs."""
        self.state = self.state._replace(split=np.ascontiguousarray(split, float), payload=np.array(dmp, float))

    @property
    def estimate(self) -> np.ndarray:
        """LPF(M z_hat) (N): what an accommodating controller compensates."""
        return self.state.estimate

    def alarm_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """The alarm limits of every period, (lo - thr, hi + thr), each (n, 3) in N."""
        thr = np.asarray(self.law.threshold)
        return self.state.lo - thr, self.state.hi + thr

    def update(
        self, k: int, t: float, fe: np.ndarray, qd: np.ndarray, tau_prev: np.ndarray, terms: object
    ) -> np.ndarray:
        """Feed period k: M z_hat (fe, N), the observer velocity after its step, the previous
        command and the model terms at the reading (`ModelTerms`); returns the residual."""
        inj = injection_force(k, self.law.dt, terms.f_M, terms.f_L, terms.f_J, terms.f_n, terms.f_G,
                              tau_prev.tolist(), self.state.prev_qd, qd.tolist())  # fmt: skip
        rose = detect(k, t, fe, inj, qd.tolist(), self.law, self.state)
        for i in range(3):
            if rose[i]:
                self.alarms.append((t, i + 1))
        return self.state.residual


@jitable
def injection_force(k, dt, M, L, J, n, G, tau, qd_prev, qd):
    """The lumped force reconstructed from the observer's velocity step (module docstring):
    M (qd - qd_prev)/dt + C(qd_prev) qd_prev + G - tau; zero at the first period (no step yet)."""
    if k == 0:
        return 0.0, 0.0, 0.0
    a0, a1, a2 = (qd[0] - qd_prev[0]) / dt, (qd[1] - qd_prev[1]) / dt, (qd[2] - qd_prev[2]) / dt
    m0, m1, m2 = mv(M, a0, a1, a2)
    w0, w1, w2 = xw(J, n, qd_prev[0], qd_prev[1], qd_prev[2], qd_prev[0], qd_prev[1], qd_prev[2])
    c0, c1, c2 = mv(L, w0, w1, w2)
    return m0 + c0 + G[0] - tau[0], m1 + c1 + G[1] - tau[1], m2 + c2 + G[2] - tau[2]


@jitable
def detect(k, t, fe, inj, qd, p, s):
    """One period of the detector on its state s (`DetectorState`, updated in place): fe = M z_hat,
    inj = `injection_force`, qd the observer velocity; returns which channels' alarms rose."""
    u0 = _channel(0, k, t, fe, inj, p, s)
    u1 = _channel(1, k, t, fe, inj, p, s)
    u2 = _channel(2, k, t, fe, inj, p, s)
    for i in range(3):
        s.prev_qd[i] = qd[i]
    return u0, u1, u2


@jitable
def _channel(i, k, t, fe, inj, p, s):
    """Channel i: filter, then the band test with hold and hysteresis, and the mismatch watch."""
    r = s.residual[i] + p.gain * (inj[i] - s.residual[i])
    s.residual[i] = r
    s.estimate[i] = s.estimate[i] + p.estimate_gain * (fe[i] - s.estimate[i])
    thr, lo, hi = p.threshold[i], s.lo[k, i], s.hi[k, i]
    rose = False
    if r > hi + thr or r < lo - thr:
        if s.above_since[i] != s.above_since[i]:  # NaN: outside the limits from now on
            s.above_since[i] = t
        if not s.alarm_on[i] and t - s.above_since[i] >= p.hold_time - 1e-12:
            s.alarm_on[i] = rose = True
    else:
        s.above_since[i] = math.nan
        rr = p.release_ratio * thr
        if lo - rr <= r <= hi + rr:
            s.alarm_on[i] = False
    # a residual the fixed +-threshold detector would alarm on but the band explains: mismatch
    if abs(r) > thr and not s.alarm_on[i]:
        if s.outside_nominal[i] != s.outside_nominal[i]:
            s.outside_nominal[i] = t
        s.suspect[i] = t - s.outside_nominal[i] >= p.mismatch_hold - 1e-12
    else:
        s.outside_nominal[i] = math.nan
        s.suspect[i] = False
    return rose


BUILTIN_DETECTORS: dict[str, type[Detector]] = {Detector.name: Detector}
# the scenario's [detection] type -> class: the built-in and the plug-ins (entry points "deltaftc.detectors")
DETECTORS: dict[str, type[Detector]] = BUILTIN_DETECTORS | discover(DETECTOR_GROUP, Detector, BUILTIN_DETECTORS)
