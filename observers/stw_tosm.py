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

from dataclasses import dataclass

import numpy as np

from deltaftc.interface import Observer
from deltaftc.robot import ModelTerms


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


class STWTOSM(Observer):
    name = "stw_tosm"
    Params = STWTOSMParams

    def reset(self, y0: np.ndarray) -> None:
        self.q_hat = np.array(y0, float)
        self.qd_hat = np.zeros(3)
        self.z_hat = np.zeros(3)

    def update(self, y: np.ndarray, tau: np.ndarray, terms: ModelTerms, dt: float) -> None:
        g2, g1, g0 = self.params.gains
        n = int(self.params.substeps)
        h = dt / n
        a = terms.Minv @ (tau - terms.G)  # N = a - B x2
        B = terms.Minv @ terms.C(self.qd_hat)
        # scalar loop: ~8x faster than numpy on 3-vectors (no per-op dispatch/allocation)
        x1 = [float(v) for v in self.q_hat]
        x2 = [float(v) for v in self.qd_hat]
        z = [float(v) for v in self.z_hat]
        yy = [float(v) for v in y]
        aa = [float(v) for v in a]
        (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = B.tolist()
        hg0 = h * g0
        for _ in range(n):
            bx = (
                b00 * x2[0] + b01 * x2[1] + b02 * x2[2],
                b10 * x2[0] + b11 * x2[1] + b12 * x2[2],
                b20 * x2[0] + b21 * x2[1] + b22 * x2[2],
            )
            for i in range(3):
                e1 = yy[i] - x1[i]
                if e1 > 0.0:
                    v = g2 * e1 ** (2.0 / 3.0)
                    sv = 1.0
                elif e1 < 0.0:
                    v = -g2 * (-e1) ** (2.0 / 3.0)
                    sv = -1.0
                else:
                    v = sv = 0.0
                x1[i] += h * (x2[i] + v)
                x2[i] += h * (aa[i] - bx[i] + g1 * sv * abs(v) ** 0.5 + z[i])
                z[i] += hg0 * sv
        self.q_hat, self.qd_hat, self.z_hat = np.array(x1), np.array(x2), np.array(z)
