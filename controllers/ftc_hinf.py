"""The proposed active fault-tolerant controller: nonlinear H-infinity plus accommodation.

Before detection it is exactly `hinf` (eq 47, Table 1); from the diagnosis' detection on it
compensates the observer's fault estimate, and releases it when every isolated fault has cleared
(controllers/accommodation.py).
"""

from __future__ import annotations

from deltaftc.controllers.accommodation import accommodated
from deltaftc.controllers.hinf import HInf

FTCHInf = accommodated(HInf, "ftc_hinf", __name__, __doc__)
FTCHInfParams = FTCHInf.Params
