"""Nonlinear H-infinity tracking controller (paper §5, eqs 38-47, Table 1).

With the weights of eq 46 the solution of the HJBI (eqs 43-44) turns eq 38 into a
model-based PID law on e = q - q_d (computed at the measured q and the observer's qd):

    tau = M(q) (qdd_d - K_D de - K_P e - K_I int e) + C(q, qd) qd + G(q)

    K_P = w3/w1 I + sqrt(w2^2 + 2 w1 w3)/w1 M^-1 (C + I/wu^2)
    K_I = w3/w1 M^-1 (C + I/wu^2)                                         (eq 47)
    K_D = sqrt(w2^2 + 2 w1 w3)/w1 I + M^-1 (C + I/wu^2)

Table 1: w1 = 0.5, w2 = 8, w3 = 5, wu = w4 = 0.12.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deltaftc.interface import Controller, Estimate, RefSample
from deltaftc.robot import ModelTerms


@dataclass(frozen=True)
class HInfParams:
    omega1: float = 0.5
    omega2: float = 8.0
    omega3: float = 5.0
    omega_u: float = 0.12
    true_velocity: bool = False  # oracle reference only: feed MuJoCo's velocity instead of the observer's

    def __post_init__(self) -> None:
        for k in ("omega1", "omega2", "omega3", "omega_u"):
            if not getattr(self, k) > 0:
                raise ValueError(f"{k} must be > 0, got {getattr(self, k)}")


def hinf_gains(p: HInfParams, Minv: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K_P, K_I, K_D) of eq 47 at the given M^-1 and C."""
    eye = np.eye(3)
    B = Minv @ (C + eye / p.omega_u**2)
    a = p.omega3 / p.omega1
    b = math.sqrt(p.omega2**2 + 2 * p.omega1 * p.omega3) / p.omega1
    return a * eye + b * B, a * B, b * eye + B


class HInf(Controller):
    name = "hinf"
    Params = HInfParams

    def reset(self) -> None:
        self.e_int = np.zeros(3)

    def velocity(self, est: Estimate) -> np.ndarray:
        if self.params.true_velocity and est.qd_true is not None:
            return est.qd_true
        return est.qd

    def control(self, t: float, est: Estimate, ref: RefSample, terms: ModelTerms) -> np.ndarray:
        qd = self.velocity(est)
        e = est.q - ref.q
        de = qd - ref.qd
        self.e_int = self.e_int + e * self.dt
        C = terms.C(qd)
        KP, KI, KD = hinf_gains(self.params, terms.Minv, C)
        v = ref.qdd - KD @ de - KP @ e - KI @ self.e_int
        return terms.M @ v + C @ qd + terms.G
