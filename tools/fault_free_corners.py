"""The diagnosis on the corner plants of its uncertainty set, fault-free, for a long time.

Runs scenarios/fault_free.toml's loop six times over (60 s) on each corner plant of the
campaigns' draws -- payload 0 and 0.5 kg x slider friction and damping x0.5 and x2 (masses
nominal) -- with every controller of the scenario, and reports the alarms (there should be
none), the closest approach of the residual to an alarm limit and the minimum detectable fault
each episode measured.  A benchmark, not a test (about a minute per controller on 2 cores):

    python tools/fault_free_corners.py [--out docs/diagnosis_corners.json] [--duration 60]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from deltaftc.analysis.metrics import episode_metrics
from deltaftc.engine.episode import run_episode
from deltaftc.model.robot import DeltaRobot
from deltaftc.scenario.scenario import load_scenario
from deltaftc.scenario.trajectory import scenario_reference
from deltaftc.sim.plant_params import parse_plant_table

CORNERS = [
    {"payload": p, "slider_frictionloss_scale": f, "slider_damping_scale": f} for p in (0.0, 0.5) for f in (0.5, 2.0)
]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    ap.add_argument("--duration", type=float, default=60.0, help="s per episode (the 10 s loop repeated)")
    args = ap.parse_args(argv)
    base = load_scenario("fault_free")
    loop = float(base.traj_times[-1] - base.traj_times[0])
    reps = max(1, int(np.ceil((args.duration - base.traj_times[0]) / loop)))
    times = np.concatenate([base.traj_times[:1]] + [base.traj_times[1:] + i * loop for i in range(reps)])
    points = np.concatenate([base.traj_points[:1]] + [base.traj_points[1:]] * reps)
    robot = DeltaRobot.default()
    rows = []
    for corner in CORNERS:
        params, _ = parse_plant_table(corner, lambda k: f"corner key '{k}'", "realistic")
        sc = dataclasses.replace(
            base, duration=args.duration, traj_times=times, traj_points=points, plant_params=params
        )
        ref = scenario_reference(sc, robot)
        for spec in sc.controllers:
            t0 = time.perf_counter()
            r = run_episode(sc, spec, robot=robot, reference=ref)
            m = episode_metrics(r)
            row = {"plant": corner, "controller": spec.name, "status": r.status, "alarms": len(r.alarms),
                   "false_alarms": m["false_alarms"], "residual_margin": m["residual_margin_before_fault"],
                   "min_detectable_fault": m["min_detectable_fault"], "suspected_mismatch": m["suspected_mismatch"],
                   "wall_s": time.perf_counter() - t0}  # fmt: skip
            rows.append(row)
            print(f"{json.dumps(corner)} {spec.name:9s} {r.status:6s} alarms {row['alarms']}  margin "
                  f"{row['residual_margin']:.2f} N  mdf {np.round(row['min_detectable_fault'], 2).tolist()} N  "
                  f"({row['wall_s']:.1f} s)", flush=True)  # fmt: skip
    doc = {"duration_s": args.duration, "scenario": "fault_free", "rows": rows,
           "alarms_total": sum(r["alarms"] for r in rows)}  # fmt: skip
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(doc, fh, indent=1)
    print(f"alarms in all: {doc['alarms_total']} over {len(rows)} episodes of {args.duration:g} s")
    return 0 if doc["alarms_total"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
