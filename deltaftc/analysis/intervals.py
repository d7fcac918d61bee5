"""95 % intervals of the counts a campaign reports: Wilson for a proportion, exact (Garwood) Poisson
for a rate of events per hour.  One place for both: the paired claims (`deltaftc.analysis.claims`)
and the diagnosis scorecard (`deltaftc.campaign.scorecard`) use them."""

from __future__ import annotations

import math
from typing import Any

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile


def wilson(k: int, n: int, z: float = Z95) -> list[float] | None:
    """Wilson score interval of a proportion k/n (None for n = 0), in Newcombe's (1998) form, the
    arithmetic of scipy's ``binomtest(k, n).proportion_ci(method="wilson")`` (the same numbers, bit
    for bit); exactly 0 below for k = 0 and 1 above for k = n."""
    if n <= 0:
        return None
    p = k / n
    denom = 2 * (n + z**2)
    center = (2 * n * p + z**2) / denom
    delta = z / denom * math.sqrt(4 * n * p * (1 - p) + z**2)
    return [0.0 if k == 0 else center - delta, 1.0 if k == n else center + delta]


def poisson_rate(k: int, exposure: float) -> dict[str, Any]:
    """k events over `exposure` (hours): the rate and its exact (Garwood) 95 % interval, from the
    chi-square quantiles 2 gammaincinv(df / 2, q) (what scipy.stats.chi2.ppf computes, bit for
    bit, without importing scipy.stats)."""
    from scipy.special import gammaincinv

    if exposure <= 0:
        return {"rate": None, "ci95": None, "events": k, "hours": exposure}
    lo = 0.0 if k == 0 else float(2 * gammaincinv(k, 0.025)) / 2  # chi2.ppf(0.025, 2k) / 2
    hi = float(2 * gammaincinv(k + 1, 0.975)) / 2  # chi2.ppf(0.975, 2k + 2) / 2
    return {"rate": k / exposure, "ci95": [lo / exposure, hi / exposure], "events": k, "hours": exposure}
