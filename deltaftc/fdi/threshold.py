"""The adaptive threshold: the band a fault-free residual stays in on any plant of the uncertainty set.

Adaptive thresholds bounded by the model-uncertainty terms along the trajectory (Frank & Ding,
J. Process Control 7, 1997; Ding, *Model-based fault diagnosis techniques*, ch. 10).  The
residual estimates the lumped force  delta = M q'' + C q' + G - tau  (fdi/README.md).  On a
fault-free plant that differs from the model by parameters theta, delta is, to first order and
exactly for the masses (the reduced model is linear in them, eq 21):

    delta = - phi_q dm_q - phi_a m_arm - phi_p dm_p - b q' - F_c sign(q') + d

    phi_q = q'' - g sin(beta) 1              (slider-side mass m_q = m_a + m_II/2)
    phi_a = q''                              (reflected drive inertia, the realistic plant's armature)
    phi_p = J^T (p'' + g e_z)                (platform-side mass m_p = m_e + 3 m_II/2 + payload)

with b the slide's viscous friction, F_c its dry friction and d the disturbance (eq 49).  Each
parameter lies in an interval (`Uncertainty`), so the fault-free delta lies per channel in an
interval [lo(t), hi(t)] (interval arithmetic on the regressors, evaluated along the *reference*:
before a fault the tracking error is sub-millimetre).  The observer and the residual filter see
delta late, so the band at t is the envelope of [lo, hi] over the last `window` seconds.

The alarm limits are the band widened by the detection threshold (`DetectionParams.threshold`,
the noise margin): lo - thr and hi + thr.  With `Uncertainty.none()` the band is [0, 0] and the
limits are the fixed +-threshold of the paper's detector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from deltaftc.model.kinematics import batch_jacobian, batch_kinematics
from deltaftc.model.robot import DeltaRobot


@dataclass(frozen=True)
class Uncertainty:
    """What the detector's designer knows of the plant: an interval per parameter (absolute plant
    values, as in `deltaftc.sim.plant_params`), and bounds on what the model omits.  The defaults
    are the ranges the campaigns draw (scenarios/campaign_paper.toml) around params.toml."""

    payload: tuple[float, float] = (0.0, 0.5)  # kg, point mass on the platform (the model has none)
    m_a_scale: tuple[float, float] = (0.9, 1.1)  # factors on the model's masses
    m_II_scale: tuple[float, float] = (0.9, 1.1)
    m_e_scale: tuple[float, float] = (0.9, 1.1)
    slider_armature: tuple[float, float] = (0.02, 0.02)  # kg (the model has none)
    slider_damping: tuple[float, float] = (0.75, 3.0)  # N s/m (the model has none)
    slider_frictionloss: tuple[float, float] = (0.15, 0.6)  # N, dry friction (the model has none)
    disturbance: float = 0.5  # N, bound on |d_i| (eq 49 stays below 0.25 N on the paper's path)

    @classmethod
    def none(cls) -> Uncertainty:
        """No uncertainty: the model is the plant (the band is [0, 0])."""
        z = (0.0, 0.0)
        return cls(z, (1.0, 1.0), (1.0, 1.0), (1.0, 1.0), z, z, z, 0.0)

    @property
    def is_none(self) -> bool:
        return self == Uncertainty.none()

    def intervals(self) -> dict[str, tuple[float, float]]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "disturbance"}


def mass_intervals(robot: DeltaRobot, u: Uncertainty) -> tuple[tuple[float, float], tuple[float, float]]:
    """(dm_q, dm_p): the intervals of the plant's lumped masses less the model's (kg, eq 21)."""
    P = robot.params
    sa, s2, se = u.m_a_scale, u.m_II_scale, u.m_e_scale
    dmq = ((sa[0] - 1) * P.m_a + (s2[0] - 1) * P.m_II / 2, (sa[1] - 1) * P.m_a + (s2[1] - 1) * P.m_II / 2)
    dmp = (
        u.payload[0] + (se[0] - 1) * P.m_e + 1.5 * (s2[0] - 1) * P.m_II,
        u.payload[1] + (se[1] - 1) * P.m_e + 1.5 * (s2[1] - 1) * P.m_II,
    )
    return dmq, dmp


def regressors(robot: DeltaRobot, p: np.ndarray, pdd: np.ndarray, qdd: np.ndarray) -> tuple[np.ndarray, ...]:
    """(phi_q, phi_a, phi_p), each (n, 3), along platform positions p and accelerations pdd."""
    P = robot.params
    J = batch_jacobian(batch_kinematics(robot, np.asarray(p, float)))  # p' = J q'
    acc = np.asarray(pdd, float) + np.array([0.0, 0.0, P.g])
    phi_p = np.einsum("kji,kj->ki", J, acc)  # J^T (p'' + g e_z)
    qdd = np.asarray(qdd, float)
    return qdd - P.g * math.sin(P.beta), qdd, phi_p


def _terms(
    robot: DeltaRobot, p: np.ndarray, pdd: np.ndarray, qd: np.ndarray, qdd: np.ndarray, u: Uncertainty
) -> tuple[list[tuple[np.ndarray, tuple[float, float]]], np.ndarray, float]:
    """The band's terms along the reference: ([(regressor, interval)] of every term but the
    platform-side mass, in the band's order; phi_p; dm_p's interval -- the band puts phi_p third)."""
    phi_q, phi_a, phi_p = regressors(robot, p, pdd, qdd)
    dmq, dmp = mass_intervals(robot, u)
    return [(phi_q, dmq), (phi_a, u.slider_armature), (np.asarray(qd, float), u.slider_damping)], phi_p, dmp


def _interval_sum(
    n: int, terms: list[tuple[np.ndarray, tuple[float, float]]], c: float
) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of sum(-phi theta) over the terms, theta in its interval, widened by +-c (sign(q') and d unknown)."""
    lo, hi = np.zeros((n, 3)), np.zeros((n, 3))
    for phi, (a, b) in terms:
        v1, v2 = -phi * a, -phi * b
        lo += np.minimum(v1, v2)
        hi += np.maximum(v1, v2)
    lo -= c
    hi += c
    return lo, hi


