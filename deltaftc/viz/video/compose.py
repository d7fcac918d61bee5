"""Render jobs: one MP4 per controller and all of them side by side, on one timeline; single
frames; and the frame rate of the whole pipeline."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from deltaftc.analysis.sensor_story import sensor_channels
from deltaftc.errors import ConfigError
from deltaftc.record import EpisodeResult
from deltaftc.viz.video.encode import EncodeThread, VideoWriter
from deltaftc.viz.video.scene import geoms_needed
from deltaftc.viz.video.settings import DEFAULT_SIZE, RenderSettings
from deltaftc.viz.video.stage import Stage
from deltaftc.viz.video.timing import frame_times
from deltaftc.viz.video.view import EpisodeView


def _tile_layout(n: int) -> tuple[int, int]:
    """(rows, columns) of the side-by-side video for n controllers."""
    if n <= 3:
        return 1, n
    cols = math.ceil(math.sqrt(n))
    return math.ceil(n / cols), cols


def video_name(controller: str) -> str:
    """The file name of a controller's video (unsafe characters replaced)."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in controller) + ".mp4"


def render_results(
    results: dict[str, EpisodeResult],
    sc: Any,
    out_dir: Path,
    *,
    settings: RenderSettings | None = None,
    side_by_side: bool = True,
    duration: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    threaded: bool = True,
) -> Path:
    """Write out_dir/<controller>.mp4 per result and out_dir/side_by_side.mp4; returns out_dir.

    `sc` (a Scenario, or None) supplies obstacles and the duration.  All videos share one timeline (frame_times), so diverged episodes
    hold their last frame.
    """
    s = settings or RenderSettings()
    results = {k: v for k, v in results.items() if v.n > 0}
    if not results:
        raise ConfigError("render: no episode with recorded steps to render")
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{out_dir}: cannot create directory ({exc.strerror})") from None
    if duration is None:
        duration = float(getattr(sc, "duration", 0.0) or 0.0) or max(r.n * r.dt for r in results.values())
    if s.slowmo is not None and s.slowmo[1] > duration + 1e-9:
        raise ConfigError(f"--slowmo: T1={s.slowmo[1]:g} s is past the episode end ({duration:g} s)")
    times = frame_times(duration, s.fps, s.slowmo)
    stages: dict[str, Stage] = {}
    views: dict[str, EpisodeView] = {}
    writers: list[VideoWriter] = []
    enc = EncodeThread() if threaded else None

    def cleanup(strict: bool) -> None:
        steps = ([enc.close] if enc else []) + [w.close for w in writers] + [x.close for x in stages.values()]
        for step in steps:
            if strict:
                step()
            else:
                with contextlib.suppress(Exception):
                    step()

    try:
        for name, r in results.items():
            if r.plant not in stages:  # one GL context per plant model, shared by its episodes
                same = [x for x in results.values() if x.plant == r.plant]
                need = sum(geoms_needed(x, sc) for x in same)
                chans = sorted(set().union(*(sensor_channels(x) for x in same)))
                stages[r.plant] = Stage(r.plant, s, r["p_d"], max_geom=need, keep_visible=chans)
            views[name] = EpisodeView(r, sc, s, stage=stages[r.plant])
        for name in results:
            writers.append(VideoWriter(out_dir / video_name(name), s.width, s.height, s.fps, s.crf, s.preset))
        rows, cols = _tile_layout(len(results))
        sbs = None
        if side_by_side:
            sbs = VideoWriter(out_dir / "side_by_side.mp4", cols * s.width, rows * s.height, s.fps, s.crf, s.preset)
            writers.append(sbs)
        for j, t in enumerate(times):
            tiles = []
            for v, w in zip(views.values(), writers, strict=False):
                fr = v.render(v.step_index(t), t=t if t > v.r.t[-1] + v.r.dt else None)
                tiles.append(fr)
                enc.put(w, fr) if enc else w.write(fr)
            if sbs is not None:
                big = np.zeros((rows * s.height, cols * s.width, 3), np.uint8)
                for i, fr in enumerate(tiles):
                    rr, cc = divmod(i, cols)
                    big[rr * s.height : (rr + 1) * s.height, cc * s.width : (cc + 1) * s.width] = fr
                enc.put(sbs, big) if enc else sbs.write(big)
            if progress is not None:
                progress(j + 1, len(times))
    except BaseException:
        cleanup(strict=False)
        raise
    cleanup(strict=True)
    return out_dir


def render_frame(
    result: EpisodeResult,
    k: int,
    sc: Any = None,
    settings: RenderSettings | None = None,
    stage: Stage | None = None,
    **kw: Any,
) -> np.ndarray:
    """The frame of step k exactly as it goes to the encoder (keyword overrides of RenderSettings,
    e.g. width=320, height=240, decorations=False, overlay=False).  `stage`: reuse one (its size,
    camera and render flags win) instead of creating a GL context for this frame."""
    s = dataclasses.replace(settings or RenderSettings(), **kw)
    if stage is not None:
        s = dataclasses.replace(s, width=stage.s.width, height=stage.s.height, camera=stage.s.camera)
    v = EpisodeView(result, sc, s, stage=stage)
    try:
        return v.render(k)
    finally:
        v.close()


def measure_fps(
    result: EpisodeResult,
    sc: Any,
    width: int = DEFAULT_SIZE[0],
    height: int = DEFAULT_SIZE[1],
    n_frames: int = 60,
    settings: RenderSettings | None = None,
) -> float:
    """Frames per second of render + overlay + H.264 encode (to a temporary MP4, flushed) of
    n_frames real frames of `result` (scenario `sc`, or None), t = j / fps (cycling past the
    episode's end).  The GL context's creation is not timed.  `settings` (width/height
    overridden) selects what is measured."""
    s = dataclasses.replace(settings or RenderSettings(), width=width, height=height)
    duration = float(getattr(sc, "duration", 0.0) or 0.0) or result.n * result.dt
    times = frame_times(duration, s.fps)
    with tempfile.TemporaryDirectory() as tmp:
        v = EpisodeView(result, sc, s)
        try:
            v.render(0)  # warm-up: shaders, plate
            w = VideoWriter(Path(tmp) / "bench.mp4", width, height, s.fps, s.crf, s.preset)
            enc = EncodeThread()
            t0 = time.perf_counter()
            for i in range(n_frames):
                enc.put(w, v.render(v.step_index(times[i % len(times)])))
            enc.close()
            w.close()
            dt = time.perf_counter() - t0
        finally:
            v.close()
    return n_frames / dt
