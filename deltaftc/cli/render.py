"""`deltaftc render`: offscreen MP4 videos of fault episodes (deltaftc.viz.video).

    deltaftc render [SCENARIO] [--out DIR] [--controllers a,b] [--episodes DIR] [--size WxH]
                    [--fps N] [--slowmo T0:T1:factor] [--camera NAME]

Runs the scenario's episodes (or, with ``--episodes DIR``, loads the ``episodes/*.npz`` of an
earlier ``deltaftc run``) and writes, in ``OUT/videos/``, ``<controller>.mp4`` per controller
and ``side_by_side.mp4``.  ``--slowmo T0:T1:F`` plays [T0, T1] F times slower.  Every input
error, and a missing OpenGL context or an unwritable OUT, is reported before the episodes run.
OUT is written through a staging folder (`deltaftc.viz.outdir`): ``videos/`` is replaced as a
whole and the rest of OUT (a run's episodes, metrics, figures) carried over, under a new
manifest.json; a failed render leaves OUT as it was.  MuJoCo's log, where it warned, is
``videos/MUJOCO_LOG.TXT``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from tqdm import tqdm

from deltaftc import __version__
from deltaftc.cli.run import controller_names, safe_name
from deltaftc.errors import ConfigError, DeltaFTCError
from deltaftc.model.robot import DeltaRobot
from deltaftc.scenario.scenario import load_scenario
from deltaftc.study import prepare, run_all
from deltaftc.viz.outdir import command_about, staged_output
from deltaftc.viz.outputs import MUJOCO_LOG, load_episodes, mujoco_log, same_trajectory
from deltaftc.viz.video import (
    DEFAULT_CAMERA,
    DEFAULT_FPS,
    DEFAULT_SIZE,
    RenderSettings,
    check_camera,
    check_gl,
    frame_times,
    parse_size,
    parse_slowmo,
    render_results,
    video_name,
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default=None, help="scenario TOML (default: scenarios/paper.toml)")
    p.add_argument(
        "--out",
        default=None,
        help="output directory; videos go to OUT/videos (default: out/<scenario>, or the --episodes directory)",
    )
    p.add_argument("--controllers", default=None, help="comma-separated controller names (default: all)")
    p.add_argument("--seed", type=int, default=None, help="noise seed (default: the scenario's)")
    p.add_argument(
        "--episodes",
        default=None,
        metavar="DIR",
        help="render the saved episodes (DIR/episodes/*.npz of `deltaftc run`) instead of running them",
    )
    p.add_argument("--size", default=f"{DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]}", help="frame size WxH (default 640x480)")
    p.add_argument(
        "--fps", type=int, default=DEFAULT_FPS, help="frames per second of video = of simulated time (default 30)"
    )
    p.add_argument("--slowmo", default=None, metavar="T0:T1:F", help="play [T0, T1] s F times slower, e.g. 1.4:2.0:4")
    p.add_argument(
        "--camera", default=DEFAULT_CAMERA, help="auto (default), closeup, free, or a model camera: iso, front, top"
    )
    p.add_argument("--shadows", action="store_true", help="real shadow mapping (about 2.5x slower on a CPU)")
    p.add_argument("--no-side-by-side", action="store_true", help="skip videos/side_by_side.mp4")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    w, h = parse_size(args.size)
    if not (1 <= args.fps <= 240):
        raise ConfigError(f"--fps must be in [1, 240], got {args.fps}")
    slowmo = parse_slowmo(args.slowmo) if args.slowmo else None
    settings = RenderSettings(width=w, height=h, fps=args.fps, camera=args.camera, slowmo=slowmo, shadows=args.shadows)
    names = controller_names(args.controllers)
    robot = DeltaRobot.default()
    if args.episodes:
        d = Path(args.episodes)
        results, doc = load_episodes(d, names)
        sc = None
        src = args.scenario or doc.get("source")
        if src:
            try:
                sc = load_scenario(src, robot)
            except DeltaFTCError as exc:
                if args.scenario:
                    raise
                print(f"note: scenario {src} not loaded ({exc}); rendering without obstacles", file=sys.stderr)
        if sc is not None and not all(same_trajectory(sc, r) for r in results.values()):
            print(
                f"note: {sc.source} no longer matches the saved episodes' trajectory; obstacles not drawn",
                file=sys.stderr,
            )
            sc = None
        out = Path(args.out) if args.out else d
        plant = next(iter(results.values())).plant
        duration = max(r.n * r.dt for r in results.values())
        if sc is not None and sc.plant == plant:
            duration = max(duration, sc.duration)
    else:
        sc, robot, ref = prepare(args.scenario, names, args.seed, robot=robot)
        out = Path(args.out) if args.out else Path("out") / safe_name(sc.name)
        duration = sc.duration
        plant = sc.plant
        results = None
    if slowmo is not None and slowmo[1] > duration + 1e-9:
        raise ConfigError(f"--slowmo: T1={slowmo[1]:g} s is past the episode end ({duration:g} s)")
    check_camera(plant, settings.camera)
    backend = check_gl()  # fail before the (long) episodes run
    nfr = len(frame_times(duration, settings.fps, slowmo))
    with staged_output(out, "render", command_about(args, __version__)) as stage:
        vdir = stage.path / "videos"
        vdir.mkdir()
        with mujoco_log(vdir / MUJOCO_LOG):
            if results is None:
                results = run_all(sc, robot, ref, quiet=args.quiet)
            bar = None if args.quiet else tqdm(total=nfr, unit="frame", desc="render", file=sys.stderr)
            t0 = time.perf_counter()
            try:
                render_results(
                    results,
                    sc,
                    vdir,
                    settings=settings,
                    side_by_side=not args.no_side_by_side,
                    duration=duration,
                    progress=(lambda j, n: bar.update(1)) if bar else None,
                )
            finally:
                if bar is not None:
                    bar.close()
            wall = time.perf_counter() - t0
    files = [video_name(n) for n in results] + ([] if args.no_side_by_side else ["side_by_side.mp4"])
    print(
        f"wrote {out / 'videos'}/: {', '.join(files)} ({nfr} frames each, {w}x{h} @ {settings.fps} fps, "
        f"MUJOCO_GL={backend}, {wall:.1f} s)"
    )
    return 0
