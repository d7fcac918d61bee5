"""The proposed active fault-tolerant controller: nonlinear H-infinity plus accommodation.

Before detection it is exactly `hinf`.  From the detector's alarm at t_d on, the observer's
lumped estimate (eq 58; in acceleration units, the M^-1 delta_tau of eq 31) is compensated
in force units (signs per eq 31: the plant sees tau + delta_tau, so subtract the estimate):

    tau = tau_hinf - s(t) LPF(M(q) z_hat),   s(t) = (1 - cos(pi min(1, (t - t_d)/T_r)))/2

The smooth ramp s over T_r (default 20 ms) switches the compensation in without a force
step.  LPF is the detector's first-order filter (5 ms): in discrete time z_hat moves by
+-gamma0*dt every period under encoder noise, and feeding that ripple straight into the
motors multiplied the control total variation by ~3 (f+ = 200: 5060 N vs 1531 N for hinf)
without improving tracking.  Set `filtered = false` to compensate the raw M z_hat.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from deltaftc.controllers.hinf import HInf, HInfParams

from deltaftc._jit import jitable
from deltaftc.interface import Estimate, RefSample
from deltaftc.model.robot import ModelTerms, _mv


@dataclass(frozen=True)
class FTCHInfParams(HInfParams):
    ramp_time: float = 0.02  # s, smooth switch-in of the compensation
    filtered: bool = True  # compensate the detector's filtered estimate (else raw M z_hat)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.ramp_time >= 0:
            raise ValueError(f"ramp_time must be >= 0, got {self.ramp_time}")


def switch_in(t: float, t_detect: float | None, ramp: float) -> float:
    """Smooth 0 -> 1 ramp starting at the detection time (None: not detected)."""
    return 0.0 if t_detect is None else switch_in_at(t, t_detect, ramp)


@jitable
def switch_in_at(t: float, t_detect: float, ramp: float) -> float:
    """`switch_in` for a detection at t_detect."""
    if t < t_detect:
        return 0.0
    if ramp <= 0:
        return 1.0
    x = min(1.0, (t - t_detect) / ramp)
    return 0.5 * (1.0 - math.cos(math.pi * x))


class FTCHInf(HInf):
    name = "ftc_hinf"
    Params = FTCHInfParams

    def control(self, t: float, est: Estimate, ref: RefSample, terms: ModelTerms) -> np.ndarray:
        tau = super().control(t, est, ref, terms)
        s = switch_in(t, est.t_detect if est.detected else None, self.params.ramp_time)
        if s > 0.0:
            if self.params.filtered and est.f_hat is not None:
                f = est.f_hat
            elif isinstance(terms, ModelTerms):
                f = np.array(_mv(terms.f_M, *est.z.tolist()))
            else:
                f = terms.M @ est.z
            tau = tau - s * f
        return tau
