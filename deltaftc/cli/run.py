"""`deltaftc run`: the main job -- a fault episode per controller on the MuJoCo plant.

    deltaftc run [SCENARIO] [--out DIR] [--controllers a,b] [--seed N] [--engine E] [--video] [--no-figures]
                 [--no-recording] [--figure-format png|svg|pdf] [--quiet]

Everything that can be wrong with the input (scenario, controllers, trajectory) is checked
before anything is written, and DIR before anything is simulated.  The outputs in DIR are those
of `deltaftc.viz.outputs` (metrics.json, timeseries/, episodes/, figures/, report.md/.html,
recording.rrd, videos/, MuJoCo's MUJOCO_LOG.TXT where it warned), with a manifest.json; they are
written into a staging folder and swapped in when complete (`deltaftc.viz.outdir`): a run that
fails leaves a previous output as it was.  The controllers' episodes run in forked processes
(`deltaftc.engine.forked`) while this one imports the plotting and recording libraries; the data
files and the figures are then shared by this process and a forked helper while it writes the
recording and the report (`deltaftc.viz.views`).  One progress display (`deltaftc.engine.progress`)
covers the phases on stderr: compile, episodes, data, figures, report, recording, video (a bar on
a terminal, one line per phase otherwise; none with --quiet).

Exit status: 0; 1 when an episode diverged or is unrecoverable (its reason is in metrics.json); 2 on
bad input; 3 on an internal error; 120 when standard output could not be written (`deltaftc.cli`).
"""

from __future__ import annotations

import argparse
import functools
import re
from pathlib import Path

from deltaftc import __version__
from deltaftc.analysis.metrics import run_table
from deltaftc.engine import forked
from deltaftc.engine.progress import Progress
from deltaftc.study import ENGINES, prepare, run_all
from deltaftc.viz.outdir import command_about, staged_output
from deltaftc.viz.outputs import MUJOCO_LOG, metrics_doc, mujoco_log
from deltaftc.viz.views import preload, write_run

FORMATS = ("png", "svg", "pdf")  # deltaftc.viz.figures.FORMATS (matplotlib is imported only to draw)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default=None, help="scenario TOML (default: scenarios/paper.toml)")
    p.add_argument("--out", default=None, help="output directory (default: out/<scenario name>)")
    p.add_argument("--controllers", default=None, help="comma-separated controller names (default: the scenario's)")
    p.add_argument("--seed", type=int, default=None, help="noise seed (default: the scenario's)")
    p.add_argument("--video", action="store_true", help="also render MP4 videos (deltaftc render)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures and the report")
    p.add_argument("--figure-format", choices=FORMATS, default="png", help="file format of the figures (default: png)")
    p.add_argument("--no-recording", action="store_true", help="skip the rerun recording")
    p.add_argument(
        "--engine",
        choices=ENGINES,
        default="auto",
        help="episode loop: compiled (deltaftc.engine.kernel), python, or auto = compiled where supported (same numbers)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress display")


def controller_names(text: str | None) -> list[str] | None:
    """The names of a --controllers argument (None: the scenario's; an empty list is an error for `prepare`)."""
    return [c.strip() for c in text.split(",") if c.strip()] if text else None


def run(args: argparse.Namespace) -> int:
    # every input error surfaces here, before any output
    sc, robot, ref = prepare(args.scenario, controller_names(args.controllers), args.seed, args.engine)
    out = Path(args.out) if args.out else Path("out") / safe_name(sc.name)
    with staged_output(out, "run", command_about(args, __version__)) as stage, mujoco_log(stage.path / MUJOCO_LOG):
        progress = Progress(quiet=args.quiet)
        # the episodes in forked processes, while this one imports the drawing and recording libraries
        libraries = functools.partial(preload, figures=not args.no_figures, recording=not args.no_recording)
        results = run_all(sc, robot, ref, engine=args.engine, progress=progress, workers=forked.default_workers(),
                          meanwhile=libraries)  # fmt: skip
        doc = metrics_doc(sc, results)
        print(f"scenario {sc.name!r} ({sc.source}), plant {sc.plant}, seed {sc.seed}, fault at {sc.fault_time} s")
        print(run_table(doc["controllers"]))
        for name, m in doc["controllers"].items():
            if m["status"] != "ok":
                print(f"  {name}: {m['status']}: {m['reason']}")
        thr = ", ".join(f"{x:.2f}" for x in sc.detection.margin)
        gaps = [m["residual_margin_before_fault"] for m in doc["controllers"].values()]
        gaps = [g for g in gaps if g is not None]
        if gaps:
            band = "fixed +-threshold" if sc.detection.uncertainty.is_none else "the fault-free band"
            print(
                f"detection: threshold [{thr}] N beyond {band}; before the fault the residual came within "
                f"{min(gaps):.2f} N of an alarm limit"
            )
        views = write_run(
            stage.path,
            sc,
            results,
            doc,
            robot,
            figures=not args.no_figures,
            recording=not args.no_recording,
            video=args.video,
            fmt=args.figure_format,
            progress=progress,
        )
    log = [MUJOCO_LOG] if (out / MUJOCO_LOG).is_file() else []
    print(f"wrote {out}/: " + ", ".join(["metrics.json", "timeseries/", "episodes/", *views, *log, "manifest.json"]))
    if not args.no_recording:
        print(f"replay: deltaftc view {out / 'recording.rrd'}")
    return 1 if any(m["status"] != "ok" for m in doc["controllers"].values()) else 0


def safe_name(name: str) -> str:
    """A scenario name as one folder name inside out/ (never a path: separators, dots and other
    characters become '_')."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", name).strip("_") or "scenario"
