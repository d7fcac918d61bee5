"""One tuning protocol for every controller: the same fault-free loop bandwidth, critically damped.

Each controller's error dynamics, linearised at the home pose at rest with a perfect model, is a
linear loop per modal direction of M^-1.  Its closed-loop bandwidth is the -3 dB frequency of the
complementary sensitivity T(jw) (reference -> position, without the feedforward).  The protocol:

1. **One target bandwidth** for all: that of the paper's own design, `hinf` with Table 1's weights
   (`TABLE1`), geometric mean over the three modal directions: B = 53.3 rad/s.  It is taken from
   the paper, not from any run, so no controller is tuned against the plant or a criterion.
2. **The same damping**: every loop critically damped.  `fl` and `smc`'s linear part are PD loops
   (s + w)^2 (K_p = w^2, K_d = 2w; lambda = k = w); `hinf` with the weights of eq 46 is, along a
   modal direction lambda_i of M^-1, exactly (s + lambda_i/wu^2)(s^2 + c s + a) with
   a = w3/w1, c = sqrt(w2^2 + 2 w1 w3)/w1 (eq 47 factorises).  The protocol sets its PD factor to
   (s + w)^2 (a = w^2, c = 2w) and its integral pole to w in the geometric-mean direction
   (wu^2 = lambda_gm / w): a triple pole -- the integral as fast as the loop, no slower, no faster.
3. **Each controller's w gives the target bandwidth B**: w = B / 2.48 = 21.5 rad/s for a PD loop,
   w = 13.4 rad/s for `hinf` (its integral zero widens the band).  w1 = 0.5 stays Table 1's: the
   gains depend only on a and c, so w1 is a scale.

Everything else is shared: the observer velocity, the analytical model, the saturation and the
accommodation (`accommodation.py`).  Table 1's gains stay available as `hinf_table1` /
`ftc_hinf_table1` (their PD factor has poles at 0.6 and 16 rad/s, the slow one rejecting friction
slowly).  A parameter left at 0 in a scenario means "from this protocol"
(`protocol_params`, applied when the episode makes its controller).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from deltaftc.controllers.hinf import HINF_WEIGHTS, TABLE1, HInfParams
from scipy.optimize import brentq

from deltaftc.memo import memo


def _bandwidth(num: np.ndarray, den: np.ndarray) -> float:
    """-3 dB frequency (rad/s) of num(s)/den(s), with |T(0)| = 1."""

    def mag(w: float) -> float:
        s = 1j * w
        return abs(np.polyval(num, s) / np.polyval(den, s)) - 1.0 / math.sqrt(2.0)

    hi = 1.0
    while mag(hi) > 0:
        hi *= 2.0
    return brentq(mag, 1e-6, hi, xtol=1e-10)


def hinf_bandwidths(p: HInfParams, Minv: np.ndarray) -> np.ndarray:
    """Bandwidth of `hinf` along each eigen-direction of M^-1 (at rest, C = 0)."""
    a = p.omega3 / p.omega1
    c = math.sqrt(p.omega2**2 + 2 * p.omega1 * p.omega3) / p.omega1
    out = []
    for lam in np.linalg.eigvalsh(Minv):
        b = lam / p.omega_u**2
        kp, ki, kd = a + c * b, a * b, c + b
        out.append(_bandwidth(np.array([kd, kp, ki]), np.array([1.0, kd, kp, ki])))
    return np.array(out)


PD_BANDWIDTH_RATIO = _bandwidth(np.array([2.0, 1.0]), np.array([1.0, 2.0, 1.0]))  # critically damped, w = 1


def _gm(x: np.ndarray) -> float:
    return float(np.exp(np.mean(np.log(x))))


def target_bandwidth(Minv: np.ndarray) -> float:
    """B (rad/s): the bandwidth of Table 1's `hinf`, geometric mean over the modal directions."""
    return _gm(hinf_bandwidths(TABLE1, Minv))


def matched_omega(p: HInfParams, Minv: np.ndarray) -> float:
    """Natural frequency w of a critically damped PD loop with the bandwidth of `hinf` at weights p."""
    return _matched_omega(p, tuple(float(v) for v in np.asarray(Minv).ravel()))


@memo(maxsize=8)
def _matched_omega(p: HInfParams, minv: tuple[float, ...]) -> float:  # every episode asks the same
    return _gm(hinf_bandwidths(p, np.array(minv).reshape(3, 3))) / PD_BANDWIDTH_RATIO


def hinf_weights(w: float, Minv: np.ndarray, omega1: float = TABLE1.omega1) -> HInfParams:
    """The eq 46 weights whose loop is (s + w)^2 (s + lambda_i / wu^2) with lambda_gm / wu^2 = w."""
    lam_gm = _gm(np.linalg.eigvalsh(Minv))
    return HInfParams(omega1, omega1 * w * math.sqrt(2.0), omega1 * w * w, math.sqrt(lam_gm / w))


@memo(maxsize=8)
def _protocol_hinf(minv: tuple[float, ...]) -> HInfParams:
    Minv = np.array(minv).reshape(3, 3)
    B = target_bandwidth(Minv)
    w = brentq(lambda w: _gm(hinf_bandwidths(hinf_weights(w, Minv), Minv)) - B, 1.0, 200.0, xtol=1e-12)
    return hinf_weights(w, Minv)


def protocol_hinf(Minv: np.ndarray) -> HInfParams:
    """`hinf`'s weights by the protocol (critically damped, bandwidth B) at the given M^-1."""
    return _protocol_hinf(tuple(float(v) for v in np.asarray(Minv).ravel()))


def protocol_params(params: Any, Minv: np.ndarray) -> Any:
    """``params`` with every gain left at 0 resolved by the protocol (at the model's M^-1 at home):
    a PD loop's ``omega``, or all four of `hinf`'s weights."""
    if hasattr(params, "omega") and params.omega == 0.0:
        params = dataclasses.replace(params, omega=matched_omega(TABLE1, Minv))
    if isinstance(params, HInfParams) and all(getattr(params, k) == 0.0 for k in HINF_WEIGHTS):
        tuned = protocol_hinf(Minv)
        params = dataclasses.replace(params, **{k: getattr(tuned, k) for k in HINF_WEIGHTS})
    return params
