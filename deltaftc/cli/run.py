"""`deltaftc run`: the main job -- a fault episode per controller on the MuJoCo plant.

    deltaftc run [SCENARIO] [--out DIR] [--controllers a,b] [--seed N] [--engine E] [--video] [--no-figures]
                 [--no-recording]

Everything that can be wrong with the input (scenario, controllers, trajectory) is checked
before anything is written.  Outputs in DIR:

    metrics.json            per controller: ITAE/ITASE/IASE, RMS before/after the fault, ...
    timeseries/<ctrl>.csv   one row per control step
    episodes/<ctrl>.npz     the full record (series + MuJoCo qpos), readable by EpisodeResult.load
    figures/, report.md     (deltaftc.viz.figures / deltaftc.viz.report; not with --no-figures)
    recording.rrd           (deltaftc.viz.recording; not with --no-recording)
    videos/                 (deltaftc.viz.render; with --video)

Exit status: 0; 1 when an episode diverged (its reason is in metrics.json); 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from deltaftc.analysis.metrics import UNITS, episode_metrics, obstacle_clearance
from deltaftc.engine.episode import run_episode
from deltaftc.errors import ConfigError
from deltaftc.model.robot import DeltaRobot
from deltaftc.record import EpisodeResult
from deltaftc.scenario.scenario import Scenario, load_scenario
from deltaftc.scenario.trajectory import Trajectory

TABLE_COLUMNS = [
    ("ITAE", "ITAE", "{:.3e}"),
    ("ITASE", "ITASE", "{:.3e}"),
    ("IASE", "IASE", "{:.3e}"),
    ("rms_error_before_fault", "RMS pre [mm]", "mm"),
    ("rms_error_after_fault", "RMS post [mm]", "mm"),
    ("max_error", "max [mm]", "mm"),
    ("control_tv", "TV(tau) [N]", "{:.0f}"),
    ("velocity_rmse", "vel RMSE [mm/s]", "mm"),
    ("detection_delay", "det. delay [ms]", "ms"),
    ("isolated_channels", "isolated", "{}"),
    ("false_alarms", "false al.", "{}"),
]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default=None, help="scenario TOML (default: scenarios/paper.toml)")
    p.add_argument("--out", default=None, help="output directory (default: out/<scenario name>)")
    p.add_argument("--controllers", default=None, help="comma-separated controller names (default: the scenario's)")
    p.add_argument("--seed", type=int, default=None, help="noise seed (default: the scenario's)")
    p.add_argument("--video", action="store_true", help="also render MP4 videos (deltaftc render)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures and the report")
    p.add_argument("--no-recording", action="store_true", help="skip the rerun recording")
    p.add_argument(
        "--engine",
        choices=("auto", "compiled", "python"),
        default="auto",
        help="episode loop: compiled (deltaftc.engine.kernel), python, or auto = compiled where supported (same numbers)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def prepare(args: argparse.Namespace) -> tuple[Scenario, DeltaRobot, Any]:
    robot = DeltaRobot.default()
    sc = load_scenario(args.scenario, robot)
    if args.controllers:
        names = [c.strip() for c in args.controllers.split(",") if c.strip()]
        if not names:
            raise ConfigError("--controllers: expected a comma-separated list of names")
        sc = sc.with_controllers(names)
    if args.seed is not None:
        if args.seed < 0:
            raise ConfigError(f"--seed must be >= 0, got {args.seed}")
        sc = sc.with_seed(args.seed)
    if getattr(args, "engine", "auto") == "compiled":
        from deltaftc.engine.kernel import unsupported_reason

        for spec in sc.controllers:
            why = unsupported_reason(sc, spec)
            if why:
                raise ConfigError(f"--engine compiled: {why} (use --engine auto or python)")
    t = np.arange(int(round(sc.duration / sc.dt_control))) * sc.dt_control
    ref = Trajectory(sc.traj_times, sc.traj_points).reference(robot, t)
    return sc, robot, ref


def run_all(
    sc: Scenario, robot: DeltaRobot, ref: Any, quiet: bool = False, engine: str = "auto"
) -> dict[str, EpisodeResult]:
    from tqdm import tqdm

    n = len(ref.t)
    results: dict[str, EpisodeResult] = {}
    if engine != "python":
        from deltaftc.engine import kernel

        if any(kernel.unsupported_reason(sc, spec) is None for spec in sc.controllers):
            kernel.kernel()  # says so, before the progress bar, when the loop still has to be compiled
    tty = sys.stderr.isatty()
    with tqdm(
        total=n * len(sc.controllers), unit="step", disable=quiet, file=sys.stderr, mininterval=0.1 if tty else 5.0
    ) as bar:
        for spec in sc.controllers:
            bar.set_description(spec.name)
            results[spec.name] = run_episode(sc, spec, robot=robot, reference=ref, progress=bar.update, engine=engine)
            bar.update(n - (results[spec.name].n // 100) * 100)
    return results


def metrics_doc(sc: Scenario, results: dict[str, EpisodeResult]) -> dict[str, Any]:
    return {
        "scenario": sc.name,
        "source": sc.source,
        "plant": sc.plant,
        "seed": sc.seed,
        "fault_time": sc.fault_time,
        "faulty_channels": sc.faults.faulty_channels(),
        "threshold_N": list(sc.detection.threshold),
        "units": UNITS,
        "controllers": {name: _with_clearance(episode_metrics(r), r, sc) for name, r in results.items()},
    }


def _with_clearance(m: dict[str, Any], r: EpisodeResult, sc: Scenario) -> dict[str, Any]:
    c = obstacle_clearance(r, sc)
    m["min_obstacle_clearance"] = c[0] if c else None
    m["margin_violated"] = bool(c[0] < sc.trajectory_info.get("margin", 0.0)) if c else None
    return m


def format_table(doc: dict[str, Any]) -> str:
    header = ["controller"] + [h for _, h, _ in TABLE_COLUMNS]
    rows = [header]
    for name, m in doc["controllers"].items():
        row = [name if m["status"] == "ok" else f"{name} (DIVERGED)"]
        for key, _, fmt in TABLE_COLUMNS:
            v = m.get(key)
            if v is None:
                row.append("-")
            elif fmt == "mm":
                row.append(f"{v * 1e3:.3f}")
            elif fmt == "ms":
                row.append(f"{v * 1e3:.0f}")
            else:
                row.append(fmt.format(v))
        rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = [
        "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))) for r in rows
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def write_outputs(out: Path, sc: Scenario, results: dict[str, EpisodeResult], doc: dict[str, Any]) -> None:
    (out / "timeseries").mkdir(parents=True, exist_ok=True)
    (out / "episodes").mkdir(parents=True, exist_ok=True)
    for name, r in results.items():
        r.write_csv(out / "timeseries" / f"{name}.csv")
        r.save(out / "episodes" / f"{name}.npz")
    (out / "metrics.json").write_text(json.dumps(doc, indent=2) + "\n")


def run(args: argparse.Namespace) -> int:
    sc, robot, ref = prepare(args)  # every input error surfaces here, before any output
    out = Path(args.out) if args.out else Path("out") / sc.name
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create directory ({exc.strerror})") from None
    results = run_all(sc, robot, ref, quiet=args.quiet, engine=args.engine)
    doc = metrics_doc(sc, results)
    write_outputs(out, sc, results, doc)
    print(f"scenario {sc.name!r} ({sc.source}), plant {sc.plant}, seed {sc.seed}, fault at {sc.fault_time} s")
    print(format_table(doc))
    for name, m in doc["controllers"].items():
        if m["status"] != "ok":
            print(f"  {name}: diverged: {m['reason']}")
    thr = ", ".join(f"{x:g}" for x in sc.detection.threshold)
    peaks = [m["residual_peak_before_fault"] for m in doc["controllers"].values() if m["residual_peak_before_fault"]]
    if peaks:
        print(f"detection threshold [{thr}] N; fault-free residual peak {max(peaks):.2f} N")
    written = ["metrics.json", "timeseries/", "episodes/"]
    video_dir = None
    if args.video:
        from deltaftc.viz import render

        video_dir = render.render_results(results, sc, out / "videos", robot=robot)
        written.append("videos/")
    if not args.no_figures:
        from deltaftc.viz import figures

        figures.write_all(results, doc, sc, out, robot)
        written += ["figures/", "report.md", "report.html"]
    if not args.no_recording:
        from deltaftc.viz import recording

        recording.write_recording(results, sc, out / "recording.rrd", robot, video_dir=video_dir)
        written.append("recording.rrd")
    print(f"wrote {out}/: " + ", ".join(written))
    if not args.no_recording:
        print(f"replay: deltaftc view {out / 'recording.rrd'}")
    return 1 if any(m["status"] != "ok" for m in doc["controllers"].values()) else 0
