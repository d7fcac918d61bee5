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
from typing import NamedTuple

import numpy as np

from deltaftc._jit import jitable
from deltaftc.interface import Controller, Estimate, RefSample
from deltaftc.model.robot import ModelTerms, mv, xw

HINF_WEIGHTS = ("omega1", "omega2", "omega3", "omega_u")  # the weights of eq 46


@dataclass(frozen=True)
class HInfParams:
    """The weights of eq 46; all four 0 (the default) = from the tuning protocol (controllers/tuning.py)."""

    omega1: float = 0.0
    omega2: float = 0.0
    omega3: float = 0.0
    omega_u: float = 0.0
    true_velocity: bool = False  # oracle reference only: feed MuJoCo's velocity instead of the observer's

    def __post_init__(self) -> None:
        if all(getattr(self, k) == 0.0 for k in HINF_WEIGHTS):
            return
        for k in HINF_WEIGHTS:
            if not getattr(self, k) > 0:
                raise ValueError(
                    f"{k} must be > 0, got {getattr(self, k)} (set all four weights, or none: the tuning protocol)"
                )

    def resolved(self) -> bool:
        """Whether the weights are set (not left to the tuning protocol)."""
        return self.omega1 > 0


TABLE1 = HInfParams(omega1=0.5, omega2=8.0, omega3=5.0, omega_u=0.12)  # the paper's Table 1


@dataclass(frozen=True)
class HInfTable1Params(HInfParams):
    """Table 1's weights as the defaults (`hinf_table1`)."""

    omega1: float = TABLE1.omega1
    omega2: float = TABLE1.omega2
    omega3: float = TABLE1.omega3
    omega_u: float = TABLE1.omega_u


