"""Feedback linearisation with the same accommodation as ftc_hinf: an FL-based FTC scheme (the
paper's comparison, §8), protocol-tuned gains (controllers/README.md)."""

from __future__ import annotations

from deltaftc.controllers.accommodation import accommodated
from deltaftc.controllers.fl import FL

FTCFL = accommodated(FL, "ftc_fl", __name__, __doc__)
