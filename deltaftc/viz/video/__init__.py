"""Offscreen MP4 videos of fault episodes (mujoco.Renderer + PyAV/H.264).

`render_results` writes, for a set of episodes:

    <controller>.mp4     one video per controller
    side_by_side.mp4     all controllers tiled in one frame, synchronised in time

Frames are taken at simulation-time instants t = k / fps (the nearest recorded control step;
the MuJoCo state is restored from the recorded qpos with ``mj_forward``), so a video plays in
real time; a slow-motion interval (T0, T1, F) stretches the interval [T0, T1] F times.  The scene shows the
desired path, the end-effector trail, obstacles (obstacle scenarios), a blob shadow under the
platform and the faulty actuator(s): yellow once the fault is active, red once it is detected.
A faulty encoder (sensor fault) gets a wire box around its slider: magenta while the fault is
active and not yet diagnosed, green once diagnosed (the loop then uses the reconstructed
reading); the robot itself is not recoloured -- the slider is where it should be, the reading
is wrong.  With encoder faults the ``auto`` camera turns so that no faulty encoder's slider is
hidden behind the base.
An overlay gives the time, controller, actuator-fault status, one line per sensor fault (and
the camera's state where it fails or is dropped) with the raw and the used reading's error
against the true slider position, the tracking error, a legend, and a top view of the working
plane (path, trail, obstacles) oriented like the camera.

Rendering is offscreen OpenGL through mujoco.Renderer (`deltaftc.viz.video.gl`: MUJOCO_GL, or
EGL with OSMesa as fallback when it is unset; any failure is one GLUnavailableError).
Software Mesa (llvmpipe) is fast enough at 640x480 when its cost is kept down (``measure_fps``: render + overlay + H.264 of real frames):

* no shadow mapping, floor reflection or multisampling (each costs 2-3x);
* the floor and the sky are static for a fixed camera: rendered once as a background plate
  and composited into each frame with numpy (the skybox pass alone costs as much as the robot);
* the offscreen buffer is the frame size, not the model's 1920x1080 (half the cost);
* one GL context per render job (making one costs 0.6 s), path and trail as polylines
  simplified to 0.2 mm, text from a glyph atlas, encoding in a worker thread.

Modules, in the order a frame is made: `gl` (OpenGL context), `settings` (RenderSettings and
the scene's sizes), `timing` (frame times, slow motion), `stage` (renderer, camera, plate),
`scene` (user-geom primitives), `view` (one episode's frames), `overlay`, `inset` and `text`
(what is drawn over them), `encode` (H.264), `compose` (render jobs, side by side).
"""

from deltaftc.viz.video.compose import measure_fps, render_frame, render_results, video_name
from deltaftc.viz.video.encode import EncodeThread, VideoWriter
from deltaftc.viz.video.gl import GL_BACKENDS, check_gl, make_renderer
from deltaftc.viz.video.scene import geoms_needed, simplify_polyline
from deltaftc.viz.video.settings import DEFAULT_CAMERA, DEFAULT_FPS, DEFAULT_SIZE, FREE_CAMERAS, RenderSettings
from deltaftc.viz.video.stage import Stage, camera_names, check_camera
from deltaftc.viz.video.timing import frame_times, parse_size, parse_slowmo
from deltaftc.viz.video.view import EpisodeView

__all__ = [
    "DEFAULT_CAMERA",
    "DEFAULT_FPS",
    "DEFAULT_SIZE",
    "FREE_CAMERAS",
    "GL_BACKENDS",
    "EncodeThread",
    "EpisodeView",
    "RenderSettings",
    "Stage",
    "VideoWriter",
    "camera_names",
    "check_camera",
    "check_gl",
    "frame_times",
    "geoms_needed",
    "make_renderer",
    "measure_fps",
    "parse_size",
    "parse_slowmo",
    "render_frame",
    "render_results",
    "simplify_polyline",
    "video_name",
]
