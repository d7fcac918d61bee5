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

from .hinf import _torque


@dataclass(frozen=True)
class FLParams:
    omega: float = 0.0  # rad/s, closed-loop natural frequency; 0 = from the tuning protocol


class FL(Controller):
    name = "fl"
    Params = FLParams

    def control(self, t: float, est: Estimate, ref: RefSample, terms: ModelTerms) -> np.ndarray:
        w = self.params.omega
        if not isinstance(terms, ModelTerms):
            e = est.q - ref.q
            de = est.qd - ref.qd
            v = ref.qdd - 2.0 * w * de - w * w * e
            return terms.M @ v + terms.C(est.qd) @ est.qd + terms.G
        # closed form on floats (mirrored by deltaftc.batch)
        q0, q1, q2 = est.q.tolist()
        qd = v0, v1, v2 = est.qd.tolist()
        r0, r1, r2 = ref.q.tolist()
        rd0, rd1, rd2 = ref.qd.tolist()
        rdd0, rdd1, rdd2 = ref.qdd.tolist()
        kd, kp = 2.0 * w, w * w
        return _torque(
            terms,
            tuple(qd),
            rdd0 - kd * (v0 - rd0) - kp * (q0 - r0),
            rdd1 - kd * (v1 - rd1) - kp * (q1 - r1),
            rdd2 - kd * (v2 - rd2) - kp * (q2 - r2),
        )
