"""Super-twisting third-order sliding-mode observer (STW-TOSM), paper §6, eqs 50-58.

    x1_hat' = x2_hat + g2 |e1|^(2/3) sign(e1),            e1 = y - x1_hat,  v := g2|e1|^(2/3)sign(e1)
    x2_hat' = N(y, x2_hat, tau) + g1 |v|^(1/2) sign(v) + z_hat      (v = x1_hat' - x2_hat)
    z_hat'  = g0 sign(v)                                            (eq 51)

with N = M^-1 (tau - C x2_hat - G) (eq 31) and the gains of eq 56:
g2 = 1.9 f+^(1/3), g1 = 1.5 f+^(1/2), g0 = 1.1 f+.  After convergence z_hat equals the
lumped fault + uncertainty in acceleration units (eq 58).

Discretisation (where sliding-mode observers chatter): explicit Euler with `substeps`
sub-steps per control period and the reading held over the period (zero-order hold).  The
only discontinuous term, sign(v), enters z_hat through an integrator, so z_hat moves at most
g0*dt per period and x2_hat sees it through the |v|^(1/2) continuous term: with f+ matched to
the real uncertainty (tens of m/s^3, not thousands) and 10 sub-steps at 1 kHz the estimates
stay free of chattering under encoder noise.  M^-1, G (depending on y) and C (at the
period's first x2_hat) are frozen across the sub-steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from deltaftc._jit import jitable
from deltaftc.interface import Observer
from deltaftc.model.robot import ModelTerms, mv, xmat


@dataclass(frozen=True)
class STWTOSMParams:
    f_plus: float = 50.0  # bound on the lumped term's rate (eq 55); sets all gains via eq 56
    substeps: int = 10  # explicit-Euler sub-steps per control period

    def __post_init__(self) -> None:
        if not self.f_plus > 0:
            raise ValueError(f"f_plus must be > 0, got {self.f_plus}")
        if not (1 <= self.substeps <= 1000 and float(self.substeps).is_integer()):
            raise ValueError(f"substeps must be an integer in [1, 1000], got {self.substeps}")

    @property
    def gains(self) -> tuple[float, float, float]:
        """(gamma2, gamma1, gamma0) of eq 56."""
        f = self.f_plus
        return 1.9 * f ** (1 / 3), 1.5 * f**0.5, 1.1 * f


class STWTOSMStep(NamedTuple):
    """Parameter record of `stw_tosm_start` / `stw_tosm_update`."""

    substeps: int
    g2: float  # gamma2 of eq 56
    g1: float  # gamma1
    g0: float  # gamma0


@jitable
def stw_tosm_start(p, x, y):
    """`Observer.start`: at the first reading, at rest, no lumped term."""
    for i in range(3):
        x.q[i], x.qd[i], x.z[i] = y[i], 0.0, 0.0


@jitable
def stw_tosm_update(p, x, y, tau, m, dt):
    """`Observer.step`: one control period of eq 51 (`stw_tosm_step`) on the flat model terms."""
    n = p.substeps
    x1, x2, z = stw_tosm_step(n, dt / n, p.g2, p.g1, p.g0, tau, m.Minv, m.G, m.K, m.J, m.n, x.q, x.qd, x.z, y)
    for i in range(3):
        x.q[i], x.qd[i], x.z[i] = x1[i], x2[i], z[i]


class STWTOSM(Observer):
    name = "stw_tosm"
    Params = STWTOSMParams
    start = staticmethod(stw_tosm_start)
    step = staticmethod(stw_tosm_update)

    def step_params(self) -> STWTOSMStep:
        p = self.params
        return STWTOSMStep(int(p.substeps), *p.gains)

    def update(self, y: np.ndarray, tau: np.ndarray, terms: ModelTerms, dt: float) -> None:
        if isinstance(terms, ModelTerms):
            super().update(y, tau, terms, dt)
            return
        # any object with Minv, G and C(qd) (tests use a unit-mass stand-in)
        p = self._step_record()
        x1, x2, z = self.q_hat.tolist(), self.qd_hat.tolist(), self.z_hat.tolist()
        a0, a1, a2 = (terms.Minv @ (tau - terms.G)).tolist()
        B = tuple((terms.Minv @ terms.C(self.qd_hat)).ravel().tolist())
        x1, x2, z = stw_tosm_substeps(p.substeps, dt / p.substeps, p.g2, p.g1, p.g0, a0, a1, a2, B, x1, x2, z,
                                      np.asarray(y, float).tolist())  # fmt: skip
        self.q_hat, self.qd_hat, self.z_hat = np.array(x1), np.array(x2), np.array(z)


@jitable
def stw_tosm_step(n, h, g2, g1, g0, tau, Minv, G, K, J, nflat, x1, x2, z, y):  # noqa: N803
    """One control period of eq 51 on the analytical model's flat terms: N = a - B x2_hat with
    a = M^-1 (tau - G) and B = M^-1 C(x2_hat) = K X(x2_hat) held over the sub-steps."""
    a0, a1, a2 = mv(Minv, tau[0] - G[0], tau[1] - G[1], tau[2] - G[2])
    B = _mm(K, xmat(J, nflat, x2[0], x2[1], x2[2]))
    return stw_tosm_substeps(n, h, g2, g1, g0, a0, a1, a2, B, x1, x2, z, y)


@jitable
def stw_tosm_substeps(n, h, g2, g1, g0, a0, a1, a2, B, x1, x2, z, y):  # noqa: N803
    """n explicit-Euler sub-steps of eq 51 with N = a - B x2_hat held (3-tuples or array rows in,
    3-tuples (x1_hat, x2_hat, z_hat) out).  Scalar floats: ~20x faster than numpy on 3-vectors
    in the Python engine, and the compiled engine (deltaftc.engine.kernel) compiles it."""
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = B[0], B[1], B[2], B[3], B[4], B[5], B[6], B[7], B[8]
    x10, x11, x12 = x1[0], x1[1], x1[2]
    x20, x21, x22 = x2[0], x2[1], x2[2]
    z0, z1, z2 = z[0], z[1], z[2]
    y0, y1, y2 = y[0], y[1], y[2]
    hg0 = h * g0
    c = 2.0 / 3.0
    for _ in range(n):
        bx0 = b00 * x20 + b01 * x21 + b02 * x22
        bx1 = b10 * x20 + b11 * x21 + b12 * x22
        bx2 = b20 * x20 + b21 * x21 + b22 * x22
        x10, x20, z0 = _channel(y0 - x10, x10, x20, z0, a0, bx0, g2, g1, h, hg0, c)
        x11, x21, z1 = _channel(y1 - x11, x11, x21, z1, a1, bx1, g2, g1, h, hg0, c)
        x12, x22, z2 = _channel(y2 - x12, x12, x22, z2, a2, bx2, g2, g1, h, hg0, c)
    return (x10, x11, x12), (x20, x21, x22), (z0, z1, z2)


@jitable
def _channel(e, x1, x2, z, a, bx, g2, g1, h, hg0, c):
    """One Euler sub-step of eq 51 on one channel, e = y - x1_hat."""
    if e > 0.0:
        v, sv = g2 * e**c, 1.0
    elif e < 0.0:
        v, sv = -g2 * (-e) ** c, -1.0
    else:
        v = sv = 0.0
    return x1 + h * (x2 + v), x2 + h * (a - bx + g1 * sv * math.sqrt(abs(v)) + z), z + hg0 * sv


@jitable
def _mm(A: tuple[float, ...], B: tuple[float, ...]) -> tuple[float, ...]:
    """A B for flat row-major 3x3 matrices."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = A
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = B
    return (
        a00 * b00 + a01 * b10 + a02 * b20,
        a00 * b01 + a01 * b11 + a02 * b21,
        a00 * b02 + a01 * b12 + a02 * b22,
        a10 * b00 + a11 * b10 + a12 * b20,
        a10 * b01 + a11 * b11 + a12 * b21,
        a10 * b02 + a11 * b12 + a12 * b22,
        a20 * b00 + a21 * b10 + a22 * b20,
        a20 * b01 + a21 * b11 + a22 * b21,
        a20 * b02 + a21 * b12 + a22 * b22,
    )
