"""Conventional sliding-mode baseline: s = de + lambda e, equivalent control plus a switching
term smoothed by a boundary layer of width phi:

    tau = M(q) (qdd_d - lambda de - k s - eta sat(s / phi)) + C(q, qd) qd + G(q)

Tuning protocol (deltaftc.tuning): the linear part is the same critically damped loop as
`fl`, lambda = k = w with w matched to the fault-free error bandwidth of `hinf`; on top of
it the switching term (gain eta in m/s^2, the uncertainty bound a designer would declare)
acts with a boundary layer of width phi (m/s), the conventional anti-chattering device.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deltaftc.interface import Controller, Estimate, RefSample
from deltaftc.robot import ModelTerms

from .hinf import _torque


@dataclass(frozen=True)
class SMCParams:
    omega: float = 0.0  # rad/s; 0 = from the tuning protocol
    eta: float = 5.0  # m/s^2, switching gain
    phi: float = 0.05  # m/s, boundary-layer width

    def __post_init__(self) -> None:
        if self.eta < 0 or self.phi <= 0:
            raise ValueError(f"need eta >= 0 and phi > 0, got eta={self.eta}, phi={self.phi}")


class SMC(Controller):
    name = "smc"
    Params = SMCParams

    def control(self, t: float, est: Estimate, ref: RefSample, terms: ModelTerms) -> np.ndarray:
        w, eta, phi = self.params.omega, self.params.eta, self.params.phi
        lam = k = w
        if not isinstance(terms, ModelTerms):
            e = est.q - ref.q
            de = est.qd - ref.qd
            s = de + lam * e
            v = ref.qdd - lam * de - k * s - eta * np.clip(s / phi, -1.0, 1.0)
            return terms.M @ v + terms.C(est.qd) @ est.qd + terms.G
        # closed form on floats (mirrored by deltaftc.batch)
        q = est.q.tolist()
        qd = est.qd.tolist()
        r, rd, rdd = ref.q.tolist(), ref.qd.tolist(), ref.qdd.tolist()
        u = []
        for i in range(3):
            de = qd[i] - rd[i]
            s = de + lam * (q[i] - r[i])
            u.append(rdd[i] - lam * de - k * s - eta * min(max(s / phi, -1.0), 1.0))
        return _torque(terms, tuple(qd), *u)
