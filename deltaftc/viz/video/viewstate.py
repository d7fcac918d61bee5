"""What the overlay and the top-view inset of a frame read of the episode view that owns them
(`deltaftc.viz.video.view.EpisodeView` has it): their type, with no import of the view, which
imports them."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    import numpy as np

    from deltaftc.analysis.sensor_story import SensorStory
    from deltaftc.analysis.timeline import Timeline
    from deltaftc.record import EpisodeResult
    from deltaftc.viz.video.settings import RenderSettings
    from deltaftc.viz.video.stage import Stage


class ViewState(Protocol):
    """An episode view as its overlay and inset see it."""

    r: EpisodeResult  # the episode
    s: RenderSettings
    stage: Stage
    px: float  # pixels per pixel of a 480-line frame
    path_idx: np.ndarray  # samples of the simplified desired path
    trail_idx: np.ndarray  # samples of the simplified measured path
    shapes: list[Any]  # the obstacles in the working plane (`scene.obstacle_shapes`), [] for none
    timeline: Timeline
    sensors: SensorStory
    hl_full: set[int]  # geoms of the faulty actuators' sliders
    enc_geom: dict[int, int]  # faulty encoder channel -> its slider's geom
