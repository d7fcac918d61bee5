"""What a video draws and how: `RenderSettings` and the look of the scene (sizes, widths, tolerances).

The defaults are the fast CPU (llvmpipe) settings; colours come from `deltaftc.viz.style`.
"""

from __future__ import annotations

import dataclasses

DEFAULT_SIZE = (640, 480)
DEFAULT_FPS = 30
DEFAULT_CAMERA = "auto"
FREE_CAMERAS = ("auto", "closeup", "free")  # besides the model's cameras (iso, front, top)
VIDEO_CRF = 23
VIDEO_PRESET = "veryfast"  # x264: ~1.3x the cost of ultrafast here, files 4x smaller

# the scene's decorations
SENSOR_BOX_MARGIN = 0.005  # m, from the slider's faces to the wire box around a faulty encoder's slider
SENSOR_BOX_WIDTH = 2.5  # px at 480 lines
COLOR_SHADOW = (0.0, 0.0, 0.0, 0.35)  # blob under the platform when the floor is rendered per frame
HIGHLIGHT_EMISSION = 0.3
RAIL_TINT = 0.55  # the faulty slider's rail gets the highlight colour mixed with its own
# obstacles: translucent prisms from z0 - OBSTACLE_DEPTH to z0 - OBSTACLE_GAP, just under the working
# plane, so the path and the trail at z0 stay visible over them
OBSTACLE_DEPTH = 0.04  # m
OBSTACLE_GAP = 0.003  # m
PATH_TOLERANCE = 2e-4  # m, chord error of the simplified path and trail polylines
SHADOW_SIGMA = 0.05  # m, radius scale of the platform's blob shadow
SHADOW_STRENGTH = 0.45
TRAIL_WIDTH = 3.0  # px at 480 lines (scaled with the frame height)
PATH_WIDTH = 2.5


@dataclasses.dataclass(frozen=True)
class RenderSettings:
    """What the renderer draws and how; the defaults are the fast CPU (llvmpipe) settings."""

    width: int = DEFAULT_SIZE[0]
    height: int = DEFAULT_SIZE[1]
    fps: int = DEFAULT_FPS
    camera: str = DEFAULT_CAMERA
    slowmo: tuple[float, float, float] | None = None
    shadows: bool = False  # real shadow mapping: ~3x the cost on llvmpipe (blob shadow instead)
    shadowsize: int = 1024
    reflection: bool = False  # floor reflection: a second render pass
    offsamples: int = 0  # multisampling
    plate: bool = True  # floor and sky rendered once as a background plate (without shadows/reflection)
    decorations: bool = True  # path, trail, obstacles, blob shadow, fault highlight, legend
    overlay: bool = True  # text overlay
    inset: bool = True  # top view of path, trail and obstacles in a corner (with overlay and decorations)
    crf: int = VIDEO_CRF
    preset: str = VIDEO_PRESET
