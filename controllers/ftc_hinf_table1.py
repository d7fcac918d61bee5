"""The paper's AFTC with its own gains: `hinf_table1` (Table 1's weights) plus the accommodation.

`ftc_hinf` is the same scheme with the protocol's weights (controllers/tuning.py); this one keeps
the paper's so a reader sees both (controllers/accommodation.py).
"""

from __future__ import annotations

from deltaftc.controllers.accommodation import accommodated
from deltaftc.controllers.hinf import HInfTable1

FTCHInfTable1 = accommodated(HInfTable1, "ftc_hinf_table1", __name__, __doc__)
FTCHInfTable1Params = FTCHInfTable1.Params
