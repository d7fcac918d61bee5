"""One tuning protocol for every controller: equal fault-free error bandwidth.

Each controller's error dynamics, linearised at the home pose at rest with a perfect model,
is a linear loop per modal direction of M^-1.  Its closed-loop bandwidth is the -3 dB
frequency of the complementary sensitivity T(jw) (reference -> position).  `hinf`'s
bandwidth follows from Table 1 (eq 47); the baselines (`fl`, `smc`, both critically damped
PD-like loops of natural frequency w) get the w that gives the same bandwidth, taken as the
geometric mean over the three modal directions.  No baseline is handicapped: all share the
observer velocity, the model, the saturation and this small-signal bandwidth.
"""

from __future__ import annotations

import math

import numpy as np
from deltaftc.controllers.hinf import HInfParams
from scipy.optimize import brentq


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


def matched_omega(p: HInfParams, Minv: np.ndarray) -> float:
    """Natural frequency w of a critically damped PD loop with `hinf`'s bandwidth."""
    bw = float(np.exp(np.mean(np.log(hinf_bandwidths(p, Minv)))))
    return bw / PD_BANDWIDTH_RATIO
