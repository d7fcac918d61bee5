"""Feedback linearisation baseline (computed torque with PD):

    tau = M(q) (qdd_d - K_d de - K_p e) + C(q, qd) qd + G(q)

Gains come from the common tuning protocol (deltaftc.tuning): K_p = w^2, K_d = 2 w
(critically damped) with w matched to the fault-free error bandwidth of `hinf`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deltaftc.interface import Controller, Estimate, RefSample
from deltaftc.robot import ModelTerms


@dataclass(frozen=True)
class FLParams:
    omega: float = 0.0  # rad/s, closed-loop natural frequency; 0 = from the tuning protocol


class FL(Controller):
    name = "fl"
    Params = FLParams

    def control(self, t: float, est: Estimate, ref: RefSample, terms: ModelTerms) -> np.ndarray:
        w = self.params.omega
        e = est.q - ref.q
        de = est.qd - ref.qd
        v = ref.qdd - 2.0 * w * de - w * w * e
        return terms.M @ v + terms.C(est.qd) @ est.qd + terms.G
