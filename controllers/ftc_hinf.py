"""The proposed active fault-tolerant controller: nonlinear H-infinity plus accommodation.

Before detection it is exactly `hinf`.  From the diagnosis' detection at t_d on, the observer's
lumped estimate (eq 58; in acceleration units, the M^-1 delta_tau of eq 31) is compensated
in force units (signs per eq 31: the plant sees tau + delta_tau, so subtract the estimate):

    tau = tau_hinf - s(t) LPF(M(q) z_hat),   s(t) = (1 - cos(pi min(1, (t - t_d)/T_r)))/2

The smooth ramp s over T_r (default 20 ms) switches the compensation in without a force
step; when the diagnosis releases the accommodation at t_r (every isolated fault cleared,
`deltaftc.fdi.actuator`) it ramps out the same way, s(t) = 1 - ramp(t - t_r), and back to hinf.  LPF is the detector's first-order filter (5 ms): in discrete time z_hat moves by
+-gamma0*dt every period under encoder noise, and feeding that ripple straight into the
motors multiplied the control total variation by ~3 (f+ = 200: 5060 N vs 1531 N for hinf)
without improving tracking.  Set `filtered = false` to compensate the raw M z_hat.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from deltaftc.controllers.hinf import HInf, HInfParams, hinf_law_params, hinf_step

from deltaftc._jit import jitable
from deltaftc.interface import Estimate, RefSample
from deltaftc.model.robot import ModelTerms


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


class FTCHInfLaw(NamedTuple):
    """Parameter record of `ftc_hinf_step`: hinf's (`HInfLaw`) and the switch-in."""

    a: float
    b: float
    wu2: float
    dt: float
    true_velocity: bool
    ramp_time: float  # s
    filtered: bool  # compensate the detector's filtered estimate (else the raw M z_hat)


@jitable
def ftc_hinf_step(p, s, t, x, ref, m):
    """The `Controller.law` of ftc_hinf: hinf's law minus the switched-in fault estimate."""
    tau = hinf_step(p, s, t, x, ref, m)
    sw = 0.0
    if x.detected:
        sw = switch_in_at(t, x.t_detect, p.ramp_time)
    elif x.t_release == x.t_release:  # released: ramp out
        sw = 1.0 - switch_in_at(t, x.t_release, p.ramp_time)
    if sw > 0.0:
        f = x.f_hat if p.filtered else x.f_raw
        tau = (tau[0] - sw * f[0], tau[1] - sw * f[1], tau[2] - sw * f[2])
    return tau


class FTCHInf(HInf):
    name = "ftc_hinf"
    Params = FTCHInfParams
    law = staticmethod(ftc_hinf_step)

    def law_params(self) -> FTCHInfLaw:
        return FTCHInfLaw(*hinf_law_params(self.params, self.dt), self.params.ramp_time, bool(self.params.filtered))

    def control(self, t: float, est: Estimate, ref: RefSample, terms: ModelTerms) -> np.ndarray:
        if isinstance(terms, ModelTerms):
            return super().control(t, est, ref, terms)
        tau = self._control_arrays(est, ref, terms)
        s = switch_in(t, est.t_detect if est.detected else None, self.params.ramp_time)
        if not est.detected and est.t_release is not None:
            s = 1.0 - switch_in_at(t, est.t_release, self.params.ramp_time)
        if s > 0.0:
            f = est.f_hat if self.params.filtered and est.f_hat is not None else terms.M @ est.z
            tau = tau - s * f
        return tau