def fault_free_band(
    robot: DeltaRobot, p: np.ndarray, pdd: np.ndarray, qd: np.ndarray, qdd: np.ndarray, u: Uncertainty,
    window_steps: int = 1,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(lo, hi), each (n, 3) in N: the fault-free lumped force's interval along the reference,
    enveloped over the last `window_steps` samples (see the module docstring)."""
    n = len(np.asarray(p))
    if u.is_none:
        return np.zeros((n, 3)), np.zeros((n, 3))
    rest, phi_p, dmp = _terms(robot, p, pdd, qd, qdd, u)
    lo, hi = _interval_sum(n, [*rest[:2], (phi_p, dmp), rest[2]], u.slider_frictionloss[1] + u.disturbance)
    if window_steps > 1:
        lo, hi = running(lo, window_steps, np.minimum), running(hi, window_steps, np.maximum)
    return lo, hi


def payload_split(
    robot: DeltaRobot, p: np.ndarray, pdd: np.ndarray, qd: np.ndarray, qdd: np.ndarray, u: Uncertainty,
    window_steps: int = 1,
) -> tuple[np.ndarray, tuple[float, float]]:  # fmt: skip
    """The band with the platform-side mass taken out, for the out-of-model test (fdi/README.md):
    (split, dm_p) with split (n, 4, 3) = [lo, hi] of every term but -phi_p dm_p, then [min, max]
    of phi_p, each enveloped over the last `window_steps` samples; dm_p the declared interval."""
    n = len(np.asarray(p))
    split = np.zeros((n, 4, 3))
    if u.is_none:
        return split, mass_intervals(robot, u)[1]
    rest, phi_p, dmp = _terms(robot, p, pdd, qd, qdd, u)
    lo, hi = _interval_sum(n, rest, u.slider_frictionloss[1] + u.disturbance)
    w = max(1, window_steps)
    split[:, 0], split[:, 1] = running(lo, w, np.minimum), running(hi, w, np.maximum)
    split[:, 2], split[:, 3] = running(phi_p, w, np.minimum), running(phi_p, w, np.maximum)
    return split, dmp


def running(x: np.ndarray, w: int, op: np.ufunc) -> np.ndarray:
    """op (np.minimum / np.maximum) over the last w rows of x, row by row (the first rows: over what exists)."""
    out = x.copy()
    span = 1  # out[k] covers rows k - span + 1 .. k
    while span < w and span < len(out):
        s = min(span, w - span)
        out[s:] = op(out[s:], out[:-s])  # right side evaluated first: the old rows
        span += s
    return out


def noise_margin(noise_std: float, unmodelled: float, rate_per_hour: float, filter_time: float) -> float:
    """The threshold (N) beyond the band for a designed false-alarm rate (fdi/README.md):
    unmodelled + z sigma, z the Gaussian quantile of one look in (3 channels x 2 band edges x one
    independent look per 2 filter time constants) per hour at `rate_per_hour`."""
    from statistics import NormalDist

    looks_per_hour = 6 * 3600.0 / max(2.0 * filter_time, 1e-3)
    p = min(0.5, rate_per_hour / looks_per_hour)
    return unmodelled + NormalDist().inv_cdf(1.0 - p) * noise_std
