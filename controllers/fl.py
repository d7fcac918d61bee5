"""Feedback linearisation baseline (computed torque with PD):

    tau = M(q) (qdd_d - K_d de - K_p e) + C(q, qd) qd + G(q)

Gains come from the common tuning protocol (deltaftc.controllers.tuning): K_p = w^2, K_d = 2 w
(critically damped) with w matched to the fault-free error bandwidth of `hinf`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from deltaftc.controllers.hinf import torque

from deltaftc._jit import jitable
from deltaftc.interface import Controller, Estimate, RefSample
from deltaftc.model.robot import ModelTerms


@dataclass(frozen=True)
class FLParams:
    omega: float = 0.0  # rad/s, closed-loop natural frequency; 0 = from the tuning protocol


class FL(Controller):
    name = "fl"
    Params = FLParams

    def gains(self) -> tuple[float, float]:
        """(K_d, K_p) = (2 omega, omega^2): critically damped."""
        w = self.params.omega
        return 2.0 * w, w * w

    def control(self, t: float, est: Estimate, ref: RefSample, terms: ModelTerms) -> np.ndarray:
        kd, kp = self.gains()
        if not isinstance(terms, ModelTerms):
            e = est.q - ref.q
            de = est.qd - ref.qd
            v = ref.qdd - kd * de - kp * e
            return terms.M @ v + terms.C(est.qd) @ est.qd + terms.G
        f = terms
        return np.array(
            fl_law(kd, kp, est.q.tolist(), est.qd.tolist(), ref.q.tolist(), ref.qd.tolist(), ref.qdd.tolist(),
                   f.f_J, f.f_n, f.f_L, f.f_M, f.f_G)
        )  # fmt: skip


@jitable
def fl_law(kd, kp, q, v, r, rd, rdd, J, n, L, M, G):  # noqa: N803
    """The FL law in closed form on floats (3-tuples or array rows); returns tau as a 3-tuple."""
    return torque(
        J, n, L, M, G, v[0], v[1], v[2],
        rdd[0] - kd * (v[0] - rd[0]) - kp * (q[0] - r[0]),
        rdd[1] - kd * (v[1] - rd[1]) - kp * (q[1] - r[1]),
        rdd[2] - kd * (v[2] - rd[2]) - kp * (q[2] - r[2]),
    )  # fmt: skip
