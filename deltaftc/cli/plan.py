"""`deltaftc plan`: plan an obstacle-avoiding path (paper §7), check its feasibility and write
plan.png (the working plane) and plan.json (path, accuracy points, feasibility report).

OUT is checked before planning and written, once the plan is feasible, through a staging folder
(`deltaftc.viz.outdir`): both files and a manifest.json, or, on failure, OUT as it was."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from deltaftc import __version__
from deltaftc.model.robot import DeltaRobot
from deltaftc.resources import DEFAULT_SCENARIO, scenario_path
from deltaftc.scenario.planning import load_trajectory_table, plan_table
from deltaftc.scenario.shortest_path import Arc
from deltaftc.viz.figures.plan import plot_plan
from deltaftc.viz.outdir import check_out, command_about, staged_output


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "scenario",
        nargs="?",
        default=None,
        help='a built-in scenario name or a TOML file with a [trajectory] table (mode "obstacles" plans a '
        "path around the obstacles; default: the paper's scenario)",
    )
    parser.add_argument(
        "--out", default="out/plan", help="output folder for plan.png and plan.json (default: out/plan)"
    )


def run(args: argparse.Namespace) -> int:
    scen = scenario_path(args.scenario) if args.scenario is not None else DEFAULT_SCENARIO
    cfg = load_trajectory_table(scen)
    out = Path(args.out)
    check_out(out)
    robot = DeltaRobot.default()
    res = plan_table(cfg, robot, str(scen))
    path, rep, times, points = res.path, res.report, res.times, res.points

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(14, 6.6), constrained_layout=True)
    common = dict(path=path, times=times, points=points, cond_max=rep.cond_max)
    what = f"planned path {path.length * 1e3:.1f} mm" if path else f"spline {rep.spline_length * 1e3:.1f} mm"
    clr = f"min clearance {rep.min_clearance * 1e3:.2f} mm, " if math.isfinite(rep.min_clearance) else ""
    plot_plan(
        axes[0],
        robot,
        res.z0,
        res.obstacles,
        res.margin,
        zoom=False,
        title=f"usable workspace slice, z0 = {res.z0 * 1e3:g} mm",
        **common,
    )
    plot_plan(
        axes[1],
        robot,
        res.z0,
        res.obstacles,
        res.margin,
        zoom=True,
        title=f"{what} in {res.duration:g} s, {clr}max |tau| {rep.max_force:.1f} N",
        **common,
    )
    doc = res.to_dict()
    try:
        with staged_output(out, "plan", command_about(args, __version__)) as stage:
            fig.savefig(stage.path / "plan.png", dpi=110, bbox_inches="tight")
            (stage.path / "plan.json").write_text(json.dumps(doc, indent=1) + "\n")
    finally:
        plt.close(fig)

    print(f"scenario        {scen} (mode {res.mode})")
    if path is not None:
        straight = float(np.linalg.norm(path.goal - path.start))
        n_arcs = sum(isinstance(p, Arc) for p in path.pieces)
        print(
            f"path length     {path.length:.4f} m (straight line {straight:.4f} m; "
            f"{len(path.pieces) - n_arcs} segments, {n_arcs} arcs; grown by margin {res.margin} m "
            f"+ buffer {res.buffer} m)"
        )
    print(f"spline length   {rep.spline_length:.4f} m")
    print(f"accuracy points {len(times)} over t = {times[0]:g} .. {times[-1]:g} s")
    if math.isfinite(rep.min_clearance):
        print(f"min clearance   {rep.min_clearance:.5f} m at t={rep.min_clearance_time:.3f} s (margin {rep.margin} m)")
    print(
        f"max |tau|       {rep.max_force:.2f} N at t={rep.max_force_time:.3f} s "
        f"(allowed {rep.force_allowed:.1f} N of {rep.force_limit:g} N)"
    )
    print(f"max cond        {rep.max_cond:.2f} (limit {rep.cond_max:g})")
    print(f"slider range    {rep.q_range[0]:.4f} .. {rep.q_range[1]:.4f} m")
    print(f"peak speed      {rep.max_speed:.3f} m/s, peak accel {rep.max_accel:.3f} m/s^2")
    print(f"wrote           {out / 'plan.png'}, {out / 'plan.json'}")
    return 0