def hinf_gains(p: HInfParams, Minv: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K_P, K_I, K_D) of eq 47 at the given M^-1 and C."""
    eye = np.eye(3)
    B = Minv @ (C + eye / p.omega_u**2)
    a = p.omega3 / p.omega1
    b = math.sqrt(p.omega2**2 + 2 * p.omega1 * p.omega3) / p.omega1
    return a * eye + b * B, a * B, b * eye + B


class HInfLaw(NamedTuple):
    """Parameter record of `hinf_step`: the gain constants of eq 47 and the period."""

    a: float  # omega3 / omega1
    b: float  # sqrt(omega2^2 + 2 omega1 omega3) / omega1
    wu2: float  # omega_u^2
    dt: float  # s, integration step of the error integral
    u_max: float  # N, the actuator limit the anti-windup holds the integral at (inf: none)
    true_velocity: bool  # oracle: MuJoCo's velocity instead of the observer's


def hinf_law_params(p: HInfParams, dt: float, u_max: float = math.inf) -> HInfLaw:
    """The `HInfLaw` record of parameters p at control period dt and actuator limit u_max (N)."""
    if not p.resolved():
        raise ValueError("hinf's weights are left to the tuning protocol: resolve them first (tuning.protocol_params)")
    a = p.omega3 / p.omega1
    b = math.sqrt(p.omega2**2 + 2 * p.omega1 * p.omega3) / p.omega1
    return HInfLaw(a, b, p.omega_u**2, dt, float(u_max), bool(p.true_velocity))


@jitable
def hinf_step(p, s, t, x, ref, m):
    """The `Controller.law` of hinf: eq 47 on the reading and the observer's (or, for the oracle,
    the true) velocity; s holds the error integral."""
    v = x.qd_true if p.true_velocity else x.qd
    tau, e_int = hinf_law(
        p.a, p.b, p.wu2, p.dt, p.u_max, x.q, v, ref.q, ref.qd, ref.qdd, (s[0], s[1], s[2]), m.J, m.n, m.L, m.K, m.M, m.Minv,
        m.G,
    )  # fmt: skip
    s[0], s[1], s[2] = e_int
    return tau


class HInf(Controller):
    name = "hinf"
    Params = HInfParams
    law = staticmethod(hinf_step)
    state_size = 3  # the error integral

    def law_params(self) -> HInfLaw:
        return hinf_law_params(self.params, self.dt, self.saturation)

    def control(self, t: float, est: Estimate, ref: RefSample, terms: ModelTerms) -> np.ndarray:
        if isinstance(terms, ModelTerms):
            return super().control(t, est, ref, terms)
        return self._control_arrays(est, ref, terms)

    def _control_arrays(self, est: Estimate, ref: RefSample, terms) -> np.ndarray:
        """The array form of eq 47 (for model-term objects other than ModelTerms)."""
        qd = est.qd_true if self.params.true_velocity and est.qd_true is not None else est.qd
        e = est.q - ref.q
        de = qd - ref.qd
        self.state = self.state + e * self.dt
        C = terms.C(qd)
        KP, KI, KD = hinf_gains(self.params, terms.Minv, C)
        v = ref.qdd - KD @ de - KP @ e - KI @ self.state
        return terms.M @ v + C @ qd + terms.G


@jitable
def hinf_law(a, b, wu2, dt, u_max, q, v, r, rd, rdd, e_int, J, n, L, K, M, Minv, G):  # noqa: N803
    """Eq 47 in closed form on floats, with conditional integration; returns (tau, new e_int), 3-tuples.

    Every 3-vector / flat 3x3 argument may be a tuple or an array (the compiled engine passes
    array rows).  Anti-windup (conditional integration, Astrom & Hagglund): a channel's integral
    is not advanced in a period where its command is beyond the actuator limit u_max and
    advancing it would push the command further out; with u_max = inf the law is plain eq 47.
    """
    e0, e1, e2 = q[0] - r[0], q[1] - r[1], q[2] - r[2]
    i0, i1, i2 = e_int[0] + e0 * dt, e_int[1] + e1 * dt, e_int[2] + e2 * dt
    tau = eq47(a, b, wu2, q, v, r, rd, rdd, i0, i1, i2, J, n, L, K, M, Minv, G)
    if abs(tau[0]) <= u_max and abs(tau[1]) <= u_max and abs(tau[2]) <= u_max:
        return tau, (i0, i1, i2)
    held = eq47(a, b, wu2, q, v, r, rd, rdd, e_int[0], e_int[1], e_int[2], J, n, L, K, M, Minv, G)
    f0 = abs(tau[0]) > u_max and abs(tau[0]) > abs(held[0])
    f1 = abs(tau[1]) > u_max and abs(tau[1]) > abs(held[1])
    f2 = abs(tau[2]) > u_max and abs(tau[2]) > abs(held[2])
    if not (f0 or f1 or f2):
        return tau, (i0, i1, i2)
    j0 = e_int[0] if f0 else i0
    j1 = e_int[1] if f1 else i1
    j2 = e_int[2] if f2 else i2
    return eq47(a, b, wu2, q, v, r, rd, rdd, j0, j1, j2, J, n, L, K, M, Minv, G), (j0, j1, j2)


@jitable
def eq47(a, b, wu2, q, v, r, rd, rdd, i0, i1, i2, J, n, L, K, M, Minv, G):  # noqa: N803
    """Eq 47's force at the error integral (i0, i1, i2).  With eq 47 fused:
    K_D de + K_P e + K_I e_int = b de + a e + Bm w,   w = de + b e + a e_int,
    Bm w = M^-1 C w + M^-1 w / wu^2
    """
    q0, q1, q2 = q[0], q[1], q[2]
    v0, v1, v2 = v[0], v[1], v[2]
    e0, e1, e2 = q0 - r[0], q1 - r[1], q2 - r[2]
    d0, d1, d2 = v0 - rd[0], v1 - rd[1], v2 - rd[2]
    w0, w1, w2 = d0 + b * e0 + a * i0, d1 + b * e1 + a * i1, d2 + b * e2 + a * i2
    x0, x1, x2 = xw(J, n, v0, v1, v2, w0, w1, w2)
    c0, c1, c2 = mv(K, x0, x1, x2)  # M^-1 C(qd) w
    m0, m1, m2 = mv(Minv, w0, w1, w2)
    u0 = rdd[0] - (b * d0 + a * e0) - (c0 + m0 / wu2)
    u1 = rdd[1] - (b * d1 + a * e1) - (c1 + m1 / wu2)
    u2 = rdd[2] - (b * d2 + a * e2) - (c2 + m2 / wu2)
    return torque(J, n, L, M, G, v0, v1, v2, u0, u1, u2)


@jitable
def torque(J, n, L, M, G, v0, v1, v2, u0, u1, u2):  # noqa: N803
    """tau = M(q) u + C(q, qd) qd + G(q) (the computed-torque structure every controller shares)."""
    m0, m1, m2 = mv(M, u0, u1, u2)
    x0, x1, x2 = xw(J, n, v0, v1, v2, v0, v1, v2)
    c0, c1, c2 = mv(L, x0, x1, x2)
    return (m0 + c0 + G[0], m1 + c1 + G[1], m2 + c2 + G[2])


class HInfTable1(HInf):
    """`hinf` with the paper's Table 1 weights (w1 = 0.5, w2 = 8, w3 = 5, wu = 0.12)."""

    name = "hinf_table1"
    Params = HInfTable1Params
