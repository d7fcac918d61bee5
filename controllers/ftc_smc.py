"""The conventional sliding-mode controller with the same accommodation as ftc_hinf: an
SMC-based FTC scheme (the paper's comparison, §8), protocol-tuned gains (controllers/README.md)."""

from __future__ import annotations

from deltaftc.controllers.accommodation import accommodated
from deltaftc.controllers.smc import SMC

FTCSMC = accommodated(SMC, "ftc_smc", __name__, __doc__)
