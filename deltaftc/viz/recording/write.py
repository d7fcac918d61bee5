"""Writing a recording: every controller's episode of a scenario in one .rrd."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from deltaftc.analysis.sensor_story import has_sensor_story
from deltaftc.analysis.timeline import Timeline, is_ftc
from deltaftc.record import EpisodeResult
from deltaftc.viz import style
from deltaftc.viz.recording.blueprint import build_blueprint
from deltaftc.viz.recording.columns import ColumnWriter, rerun_sdk, time_column
from deltaftc.viz.recording.events import LEVEL, event_text
from deltaftc.viz.recording.robot import log_robot
from deltaftc.viz.recording.scene import log_plane, log_scene, working_plane
from deltaftc.viz.recording.series import log_series, log_video
from deltaftc.viz.recording.summary import summary_markdown

APPLICATION_ID = "deltaftc"
ROBOT_SPACING = 0.8  # m between the controllers' robots in the 3D view (base radius 0.34 m)


def write_recording(
    results: Mapping[str, EpisodeResult],
    sc: Any,
    path: str | Path,
    video_dir: str | Path | None = None,
) -> Path:
    """Write ``path`` (an .rrd) with every controller's episode, the robot in 3D and the blueprint.

    Returns the path.  ``video_dir``: a folder with ``<controller>.mp4`` files to attach (optional).
    The meshes and poses come from the plant's MJCF."""
    rr = rerun_sdk()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(results)
    types = {s.name: s.type for s in getattr(sc, "controllers", ()) if hasattr(s, "name")}
    timelines = {n: Timeline.from_result(r, is_ftc(n, types.get(n))) for n, r in results.items()}
    colors = {n: style.rgb(c) for n, c in style.controller_colors(names).items()}
    offsets = {n: np.array([(i - (len(names) - 1) / 2) * ROBOT_SPACING, 0.0, 0.0]) for i, n in enumerate(names)}

    rec = rr.RecordingStream(APPLICATION_ID, make_default=False, make_thread_default=False)
    videos = {}
    if video_dir is not None:
        for n in names:
            f = Path(video_dir) / f"{n}.mp4"
            if f.is_file():
                videos[n] = f
    rec.save(path)
    try:
        rec.send_recording_name(f"{getattr(sc, 'name', 'episode')}: " + ", ".join(names))
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(
            "/scenario",
            rr.TextDocument(summary_markdown(sc, results, timelines), media_type=rr.MediaType.MARKDOWN),
            static=True,
        )
        onsets = timelines[names[0]].onsets if names else []
        if onsets:  # ground truth, the same for every controller: logged once
            rec.send_columns(
                "/events",
                indexes=[time_column([e.t for e in onsets])],
                columns=rr.TextLog.columns(text=[event_text(e) for e in onsets], level=[LEVEL[e.kind] for e in onsets]),
            )
        with_video = []
        for n in names:
            r, color, tl = results[n], colors[n], timelines[n]
            w = ColumnWriter(rec, r.t)
            root = f"/{n}/world"
            rec.log(root, rr.Transform3D(translation=offsets[n]), static=True)
            log_robot(w, root, r)
            log_scene(w, root, sc, r, color, tl)
            log_plane(w, f"/{n}/top", sc, r, color, top=True)
            log_series(w, n, sc, r, color, tl)
            if n in videos and log_video(w, n, videos[n]):
                with_video.append(n)
        rec.send_blueprint(
            build_blueprint(
                names,
                offsets,
                [n for n in names if timelines[n].ftc],
                with_video,
                working_plane(sc, results),
                [n for n in names if has_sensor_story(results[n])],
            )
        )
    finally:
        rec.flush()
        rec.disconnect()
    return path
