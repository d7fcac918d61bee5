"""What `deltaftc compare` costs: the fronts of the paper scenario and of the paper campaign's
first 60 episodes, wall seconds on 2 workers, against the 10-minute budget (full bench only)."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

from deltaftc.bench.timing import loadavg, timed

BUDGET_S = 600.0  # s: each compare within 10 minutes on 2 cores


def bench_compare(quick: bool = False, log: Callable[[str], None] = lambda s: None) -> dict[str, Any]:
    """Wall seconds of `run_fronts` on ``paper`` and ``campaign_paper --episodes 60`` (2 workers);
    in ``quick`` mode only the paper scenario at two scales."""
    from deltaftc.compare.fronts import run_fronts

    cases = [("paper", None, (1.0, 2.0) if quick else None)]
    if not quick:
        cases.append(("campaign_paper", 60, None))
    out: dict[str, Any] = {"workers": 2, "cpu_count": os.cpu_count(), "budget_s": BUDGET_S, "cases": {}}
    for source, episodes, scales in cases:
        kw = {} if scales is None else {"scales": scales}
        load = loadavg()
        with timed() as tm:
            doc = run_fronts(source, episodes=episodes, workers=2, **kw)
        n = doc["source"]["episodes"] * len(doc["controllers"]) * len(doc["scales"])
        out["cases"][source] = {"wall_s": tm.wall, "episodes": n, "within_budget": tm.wall <= BUDGET_S,
                                "load_avg_before": load, "verdicts": [v["verdict"] for v in doc["verdicts"]]}  # fmt: skip
        log(f"  compare {source}: {tm.wall:.0f} s for {n} episodes (budget {BUDGET_S:.0f} s)")
    out["value"] = max(c["wall_s"] for c in out["cases"].values())
    return out


def compare_lines(c: dict[str, Any] | None) -> list[str]:
    """The bench table's lines about `deltaftc compare`."""
    if not c or c.get("value") is None:
        return [] if not c else [f"compare: n/a ({c.get('reason')})"]
    return [
        f"compare {k}: {v['wall_s']:.0f} s wall for {v['episodes']} episodes on 2 workers (budget "
        f"{c['budget_s']:.0f} s: {'within' if v['within_budget'] else 'OVER'}; load average before {v['load_avg_before']})"
        for k, v in c["cases"].items()
    ]
