"""Feedback linearisation baseline (computed torque with PD):

    tau = M(q) (qdd_d - K_d de - K_p e) + C(q, qd) qd + G(q)

Gains come from the common tuning protocol (deltaftc.controllers.tuning): K_p = w^2, K_d = 2 w
(critically damped) with w matched to the fault-free error bandwidth of `hinf`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from deltaftc.controllers.hinf import torque

from deltaftc._jit import jitable
from deltaftc.interface import Controller, Estimate, RefSample
from deltaftc.model.robot import ModelTerms


@dataclass(frozen=True)
class FLParams:
    omega: float = 0.0  # rad/s, closed-loop natural frequency; 0 = from the tuning protocol


class FLLaw(NamedTuple):
    """Parameter record of `fl_step`."""

    kd: float  # 1/s
    kp: float  # 1/s^2


@jitable
def fl_step(p, s, t, x, ref, m):
    """The `Controller.law` of fl (stateless)."""
    return fl_law(p.kd, p.kp, x.q, x.qd, ref.q, ref.qd, ref.qdd, m.J, m.n, m.L, m.M, m.G)


class FL(Controller):
    name = "fl"
    Params = FLParams
    law = staticmethod(fl_step)

    def gains(self) -> tuple[float, float]:
        """(K_d, K_p) = (2 omega, omega^2): critically damped."""
        w = self.params.omega
        return 2.0 * w, w * w

    def law_params(self) -> FLLaw:
        return FLLaw(*self.gains())

    def control(self, t: float, est: Estimate, ref: RefSample, terms: ModelTerms) -> np.ndarray:
        if isinstance(terms, ModelTerms):
            return super().control(t, est, ref, terms)
        kd, kp = self.gains()
        e = est.q - ref.q
        de = est.qd - ref.qd
        v = ref.qdd - kd * de - kp * e
        return terms.M @ v + terms.C(est.qd) @ est.qd + terms.G


@jitable
def fl_law(kd, kp, q, v, r, rd, rdd, J, n, L, M, G):  # noqa: N803
    """The FL law in closed form on floats (3-tuples or array rows); returns tau as a 3-tuple."""
    return torque(
        J, n, L, M, G, v[0], v[1], v[2],
        rdd[0] - kd * (v[0] - rd[0]) - kp * (q[0] - r[0]),
        rdd[1] - kd * (v[1] - rd[1]) - kp * (q[1] - r[1]),
        rdd[2] - kd * (v[2] - rd[2]) - kp * (q[2] - r[2]),
    )  # fmt: skip
