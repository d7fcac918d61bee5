"""Discretisation study of the STW-TOSM observer, in numbers.

Runs `ftc_hinf_table1` (the AFTC with Table 1's gains) on the paper scenario for several f+ and sub-step counts and prints, per
case: velocity RMSE, the fault-force estimate's RMSE after the fault, the chattering
index of z_hat (mean |Delta z_hat| per control step, m/s^2) and the control total variation.

    python tools/observer_study.py [--duration 4.0]
"""

from __future__ import annotations

import argparse
import copy
import tomllib

import numpy as np

from deltaftc.analysis.metrics import episode_metrics
from deltaftc.engine.episode import run_episode
from deltaftc.resources import DEFAULT_SCENARIO
from deltaftc.scenario.scenario import parse_scenario

CASES = [(50.0, 10), (100.0, 1), (100.0, 10), (100.0, 50), (200.0, 10), (1000.0, 10)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=4.0)
    args = ap.parse_args()
    base = tomllib.loads(DEFAULT_SCENARIO.read_text())
    print(
        "| f+ (m/s^3) | sub-steps | velocity RMSE (mm/s) | fault estimate RMSE (N) | z_hat chatter (m/s^2/step) | TV(tau) (N) | detection delay (ms) |"
    )
    print("|---|---|---|---|---|---|---|")
    for f_plus, sub in CASES:
        d = copy.deepcopy(base)
        d["scenario"]["duration"] = args.duration
        d["observer"].update(f_plus=f_plus, substeps=sub)
        sc = parse_scenario(d, f"observer study f+={f_plus} substeps={sub}").with_controllers(["ftc_hinf_table1"])
        r = run_episode(sc, sc.controllers[0])
        m = episode_metrics(r)
        chatter = float(np.mean(np.abs(np.diff(r["z_hat"], axis=0))))
        dd = m["detection_delay"]
        print(
            f"| {f_plus:g} | {sub} | {m['velocity_rmse'] * 1e3:.2f} | {m['fault_estimate_rmse']:.2f} | {chatter:.4f} | "
            f"{m['control_tv']:.0f} | {'-' if dd is None else f'{dd * 1e3:.0f}'} |"
        )


if __name__ == "__main__":
    main()
