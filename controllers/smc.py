"""Conventional sliding-mode baseline: s = de + lambda e, equivalent control plus a switching
term smoothed by a boundary layer of width phi:

    tau = M(q) (qdd_d - lambda de - k s - eta sat(s / phi)) + C(q, qd) qd + G(q)

Tuning protocol (deltaftc.controllers.tuning): the linear part is the same critically damped loop as
`fl`, lambda = k = w with w matched to the fault-free error bandwidth of `hinf`; on top of
it the switching term (gain eta in m/s^2, the uncertainty bound a designer would declare)
acts with a boundary layer of width phi (m/s), the conventional anti-chattering device.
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
class SMCParams:
    omega: float = 0.0  # rad/s; 0 = from the tuning protocol
    eta: float = 5.0  # m/s^2, switching gain
    phi: float = 0.0  # m/s, boundary-layer width; 0 = from the tuning protocol (with omega)

    def __post_init__(self) -> None:
        if self.eta < 0 or self.phi < 0:
            raise ValueError(f"need eta >= 0 and phi >= 0 (0: tuned), got eta={self.eta}, phi={self.phi}")


class SMCLaw(NamedTuple):
    """Parameter record of `smc_step`."""

    lam: float  # 1/s
    k: float  # 1/s
    eta: float  # m/s^2
    phi: float  # m/s


@jitable
def smc_step(p, s, t, x, ref, m):
    """The `Controller.law` of smc (stateless)."""
    return smc_law(p.lam, p.k, p.eta, p.phi, x.q, x.qd, ref.q, ref.qd, ref.qdd, m.J, m.n, m.L, m.M, m.G)


class SMC(Controller):
    name = "smc"
    Params = SMCParams
    law = staticmethod(smc_step)

    def gains(self) -> tuple[float, float, float, float]:
        """(lambda, k, eta, phi) of the law: lambda = k = omega (the tuning protocol)."""
        p = self.params
        return float(p.omega), float(p.omega), float(p.eta), float(p.phi)

    def law_params(self) -> SMCLaw:
        return SMCLaw(*self.gains())

    def control(self, t: float, est: Estimate, ref: RefSample, terms: ModelTerms) -> np.ndarray:
        if isinstance(terms, ModelTerms):
            return super().control(t, est, ref, terms)
        lam, k, eta, phi = self.gains()
        e = est.q - ref.q
        de = est.qd - ref.qd
        s = de + lam * e
        v = ref.qdd - lam * de - k * s - eta * np.clip(s / phi, -1.0, 1.0)
        return terms.M @ v + terms.C(est.qd) @ est.qd + terms.G


@jitable
def smc_law(lam, k, eta, phi, q, v, r, rd, rdd, J, n, L, M, G):  # noqa: N803
    """The SMC law in closed form on floats (3-tuples or array rows); returns tau as a 3-tuple."""
    u0 = _smc_u(lam, k, eta, phi, q[0], v[0], r[0], rd[0], rdd[0])
    u1 = _smc_u(lam, k, eta, phi, q[1], v[1], r[1], rd[1], rdd[1])
    u2 = _smc_u(lam, k, eta, phi, q[2], v[2], r[2], rd[2], rdd[2])
    return torque(J, n, L, M, G, v[0], v[1], v[2], u0, u1, u2)


@jitable
def _smc_u(lam, k, eta, phi, q, v, r, rd, rdd):
    de = v - rd
    s = de + lam * (q - r)
    x = s / phi
    x = -1.0 if -1.0 > x else x  # min(max(x, -1), 1), as Python's max/min treat NaN
    x = 1.0 if 1.0 < x else x
    return rdd - lam * de - k * s - eta * x
