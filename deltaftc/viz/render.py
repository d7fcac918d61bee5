"""`deltaftc render`: offscreen MP4 videos of fault episodes (mujoco.Renderer + PyAV/H.264).

    deltaftc render [SCENARIO] [--out DIR] [--controllers a,b] [--episodes DIR] [--size WxH]
                    [--fps N] [--slowmo T0:T1:factor] [--camera NAME]

Runs the scenario's episodes (or, with ``--episodes DIR``, loads the ``episodes/*.npz`` of an
earlier ``deltaftc run``) and writes, in ``OUT/videos/``:

    <controller>.mp4     one video per controller
    side_by_side.mp4     all controllers tiled in one frame, synchronised in time

Frames are taken at simulation-time instants t = k / fps (the nearest recorded control step;
the MuJoCo state is restored from the recorded qpos with ``mj_forward``), so a video plays in
real time; ``--slowmo T0:T1:F`` stretches the interval [T0, T1] F times.  The scene shows the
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

Rendering is offscreen OpenGL through mujoco.Renderer: ``MUJOCO_GL=egl`` by default (set here
and applied when the renderer is made, even if mujoco was imported earlier), with ``osmesa``
as fallback when no EGL display can be initialised; any failure is one GLUnavailableError
naming the MUJOCO_GL choices (the CLI exits 2).  Software Mesa (llvmpipe) is fast enough at
640x480 when its cost is kept down (``measure_fps``: render + overlay + H.264 of real frames):

* no shadow mapping, floor reflection or multisampling (each costs 2-3x);
* the floor and the sky are static for a fixed camera: rendered once as a background plate
  and composited into each frame with numpy (the skybox pass alone costs as much as the robot);
* the offscreen buffer is the frame size, not the model's 1920x1080 (half the cost);
* one GL context per render job (making one costs 0.6 s), path and trail as polylines
  simplified to 0.2 mm, text from a glyph atlas, encoding in a worker thread.
"""

from __future__ import annotations

import os

_USER_MUJOCO_GL = os.environ.get("MUJOCO_GL")  # None: our default (egl, osmesa fallback)
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import ctypes.util  # noqa: E402
import dataclasses  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import queue  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from fractions import Fraction  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from deltaftc.analysis.sensor_story import SensorStory, sensor_channels  # noqa: E402
from deltaftc.errors import ConfigError, DeltaFTCError, GLUnavailableError  # noqa: E402
from deltaftc.record import EpisodeResult  # noqa: E402

# -- look ---------------------------------------------------------------------------------------
COLOR_PATH = (0.95, 0.95, 0.95, 1.0)  # desired path p_d
COLOR_TRAIL = (0.05, 0.85, 1.0, 1.0)  # end-effector trail p
COLOR_FAULT = (1.0, 0.9, 0.0, 1.0)  # faulty actuator, fault active (yellow: apart from the orange platform)
COLOR_DETECTED = (1.0, 0.08, 0.08, 1.0)  # faulty actuator, fault detected (red)
COLOR_OBSTACLE = (0.62, 0.35, 0.95, 0.45)  # violet: apart from the fault colours
# faulty encoder (sensor fault): a wire box around its slider, apart from the actuator colours
COLOR_SENSOR = (1.0, 0.15, 0.85, 1.0)  # fault active, not yet diagnosed (magenta)
COLOR_SENSOR_DIAGNOSED = (0.2, 0.9, 0.3, 1.0)  # diagnosed: the reading is reconstructed (green)
SENSOR_BOX_MARGIN = 0.005  # m, from the slider's faces to the wire box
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

DEFAULT_SIZE = (640, 480)
DEFAULT_FPS = 30
DEFAULT_CAMERA = "auto"
FREE_CAMERAS = ("auto", "closeup", "free")  # besides the model's cameras (iso, front, top)
VIDEO_CRF = 23
VIDEO_PRESET = "veryfast"  # x264: ~1.3x the cost of ultrafast here, files 4x smaller
GL_BACKENDS = ("egl", "osmesa", "glfw")
_GL_VALID = ("egl", "osmesa", "glfw", "glx")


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


# =============================================================================================
# OpenGL context
# =============================================================================================
_GL_OK: str | None = None  # backend that worked in this process


def _gl_help(detail: str) -> str:
    return (
        f"no OpenGL context for offscreen rendering ({detail}). Set MUJOCO_GL to one of: "
        "egl (headless EGL; Debian/Ubuntu packages libegl1 libegl-mesa0 libgl1-mesa-dri for software Mesa), "
        "osmesa (software; package libosmesa6), glfw (needs a display)"
    )


def _gl_candidates() -> list[str]:
    v = (os.environ.get("MUJOCO_GL") or "").strip().lower()
    if v not in _GL_VALID:
        raise GLUnavailableError(_gl_help(f"MUJOCO_GL={v!r} is not a valid choice"))
    if _USER_MUJOCO_GL is None and v == "egl":
        return ["egl", "osmesa"]  # our default: osmesa as fallback
    return [v]


def _egl_probe() -> str | None:
    """Why no EGL device display can be initialised (None: one can), asked with ctypes before
    mujoco.egl commits PyOpenGL to the EGL platform, which would rule the osmesa fallback out."""
    from ctypes import POINTER, byref, c_char_p, c_int, c_uint, c_void_p

    lib = ctypes.util.find_library("EGL")
    if lib is None:
        return "libEGL not found"
    try:
        egl = ctypes.CDLL(lib)
        egl.eglGetProcAddress.restype, egl.eglGetProcAddress.argtypes = c_void_p, [c_char_p]
        q, g = egl.eglGetProcAddress(b"eglQueryDevicesEXT"), egl.eglGetProcAddress(b"eglGetPlatformDisplayEXT")
        if not (q and g):
            return "EGL without the device extensions (EGL_EXT_device_enumeration, EGL_EXT_platform_device)"
        query = ctypes.CFUNCTYPE(c_uint, c_int, POINTER(c_void_p), POINTER(c_int))(q)
        get_display = ctypes.CFUNCTYPE(c_void_p, c_uint, c_void_p, POINTER(c_int))(g)
        egl.eglInitialize.restype, egl.eglInitialize.argtypes = c_uint, [c_void_p, POINTER(c_int), POINTER(c_int)]
        devices, n = (c_void_p * 16)(), c_int(0)
        if not query(16, devices, byref(n)) or n.value == 0:
            return "no EGL device"
        major, minor = c_int(0), c_int(0)
        for i in range(n.value):
            dpy = get_display(0x313F, devices[i], None)  # EGL_PLATFORM_DEVICE_EXT
            if dpy and egl.eglInitialize(dpy, byref(major), byref(minor)):
                return None
        return "cannot initialise an EGL device display"
    except Exception as exc:  # noqa: BLE001 - a broken libEGL: report it
        return f"{type(exc).__name__}: {exc}"


def _context_class(name: str, fallback: bool = False):
    if name == "egl":
        committed = os.environ.get("PYOPENGL_PLATFORM", "").lower() == "egl"
        why = _egl_probe() if fallback and not committed else None
        if why is not None:
            raise ImportError(why)
        if ctypes.util.find_library("EGL") is None:
            raise ImportError("libEGL not found")
        from mujoco.egl import GLContext
    elif name == "osmesa":
        if ctypes.util.find_library("OSMesa") is None:
            raise ImportError("libOSMesa not found")
        from mujoco.osmesa import GLContext
    else:
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise ImportError("no display (DISPLAY and WAYLAND_DISPLAY are not set)")
        from mujoco.glfw import GLContext
    return GLContext


@contextlib.contextmanager
def _gl_context_module(cls):
    """mujoco.Renderer takes its GLContext class from mujoco's gl_context module, chosen when
    mujoco was first imported (often before this module set MUJOCO_GL): swap in ours meanwhile."""
    mod = getattr(sys.modules.get(mujoco.Renderer.__module__), "gl_context", None)
    if mod is None:
        yield
        return
    old = getattr(mod, "GLContext", None)
    mod.GLContext = cls
    try:
        yield
    finally:
        mod.GLContext = old


def make_renderer(model: mujoco.MjModel, width: int, height: int, max_geom: int = 4000) -> mujoco.Renderer:
    """A mujoco.Renderer on the first working backend; GLUnavailableError (one clear line) if none."""
    global _GL_OK
    if not hasattr(mujoco, "Renderer"):
        raise GLUnavailableError(_gl_help("this mujoco build has no Renderer"))
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
    names = [_GL_OK] if _GL_OK else _gl_candidates()
    errors = []
    for name in names:
        try:
            cls = _context_class(name, fallback=len(names) > 1)
            with _gl_context_module(cls), warnings.catch_warnings():
                warnings.simplefilter("ignore")  # glfw warns on stderr before failing: one message is ours
                # MuJoCo's own fonts are unused: the smallest scale (the default 150 costs 0.6 s)
                r = mujoco.Renderer(
                    model, height, width, max_geom=max_geom, font_scale=mujoco.mjtFontScale.mjFONTSCALE_50
                )
        except Exception as exc:  # noqa: BLE001 - any failure here means: no usable context
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            errors.append(f"MUJOCO_GL={name}: {msg}")
            continue
        _GL_OK = name
        return r
    raise GLUnavailableError(_gl_help("; ".join(errors)))


def check_gl() -> str:
    """Create (and free) a tiny context; returns the backend name or raises GLUnavailableError."""
    from deltaftc.sim.plant import load_model

    r = make_renderer(load_model("ideal"), 16, 16)
    r.close()
    return str(_GL_OK)


# =============================================================================================
# Text overlay: a glyph atlas (PIL + matplotlib's DejaVu Sans Mono, rasterised once per size)
# composed with numpy, so the per-frame cost is a few small array copies
# =============================================================================================
EXTRA_GLYPHS = "\u25a0\u25a1\u2014\u00d7"  # black and white squares, em dash, multiplication sign


class _Font:
    def __init__(self, px: int, bold: bool = False):
        from PIL import Image, ImageDraw, ImageFont

        name = "DejaVuSansMono-Bold.ttf" if bold else "DejaVuSansMono.ttf"
        try:
            import matplotlib

            font = ImageFont.truetype(str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / name), px)
        except Exception:  # noqa: BLE001 - PIL's own font
            font = ImageFont.load_default(px)
        self.adv = max(1, int(round(font.getlength("M"))))
        asc, desc = font.getmetrics()
        self.h = asc + desc
        self.glyphs: dict[str, np.ndarray] = {}
        for c in [*map(chr, range(32, 127)), *EXTRA_GLYPHS]:
            img = Image.new("L", (self.adv, self.h), 0)
            ImageDraw.Draw(img).text((0, 0), c, font=font, fill=255)
            self.glyphs[c] = np.asarray(img)
        self._blank = self.glyphs[" "]

    def mask(self, text: str) -> np.ndarray:
        """Coverage (h, adv * len(text)) uint8 of a one-line ASCII string."""
        g = self.glyphs
        return np.hstack([g.get(c, self._blank) for c in text]) if text else self._blank[:, :0]


@functools.lru_cache(maxsize=16)
def _font(px: int, bold: bool) -> _Font:
    return _Font(px, bold)


class _Text:
    """Text boxes blended into frames: translucent dark box, coloured lines."""

    def __init__(self, height: int, scale: float = 1.0):
        px = max(9, round(height / 30 * scale))
        self.regular, self.bold = _font(px, False), _font(px, True)
        self.pad = max(2, px // 3)
        self.gap = max(1, px // 6)
        self._cache: dict[tuple, tuple[int, int, np.ndarray, np.ndarray]] = {}

    def draw(
        self,
        frame: np.ndarray,
        lines: Sequence[tuple[str, tuple[int, int, int], bool]],
        x: int,
        y: int,
        alpha: float = 0.6,
    ) -> None:
        """Lines (text, rgb, bold) in a box with its top-left corner at (x, y); negative x / y
        count from the right / bottom edge."""
        W, H, A, AC = self._layer(tuple(lines))
        fh, fw = frame.shape[:2]
        x = fw - W + x + 1 if x < 0 else x
        y = fh - H + y + 1 if y < 0 else y
        x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + W, fw), min(y + H, fh)
        if x1 <= x0 or y1 <= y0:
            return
        sl = slice(y0 - y, y1 - y), slice(x0 - x, x1 - x)
        reg = frame[y0:y1, x0:x1].astype(np.float32)
        if alpha:
            reg *= np.float32(1.0 - alpha)
            reg += np.float32(alpha * 15.0)
        reg *= A[sl]
        reg += AC[sl]
        frame[y0:y1, x0:x1] = reg.astype(np.uint8)

    def _layer(self, lines: tuple[tuple[str, tuple[int, int, int], bool], ...]):
        """(W, H, 1 - coverage (H, W, 1), coverage * colour (H, W, 3)) of a text box, float32;
        cached, so a static box (legend, controller name) costs two array operations a frame."""
        hit = self._cache.get(lines)
        if hit is not None:
            return hit
        masks = [((self.bold if b else self.regular).mask(t), rgb) for t, rgb, b in lines]
        lh = self.regular.h + self.gap
        W = max(m.shape[1] for m, _ in masks) + 2 * self.pad
        H = len(masks) * lh - self.gap + 2 * self.pad
        A = np.zeros((H, W, 1), np.float32)
        AC = np.zeros((H, W, 3), np.float32)
        for i, (m, rgb) in enumerate(masks):
            ty, tx = self.pad + i * lh, self.pad
            a = m[:, :, None].astype(np.float32) * np.float32(1 / 255)
            A[ty : ty + m.shape[0], tx : tx + m.shape[1]] = a
            AC[ty : ty + m.shape[0], tx : tx + m.shape[1]] = a * np.asarray(rgb, np.float32)
        A = 1.0 - A
        if len(self._cache) >= 64:
            self._cache.clear()
        self._cache[lines] = out = (W, H, A, AC)
        return out


def _rgb(c: Sequence[float]) -> tuple[int, int, int]:
    return (int(255 * c[0]), int(255 * c[1]), int(255 * c[2]))


# =============================================================================================
# Timeline
# =============================================================================================
def frame_times(duration: float, fps: float, slowmo: tuple[float, float, float] | None = None) -> np.ndarray:
    """Simulation time of each video frame: t = j / fps, with [T0, T1] stretched by the factor.

    The video lasts duration (+ (T1 - T0)(factor - 1) with slow motion); round(that * fps) frames.
    """
    vid = duration
    if slowmo is not None:
        t0, t1, f = slowmo
        vid = duration + (t1 - t0) * (f - 1.0)
    n = max(1, int(round(vid * fps)))
    tau = np.arange(n) / float(fps)
    if slowmo is None:
        return tau
    t0, t1, f = slowmo
    t_end = t0 + (t1 - t0) * f
    return np.where(tau < t0, tau, np.where(tau < t_end, t0 + (tau - t0) / f, tau - (t1 - t0) * (f - 1.0)))


def parse_slowmo(text: str) -> tuple[float, float, float]:
    parts = text.split(":")
    try:
        t0, t1, f = (float(p) for p in parts)
    except ValueError:
        raise ConfigError(f"--slowmo: expected T0:T1:factor (e.g. 1.4:2.0:4), got {text!r}") from None
    if not (0 <= t0 < t1 and math.isfinite(t1)):
        raise ConfigError(f"--slowmo: need 0 <= T0 < T1, got T0={t0:g}, T1={t1:g}")
    if not (0.01 <= f <= 100):
        raise ConfigError(f"--slowmo: factor must be in [0.01, 100], got {f:g}")
    return t0, t1, f


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(p) for p in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--size: expected WxH in pixels (e.g. 640x480), got {text!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096) or w % 2 or h % 2:
        raise ConfigError(f"--size: width and height must be even numbers in [16, 4096] (H.264 yuv420p), got {text!r}")
    return w, h


# =============================================================================================
# Scene
# =============================================================================================
def _obstacle_shapes(sc: Any) -> tuple[list[Any], float | None]:
    """(shapes, z0) of an obstacle scenario, else ([], None): ("circle", center, radius) and
    ("polygon", vertices), from deltaftc.scenario.planning objects or their to_dict() form."""
    info = getattr(sc, "trajectory_info", None) or {}
    obs = info.get("obstacles") or []
    z0 = info.get("z0")
    if z0 is None and getattr(sc, "traj_points", None) is not None and len(sc.traj_points):
        z0 = float(np.asarray(sc.traj_points)[0, 2])
    out: list[Any] = []
    for ob in obs:
        d = ob if isinstance(ob, dict) else {k: getattr(ob, k, None) for k in ("center", "radius", "vertices")}
        if d.get("radius") is not None and d.get("center") is not None:
            out.append(("circle", np.asarray(d["center"], float)[:2], float(d["radius"])))
        elif d.get("vertices") is not None:
            out.append(("polygon", np.asarray(d["vertices"], float)[:, :2]))
    return out, (float(z0) if z0 is not None else None)


def simplify_polyline(p: np.ndarray, tol: float) -> np.ndarray:
    """Indices of a Ramer-Douglas-Peucker simplification of the polyline p (n, 3): every point
    between two kept neighbours lies within tol of their chord.  Always keeps 0 and n - 1."""
    n = len(p)
    if n <= 2:
        return np.arange(n)
    keep = np.zeros(n, bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = p[i], p[j]
        ab = b - a
        L2 = float(ab @ ab)
        q = p[i + 1 : j] - a
        if L2 > 0:
            s = np.clip(q @ ab / L2, 0.0, 1.0)
            d2 = np.einsum("ij,ij->i", q - s[:, None] * ab, q - s[:, None] * ab)
        else:
            d2 = np.einsum("ij,ij->i", q, q)
        m = int(np.argmax(d2))
        if d2[m] > tol * tol:
            km = i + 1 + m
            keep[km] = True
            stack += [(i, km), (km, j)]
    return np.flatnonzero(keep)


def _init_geom(g, type_, size, pos, mat, rgba) -> None:
    mujoco.mjv_initGeom(
        g,
        type_,
        np.asarray(size, float),
        np.asarray(pos, float),
        np.asarray(mat, float).ravel(),
        np.asarray(rgba, np.float32),
    )
    g.category = mujoco.mjtCatBit.mjCAT_DECOR


_EYE = np.eye(3).ravel()
_Z3 = np.zeros(3)


def _line(g, a, b, rgba, width: float) -> None:
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, _Z3, _Z3, _EYE, rgba)
    g.category = mujoco.mjtCatBit.mjCAT_DECOR
    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width, a, b)


_TRAIL_RGBA = np.asarray(COLOR_TRAIL, np.float32)


def _rotz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def geoms_needed(r: EpisodeResult, sc: Any = None, simplified: tuple[np.ndarray, np.ndarray] | None = None) -> int:
    """Scene slots the user geoms of one episode's frames take (path, trail, obstacles, shadow)."""
    path, trail = simplified or (simplify_polyline(r["p_d"], PATH_TOLERANCE), simplify_polyline(r["p"], PATH_TOLERANCE))
    shapes, _ = _obstacle_shapes(sc)
    obst = sum(2 * len(x[1]) if x[0] == "polygon" else 1 for x in shapes)
    return len(path) + len(trail) + obst + 12 * len(sensor_channels(r)) + 8


class Stage:
    """What the episodes of one render job share: the MuJoCo model, an MjData, one
    mujoco.Renderer (one GL context: creating one costs ~0.6 s on llvmpipe), the camera and the
    background plate.

    Cost on llvmpipe: the floor and the sky are static for a fixed camera, so (without real
    shadows) they are rendered once into the *plate*; each frame renders only the robot and the
    decorations over MuJoCo's black clear colour, and the plate fills the black pixels (every lit
    surface has ambient light, so it is never exactly black).
    """

    def __init__(
        self,
        plant: str,
        settings: RenderSettings,
        p_ref: np.ndarray,
        max_geom: int = 4000,
        keep_visible: Sequence[int] = (),
    ):
        """keep_visible: slider channels (faulty encoders) the ``auto`` camera must not have
        behind the base."""
        from deltaftc.sim.plant import load_model

        self.s = s = settings
        self.model = m = load_model(plant)
        self.plant = plant
        m.vis.quality.shadowsize = int(s.shadowsize) if s.shadows else 64
        m.vis.quality.offsamples = int(s.offsamples)
        # an offscreen buffer of exactly the frame size: the model's 1920x1080 doubles the cost
        m.vis.global_.offwidth, m.vis.global_.offheight = s.width, s.height
        self.data = mujoco.MjData(m)
        self.camera = self._camera(s.camera, np.asarray(p_ref, float), set(keep_visible))
        self.renderer = make_renderer(m, s.width, s.height, max_geom=m.ngeom + m.nsite + max_geom)
        scn = self.renderer.scene
        self.geoms = scn.geoms
        F = mujoco.mjtRndFlag
        self.use_plate = s.plate and not (s.shadows or s.reflection)
        scn.flags[F.mjRND_SHADOW] = bool(s.shadows)
        scn.flags[F.mjRND_REFLECTION] = bool(s.reflection)
        scn.flags[F.mjRND_SKYBOX] = not self.use_plate
        self.opt = mujoco.MjvOption()
        if self.use_plate:
            self.opt.geomgroup[0] = 0  # the floor is in the plate
        fl = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self.floor_z = float(m.geom_pos[fl][2]) if fl >= 0 else None
        self.platform_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "platform")
        mujoco.mj_forward(m, self.data)
        self.update()
        self.n_model = int(scn.ngeom)  # the model's geoms come first; user geoms after them
        self.owner: Any = None  # the EpisodeView whose user geoms fill the slots after n_model
        self.plate = self.floor_xy = None
        self.proj = self._projection()
        if self.use_plate:
            self._render_plate()

    def _auto_azimuth(self, keep_visible: set[int]) -> float:
        """125 deg (the front-right view), or that view turned by 120 deg steps so that the
        slider farthest from the camera, hidden behind the base, is none of keep_visible."""
        m = self.model
        xy = {}
        for c in (1, 2, 3):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"slider{c}")
            if b >= 0:
                xy[c] = np.asarray(m.body_pos[b][:2], float)  # top-level bodies: home position
        for az in (125.0, 245.0, 5.0):
            if not keep_visible or not xy:
                return az
            f = np.array([math.cos(math.radians(az)), math.sin(math.radians(az))])
            back = max(xy, key=lambda c: float(xy[c] @ f))
            if back not in keep_visible:
                return az
        return 125.0

    def _camera(self, name: str, p_ref: np.ndarray, keep_visible: set[int] | None = None):
        m = self.model
        if name in FREE_CAMERAS:
            cam = mujoco.MjvCamera()
            mujoco.mjv_defaultFreeCamera(m, cam)
            z0 = float(p_ref[0][2])
            if name == "auto":  # the whole robot and its working plane, from the front-right
                cam.lookat[:] = (0.0, 0.0, 0.6 * z0)
                cam.distance, cam.elevation = 0.95, -28.0
                cam.azimuth = self._auto_azimuth(keep_visible or set())
            elif name == "closeup":  # the working plane: path, trail and platform
                c = np.nanmean(p_ref, axis=0)
                cam.lookat[:] = (c[0], c[1], z0 + 0.02)
                cam.distance, cam.azimuth, cam.elevation = 0.5, 125.0, -35.0
            return cam
        cid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if cid < 0:
            raise ConfigError(f"--camera: unknown camera {name!r} (expected one of {camera_names(m)})")
        return cid

    def update(self) -> None:
        self.renderer.update_scene(self.data, camera=self.camera, scene_option=self.opt)

    def _render_plate(self) -> None:
        """Floor and sky alone (no robot), once: the background of every frame."""
        scn = self.renderer.scene
        opt = mujoco.MjvOption()
        for i in range(len(opt.geomgroup)):
            opt.geomgroup[i] = 1 if i == 0 else 0
        for i in range(len(opt.sitegroup)):
            opt.sitegroup[i] = 0
        self.renderer.update_scene(self.data, camera=self.camera, scene_option=opt)
        scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = True
        self.plate = self.renderer.render().copy()
        self.plate_v = self.plate.reshape(-1).view("V3").reshape(self.plate.shape[:2])
        scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        h, w = self.plate.shape[:2]
        self.u32 = np.empty(h * w, np.uint32)
        self.mb = np.empty((h, w), bool)
        if self.floor_z is not None:
            self.floor_xy = self._floor_coordinates(h, w)
        self.owner = None  # the plate's update_scene dropped the user geoms' slots count

    def _projection(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """Camera (pos, right, up, forward, focal length in px) of the last update_scene."""
        cam = self.renderer.scene.camera[0]
        pos = np.array(cam.pos, float)
        fwd = np.array(cam.forward, float)
        up = np.array(cam.up, float)
        right = np.cross(fwd, up)
        # MuJoCo's frustum: top/bottom at the near plane give the vertical field of view
        f = (self.s.height / 2) * cam.frustum_near / (0.5 * (cam.frustum_top - cam.frustum_bottom))
        return pos, right, up, fwd, float(f)

    def project(self, P: np.ndarray) -> np.ndarray:
        """Pixel coordinates (u right, v down) of world points P (n, 3)."""
        pos, right, up, fwd, f = self.proj
        d = np.atleast_2d(P) - pos
        z = d @ fwd
        return np.c_[self.s.width / 2 + f * (d @ right) / z, self.s.height / 2 - f * (d @ up) / z]

    def _floor_coordinates(self, h: int, w: int) -> np.ndarray:
        """World (x, y) on the floor plane seen through each pixel (far away: 1e9)."""
        pos, right, up, fwd, f = self.proj
        u = ((np.arange(w) + 0.5 - w / 2) / f).astype(np.float32)
        v = ((np.arange(h) + 0.5 - h / 2) / f).astype(np.float32)
        dirs = (fwd + u[None, :, None] * right - v[:, None, None] * up).astype(np.float32)
        dz = dirs[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(dz < -1e-9, (self.floor_z - pos[2]) / dz, np.inf)
        xy = pos[None, None, :2] + t[..., None] * dirs[..., :2]
        return np.where(np.isfinite(xy), xy, 1e9).astype(np.float32)

    def close(self) -> None:
        self.renderer.close()


def _story_lines(story: SensorStory, k: int, t: float) -> list[tuple[str, tuple[int, int, int], bool]]:
    """The overlay's sensor lines at step k (time t): one per story item, plus raw/used vs true."""
    out = []
    dropped = story.t_camera_drop is not None and t >= story.t_camera_drop - 1e-9
    for it in story.items:
        s = story.state(it, t)
        if it.component == "encoder":
            name = f"encoder {it.channel}"
        else:
            name = "camera" + (f" {'xyz'[it.channel - 1]}" if it.channel and 1 <= it.channel <= 3 else "")
        if s == "ok":
            out.append((f"{name}: ok", (150, 215, 150), False))
            continue
        if s == "active":
            out.append((f"{name}: {it.kind} since {it.onset:.3f} s, undiagnosed", _rgb(COLOR_SENSOR), True))
        else:
            t_d = it.t_detect if it.t_detect is not None else it.t_channel
            what = "FALSE ALARM" if it.onset is None else "DETECTED"
            if it.component == "camera":
                how = "dropped"
            elif not it.accommodated:
                how = "raw reading kept"
            elif dropped:
                how = "dead-reckoned"  # reconstructed from the observer velocity: no camera left
            else:
                how = "reconstructed"  # from the camera through the kinematics
            out.append((f"{name}: {what} {t_d:.3f} s, {how}", _rgb(COLOR_SENSOR_DIAGNOSED), True))
        if it.component == "encoder" and story.series is not None:
            q, qm, qu = (float(x[k, it.channel - 1]) for x in story.series)
            raw = "no sample" if math.isnan(qm) else f"{_mm(qm - q)} mm"
            out.append((f"  vs true: raw {raw}, used {_mm(qu - q)} mm", (225, 225, 225), False))
    return out


def _mm(x: float) -> str:
    """Metres as signed millimetres, 2 decimals, no "-0.00"."""
    v = round(x * 1e3, 2) + 0.0
    return f"{v:+6.2f}"


class EpisodeView:
    """Renders frames of one episode on a Stage: the MjData is set to the recorded qpos
    (mj_forward), the scene gets the decorations and the frame the overlay.

    User geoms: the desired path and the obstacles are laid out in the scene slots after the
    model's geoms, which mjv_updateScene leaves alone, so they are written only when this view
    takes the stage over from another; the trail (a prefix of one simplified polyline) grows
    by the segments that are new since the last frame.
    """

    def __init__(
        self, result: EpisodeResult, sc: Any = None, settings: RenderSettings | None = None, stage: Stage | None = None
    ):
        if result.n == 0:
            raise ConfigError(f"episode {result.controller!r} has no recorded steps")
        self.r = r = result
        self.s = s = settings or RenderSettings()
        self.sc = sc
        self.path_idx = simplify_polyline(r["p_d"], PATH_TOLERANCE)
        self.trail_idx = simplify_polyline(r["p"], PATH_TOLERANCE)
        shapes, self.z0 = _obstacle_shapes(sc)
        self.shapes = shapes if self.z0 is not None else []
        self.own_stage = stage is None
        self.sensors = SensorStory(r)
        enc = sensor_channels(r)
        if stage is None:
            need = geoms_needed(r, sc, (self.path_idx, self.trail_idx))
            stage = Stage(r.plant, s, r["p_d"], max_geom=need, keep_visible=sorted(enc))
        elif stage.plant != r.plant:
            raise ValueError(f"episode {r.controller!r} ran on plant {r.plant!r}, the stage has {stage.plant!r}")
        self.stage = st = stage
        m = st.model
        gid = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
        chans = [c for c in r.faulty_channels if 1 <= c <= 3]
        self.hl_full = {gid(f"slider{c}") for c in chans} - {-1}
        self.hl_tint = {gid(f"rail{c}") for c in chans} - {-1}
        self.enc_geom = {c: g for c in enc if (g := gid(f"slider{c}")) >= 0}  # faulty encoders' sliders
        self.act_onset = r.actuator_fault_time
        self.px = s.height / 480.0
        self.static_end = self.trail_start = st.n_model
        self.trail_done = 0
        self._err = np.linalg.norm(r["p"] - r["p_d"], axis=1)
        self.text = _Text(s.height) if s.overlay else None
        self.legend_text = _Text(s.height, scale=0.8) if s.overlay and s.decorations else None
        self.diag_text = _Text(s.height, scale=0.8) if s.overlay and self.sensors else None
        self.inset = _Inset(self) if s.overlay and s.decorations and s.inset else None

    # -- user geoms ----------------------------------------------------------------------------
    def _alloc(self) -> Any:
        i = self.static_end
        if i >= self.stage.renderer.scene.maxgeom - 4:
            return None
        self.static_end += 1
        return self.stage.geoms[i]

    def _layout_static(self) -> None:
        """Desired path and obstacles in the slots after the model's geoms."""
        self.static_end = self.stage.n_model
        pd = self.r["p_d"]
        w = PATH_WIDTH * self.px
        rgba = np.asarray(COLOR_PATH, np.float32)
        for a, b in zip(self.path_idx[:-1], self.path_idx[1:], strict=True):
            g = self._alloc()
            if g is None:
                break
            _line(g, pd[a], pd[b], rgba, w)
        self._layout_obstacles()
        self.trail_start = self.static_end
        self.trail_done = 0

    def _layout_obstacles(self) -> None:
        if not self.shapes:
            return
        h = (OBSTACLE_DEPTH - OBSTACLE_GAP) / 2
        z0 = self.z0 - OBSTACLE_GAP - h  # the prisms' mid-plane
        edge_rgba = np.asarray((*COLOR_OBSTACLE[:3], 1.0), np.float32)
        for sh in self.shapes:
            if sh[0] == "circle":
                c, rad = sh[1], sh[2]
                g = self._alloc()
                if g is None:
                    return
                _init_geom(g, mujoco.mjtGeom.mjGEOM_CYLINDER, (rad, h, 0), (c[0], c[1], z0), _EYE, COLOR_OBSTACLE)
            else:
                v = sh[1]
                ring = np.vstack([v, v[:1]])
                for a, b in zip(ring[:-1], ring[1:], strict=True):
                    d = b - a
                    L = float(np.hypot(d[0], d[1]))
                    if L == 0:
                        continue
                    g = self._alloc()
                    if g is None:
                        return
                    mid = (a + b) / 2
                    rot = _rotz(math.atan2(d[1], d[0]))
                    _init_geom(
                        g, mujoco.mjtGeom.mjGEOM_BOX, (L / 2, 0.001, h), (mid[0], mid[1], z0), rot, COLOR_OBSTACLE
                    )
                zz = z0 + h  # the top edges (a cylinder's shading shows its own)
                for a, b in zip(ring[:-1], ring[1:], strict=True):
                    g = self._alloc()
                    if g is None:
                        return
                    _line(g, np.array([a[0], a[1], zz]), np.array([b[0], b[1], zz]), edge_rgba, 1.5 * self.px)

    def _trail(self, k: int) -> None:
        """Segments of the simplified trail up to step k (kept from frame to frame), a head
        segment to step k, and (without a plate) a blob shadow geom; sets scene.ngeom."""
        st = self.stage
        p = self.r["p"]
        idx = self.trail_idx
        scn = st.renderer.scene
        nfix = int(np.searchsorted(idx, k, side="right")) - 1  # kept vertices <= k: idx[0..nfix]
        nfix = max(0, min(nfix, scn.maxgeom - 3 - self.trail_start))
        if nfix < self.trail_done:
            self.trail_done = nfix
        w = TRAIL_WIDTH * self.px
        rgba = _TRAIL_RGBA
        for j in range(self.trail_done, nfix):
            _line(st.geoms[self.trail_start + j], p[idx[j]], p[idx[j + 1]], rgba, w)
        self.trail_done = nfix
        n = self.trail_start + nfix
        if idx[nfix] != k:
            _line(st.geoms[n], p[idx[nfix]], p[k], rgba, w)
            n += 1
        if not st.use_plate and st.floor_z is not None:
            c = st.data.xpos[st.platform_body]
            pos = (c[0], c[1], st.floor_z + 0.001)
            _init_geom(st.geoms[n], mujoco.mjtGeom.mjGEOM_CYLINDER, (SHADOW_SIGMA, 0.0005, 0), pos, _EYE, COLOR_SHADOW)
            n += 1
        scn.ngeom = n

    def _highlight(self, state: str) -> None:
        if state not in ("active", "detected") or not (self.hl_full or self.hl_tint):
            return
        col = np.asarray(COLOR_FAULT if state == "active" else COLOR_DETECTED, np.float32)
        geom_t = mujoco.mjtObj.mjOBJ_GEOM
        geoms = self.stage.geoms
        for i in range(self.stage.n_model):
            g = geoms[i]
            if g.objtype != geom_t:
                continue
            if g.objid in self.hl_full:
                g.rgba[:] = col
                g.emission = HIGHLIGHT_EMISSION
            elif g.objid in self.hl_tint:
                g.rgba[:3] = RAIL_TINT * col[:3] + (1 - RAIL_TINT) * g.rgba[:3]
                g.emission = 0.3

    _BOX_EDGES = tuple(
        (a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1
    )  # the 12 edges of a box whose corners are numbered by their (x, y, z) sign bits

    def _sensor_boxes(self, t: float) -> None:
        """A wire box around each faulty encoder's slider (after the geoms _trail laid out):
        magenta while its fault is active and undiagnosed, green once diagnosed."""
        st = self.stage
        scn = st.renderer.scene
        n = int(scn.ngeom)
        w = SENSOR_BOX_WIDTH * self.px
        signs = np.array([[(i >> j & 1) * 2 - 1 for j in range(3)] for i in range(8)], float)
        for c, state in self.sensors.channel_states(t).items():
            g = self.enc_geom.get(c)
            if g is None or n + 12 > scn.maxgeom:
                continue
            aabb = st.model.geom_aabb[g]
            local = aabb[:3] + signs * (aabb[3:] + SENSOR_BOX_MARGIN)
            corners = st.data.geom_xpos[g] + local @ st.data.geom_xmat[g].reshape(3, 3).T
            rgba = self._sensor_rgba[state]
            for a, b in self._BOX_EDGES:
                _line(st.geoms[n], corners[a], corners[b], rgba, w)
                n += 1
        scn.ngeom = n

    _sensor_rgba = {
        "active": np.asarray(COLOR_SENSOR, np.float32),
        "diagnosed": np.asarray(COLOR_SENSOR_DIAGNOSED, np.float32),
    }

    # -- frames --------------------------------------------------------------------------------
    def fault_state(self, t: float) -> str:
        """'none' (no fault in the scenario), 'healthy', 'active' or 'detected' at time t."""
        r = self.r
        if self.act_onset is None or not r.faulty_channels:
            return "none"
        if t < self.act_onset - 1e-9:
            return "healthy"
        if r.t_detect is not None and t >= r.t_detect - 1e-9:
            return "detected"
        return "active"

    def step_index(self, t: float) -> int:
        """Nearest recorded control step to time t (clamped to the record)."""
        return int(min(max(round(t / self.r.dt), 0), self.r.n - 1))

    def render(self, k: int, t: float | None = None) -> np.ndarray:
        """The RGB frame (H, W, 3) uint8 of control step k, as it goes to the encoder.

        t: the frame's time, when it is past the record (diverged episode: the last state is held)."""
        s, st = self.s, self.stage
        k = int(min(max(k, 0), self.r.n - 1))
        tk = float(self.r.t[k])
        t = tk if t is None else max(float(t), tk)
        st.data.qpos[:] = self.r.qpos[k]
        mujoco.mj_forward(st.model, st.data)
        st.update()
        state = self.fault_state(tk)
        if s.decorations:
            if st.owner is not self:
                self._layout_static()
                st.owner = self
            self._highlight(state)
            self._trail(k)
            if self.enc_geom:
                self._sensor_boxes(tk)
        else:
            st.owner = None
        h, w = s.height, s.width
        buf = np.empty(h * w * 3 + 1, np.uint8)  # one spare byte: see _composite
        frame = st.renderer.render(out=buf[:-1].reshape(h, w, 3))
        if st.plate is not None:
            self._composite(buf, frame)
        if s.overlay:
            self._overlay(frame, k, t, state)
        return frame

    def _composite(self, buf: np.ndarray, f: np.ndarray) -> None:
        """Fill the black (background) pixels of frame f from the plate, with the platform's blob
        shadow.  The black test reads each pixel as an unaligned little-endian uint32 (stride 3
        bytes, hence the spare byte at the end of buf) masked to its 3 bytes."""
        st = self.stage
        h, w = f.shape[:2]
        u = np.ndarray((h * w,), "<u4", buffer=buf, strides=(3,))
        np.bitwise_and(u, 0xFFFFFF, out=st.u32)
        np.equal(st.u32, 0, out=st.mb.reshape(-1))
        # whole pixels as 3-byte void scalars: one masked copy per pixel, not per channel
        np.copyto(f.reshape(-1).view("V3").reshape(h, w), st.plate_v, where=st.mb)
        if self.s.decorations and st.floor_xy is not None:
            self._blob(f, st.mb[:, :, None])

    def _blob(self, f: np.ndarray, mask3: np.ndarray) -> None:
        """A soft shadow on the floor below the platform (where the floor is visible)."""
        st = self.stage
        c = st.data.xpos[st.platform_body]
        R = 2.5 * SHADOW_SIGMA
        ang = np.linspace(0, 2 * np.pi, 9)
        ring = np.c_[c[0] + R * np.cos(ang), c[1] + R * np.sin(ang), np.full(9, st.floor_z)]
        uv = st.project(ring)
        h, w = f.shape[:2]
        u0, v0 = np.floor(uv.min(axis=0)).astype(int)
        u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + 1
        u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
        if u1 <= u0 or v1 <= v0:
            return
        xy = st.floor_xy[v0:v1, u0:u1]
        d2 = (xy[..., 0] - c[0]) ** 2 + (xy[..., 1] - c[1]) ** 2
        shade = 1.0 - SHADOW_STRENGTH * np.exp(-d2 / (SHADOW_SIGMA**2))
        dark = (st.plate[v0:v1, u0:u1] * shade[..., None]).astype(np.uint8)
        np.copyto(f[v0:v1, u0:u1], dark, where=mask3[v0:v1, u0:u1])

    def sensor_lines(self, k: int, t: float) -> list[tuple[str, tuple[int, int, int], bool]]:
        """The overlay's sensor lines (text, colour, bold) at step k, time t."""
        return _story_lines(self.sensors, k, t)

    def status_line(self, t: float, state: str, compact: bool = False) -> tuple[str, tuple[int, int, int]]:
        """The actuator-fault status; compact: the shorter form of the diagnosis box
        ("actuator: ..." beside the sensor lines)."""
        r = self.r
        ch = ",".join(str(c) for c in r.faulty_channels)
        noun = "slider" if len(r.faulty_channels) == 1 else "sliders"
        pre = "actuator: " if compact else ""
        if state == "none":
            if r.t_detect is not None and t >= r.t_detect:
                return f"{pre}no fault - false alarm at {r.t_detect:.3f} s", (255, 200, 90)
            return f"{pre}no fault", (200, 200, 200)
        if state == "healthy":
            if r.t_detect is not None and t >= r.t_detect:
                return f"{pre}healthy - false alarm at {r.t_detect:.3f} s", (255, 200, 90)
            return f"{pre}healthy", (120, 230, 120)
        if state == "active":
            if compact:
                return f"actuator {ch}: FAULT ACTIVE since {self.act_onset:.3f} s", _rgb(COLOR_FAULT)
            return f"FAULT ACTIVE ({noun} {ch}) since {self.act_onset:.3f} s", _rgb(COLOR_FAULT)
        first = [c for tt, c in r.alarms if abs(tt - r.t_detect) < 1e-9]  # the residual(s) that alarmed
        if compact:
            dec = [e["channel"] for e in r.events if e.get("class") == "actuator" and abs(e["t"] - r.t_detect) < 1e-9]
            where = ",".join(str(c) for c in (dec or first or r.faulty_channels))
            return f"actuator {where}: DETECTED {r.t_detect:.3f} s", (255, 90, 80)
        where = f"alarm: slider {','.join(str(c) for c in first)}" if first else f"{noun} {ch}"
        return f"fault DETECTED at {r.t_detect:.3f} s ({where})", (255, 90, 80)

    def _overlay(self, frame: np.ndarray, k: int, t: float, state: str) -> None:
        r, s = self.r, self.s
        head = r.controller
        if r.status != "ok" and k == r.n - 1:
            head += f"  DIVERGED at {float(r.t[-1]) + r.dt:.3f} s"
        tline = f"t = {t:6.3f} s"
        sm = s.slowmo
        if sm is not None and sm[0] <= t < sm[1] and sm[2] != 1:
            tline += f"   slow motion \u00d7{sm[2]:g}" if sm[2] > 1 else f"   fast \u00d7{1 / sm[2]:g}"
        st, col = self.status_line(t, state)
        status = (st, col, state in ("active", "detected"))
        err = (f"tracking error {self._err[k] * 1e3:7.3f} mm", (235, 235, 235), False)
        lines = [(head, (255, 255, 255), True), (tline, (235, 235, 235), False)]
        m = max(3, int(6 * self.px))
        if not self.sensors:
            self.text.draw(frame, [*lines, status, err], m, m)
        else:  # the diagnosis (actuator and sensor lines) in a smaller box, top right
            lines.append(err)
            self.text.draw(frame, lines, m, m)
            diag = [
                (*self.status_line(t, state, compact=True), status[2]),
                *self.sensor_lines(k, float(r.t[k])),
            ]
            w0, h0 = self.text._layer(tuple(lines))[:2]
            w1 = self.diag_text._layer(tuple(diag))[0]
            if w0 + w1 + 3 * m <= s.width:
                self.diag_text.draw(frame, diag, -m, m)
            else:  # a narrow frame: below the first box
                self.diag_text.draw(frame, diag, m, m + h0 + max(1, m // 2))
        if self.legend_text is not None:
            self.legend_text.draw(frame, self._legend_lines(), m, -m, alpha=0.45)
        if self.inset is not None:
            self.inset.draw(frame, k, m)

    def _legend_lines(self) -> list[tuple[str, tuple[int, int, int], bool]]:
        lines = [
            ("\u2014 desired path", _rgb(COLOR_PATH), False),
            ("\u2014 end-effector trail", _rgb(COLOR_TRAIL), False),
        ]
        if self.hl_full:
            lines.append(("\u25a0 faulty actuator: fault active", _rgb(COLOR_FAULT), False))
            if self.r.t_detect is not None:
                lines.append(("\u25a0 faulty actuator: detected", _rgb(COLOR_DETECTED), False))
        enc = [x for x in self.sensors.items if x.component == "encoder" and x.channel in self.enc_geom]
        if any(x.onset is not None and (x.t_detect is None or x.t_detect > x.onset) for x in enc):
            lines.append(("\u25a1 faulty encoder: undiagnosed", _rgb(COLOR_SENSOR), False))
        diag = [x for x in enc if x.t_detect is not None or x.t_channel is not None]
        if diag:
            what = "reconstructed" if any(x.accommodated for x in diag) else "diagnosed"
            lines.append((f"\u25a1 faulty encoder: {what}", _rgb(COLOR_SENSOR_DIAGNOSED), False))
        if self.shapes:
            lines.append(("\u25a0 obstacle", _rgb(COLOR_OBSTACLE), False))
        return lines

    def close(self) -> None:
        if self.own_stage:
            self.stage.close()


class _Inset:
    """A top view of the working plane in the bottom-right corner: obstacles, desired path, the
    trail up to the current step and the current (orange) and desired (white ring) positions,
    oriented like the 3D camera (its horizontal right is the inset's right).  Drawn with PIL at
    2x and reduced (anti-aliasing): colour on black plus a coverage mask, so that the reduced
    colour is premultiplied; the path and obstacles once, the trail incrementally."""

    SS = 2  # supersampling
    BOX_ALPHA = 0.45  # the translucent dark box behind the drawing

    def __init__(self, view: EpisodeView):
        from PIL import Image, ImageDraw

        self._Image, self._Draw = Image, ImageDraw
        self.v = v = view
        s, r = v.s, v.r
        self.w, self.h = max(48, round(0.3 * s.width)) // 2 * 2, max(36, round(0.3 * s.height)) // 2 * 2
        _, right, *_ = v.stage.proj
        rh = np.asarray(right[:2], float)
        rh = rh / np.linalg.norm(rh) if np.linalg.norm(rh) > 0.1 else np.array([1.0, 0.0])
        self.R = np.array([rh, [-rh[1], rh[0]]])  # rows: inset right, inset up (away from the camera)
        pts = [r["p_d"][:, :2]]
        for sh in v.shapes:
            if sh[0] == "circle":
                pts.append(sh[1] + sh[2] * np.array([[1, 1], [-1, -1], [1, -1], [-1, 1]]))
            else:
                pts.append(sh[1])
        uv = np.vstack(pts) @ self.R.T
        lo, hi = uv.min(axis=0), uv.max(axis=0)
        self.title_h = v.legend_text.regular.h + 2
        pad = 6 * v.px
        span = np.maximum(hi - lo, 1e-3)
        self.scale = min((self.w - 2 * pad) / span[0], (self.h - 2 * pad - self.title_h) / span[1])
        self.c_uv = (lo + hi) / 2
        self.c_px = np.array([self.w / 2, self.title_h + (self.h - self.title_h) / 2])
        S = self.SS
        self.lw_path = max(S, round(1.5 * v.px * S))  # at least 1 px, and 1.5 px for the trail
        self.lw_trail = max(round(1.5 * S), round(2.0 * v.px * S))
        self.trail_rgb = _rgb(COLOR_TRAIL)
        size = (self.w * S, self.h * S)
        self.base = (Image.new("RGB", size, 0), Image.new("L", size, 0))
        d = self._draws(self.base)
        ob = _rgb(COLOR_OBSTACLE)
        for sh in v.shapes:
            if sh[0] == "circle":
                (cx, cy), rad = self.px_of(sh[1])[0], sh[2] * self.scale * S
                self._both(d, "ellipse", (cx - rad, cy - rad, cx + rad, cy + rad), fill=ob)
            else:
                self._both(d, "polygon", [tuple(q) for q in self.px_of(sh[1])], fill=ob)
        path = [tuple(q) for q in self.px_of(r["p_d"][v.path_idx, :2])]
        self._both(d, "line", path, fill=_rgb(COLOR_PATH), width=self.lw_path)
        self.img = tuple(x.copy() for x in self.base)
        self.done = 0

    def _draws(self, imgs):
        return tuple(self._Draw.Draw(x) for x in imgs)

    @staticmethod
    def _both(draws, op: str, xy, **kw) -> None:
        """The same primitive in colour and (255) in the coverage mask."""
        c, m = draws
        getattr(c, op)(xy, **kw)
        getattr(m, op)(xy, **{k: (255 if k in ("fill", "outline") else x) for k, x in kw.items()})

    def px_of(self, xy: np.ndarray) -> np.ndarray:
        """Supersampled inset pixel coordinates (x right, y down) of world (x, y) points."""
        uv = np.atleast_2d(xy) @ self.R.T - self.c_uv
        return (self.c_px + np.c_[uv[:, 0], -uv[:, 1]] * self.scale) * self.SS

    def draw(self, frame: np.ndarray, k: int, margin: int) -> None:
        v, r = self.v, self.v.r
        p, idx = r["p"], v.trail_idx
        nfix = max(0, int(np.searchsorted(idx, k, side="right")) - 1)
        if nfix < self.done:
            self.img, self.done = tuple(x.copy() for x in self.base), 0
        if nfix > self.done:
            q = [tuple(x) for x in self.px_of(p[idx[self.done : nfix + 1], :2])]
            self._both(self._draws(self.img), "line", q, fill=self.trail_rgb, width=self.lw_trail, joint="curve")
            self.done = nfix
        img = tuple(x.copy() for x in self.img)
        d = self._draws(img)
        if idx[nfix] != k:
            ab = [tuple(x) for x in self.px_of(p[[idx[nfix], k], :2])]
            self._both(d, "line", ab, fill=self.trail_rgb, width=self.lw_trail)
        S = self.SS
        (dx, dy), (px, py) = self.px_of(r["p_d"][k, :2])[0], self.px_of(p[k, :2])[0]
        rr = 3.5 * v.px * S
        self._both(
            d, "ellipse", (dx - rr, dy - rr, dx + rr, dy + rr), outline=(255, 255, 255), width=max(1, round(v.px * S))
        )
        rr = 2.5 * v.px * S
        self._both(d, "ellipse", (px - rr, py - rr, px + rr, py + rr), fill=(240, 140, 25))
        rgb = np.asarray(img[0].reduce(S), np.float32)  # premultiplied by coverage (black ground)
        a = np.asarray(img[1].reduce(S), np.float32)[..., None] * np.float32(1 / 255)
        fh, fw = frame.shape[:2]
        x0, y0 = fw - margin - self.w, fh - margin - self.h
        if x0 < 0 or y0 < 0:
            return
        reg = frame[y0 : y0 + self.h, x0 : x0 + self.w].astype(np.float32)
        reg *= np.float32(1 - self.BOX_ALPHA)
        reg += np.float32(self.BOX_ALPHA * 15.0)
        reg *= 1 - a
        reg += rgb
        frame[y0 : y0 + self.h, x0 : x0 + self.w] = reg.astype(np.uint8)
        v.legend_text.draw(frame, [("top view", (220, 220, 220), False)], x0, y0, alpha=0.0)


def camera_names(model: mujoco.MjModel) -> list[str]:
    return list(FREE_CAMERAS) + [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]


# =============================================================================================
# Encoding
# =============================================================================================
class VideoWriter:
    """H.264 (libx264, yuv420p) MP4 writer over PyAV; frames are RGB uint8 (H, W, 3)."""

    def __init__(self, path: Path, width: int, height: int, fps: int, crf: int = VIDEO_CRF, preset: str = VIDEO_PRESET):
        import av

        self.path = Path(path)
        self.container = av.open(str(self.path), mode="w", format="mp4")
        st = self.container.add_stream("libx264", rate=Fraction(int(fps), 1))
        st.width, st.height, st.pix_fmt = int(width), int(height), "yuv420p"
        self.time_base = st.time_base = Fraction(1, int(fps))
        st.options = {"crf": str(int(crf)), "preset": preset}
        self.stream = st
        self.n = 0
        self._av = av

    def write(self, frame: np.ndarray) -> None:
        vf = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
        vf.pts = self.n
        vf.time_base = self.time_base  # not stream.time_base: the mp4 muxer changes that to 1/15360
        self.n += 1
        for pkt in self.stream.encode(vf):
            self.container.mux(pkt)

    def close(self) -> None:
        for pkt in self.stream.encode():
            self.container.mux(pkt)
        self.container.close()


class _EncodeThread:
    """Encodes in a worker thread (x264 and PyAV release the GIL) while the main thread renders;
    a bounded queue keeps memory flat.  Errors resurface in put() / close()."""

    def __init__(self, maxsize: int = 8):
        self.q: queue.Queue = queue.Queue(maxsize=maxsize)
        self.exc: BaseException | None = None
        self.th = threading.Thread(target=self._work, name="deltaftc-encode", daemon=True)
        self.th.start()

    def _work(self) -> None:
        while True:
            item = self.q.get()
            if item is None:
                return
            if self.exc is not None:
                continue
            w, frame = item
            try:
                w.write(frame)
            except BaseException as exc:  # noqa: BLE001 - re-raised in the main thread
                self.exc = exc

    def put(self, writer: VideoWriter, frame: np.ndarray) -> None:
        if self.exc is not None:
            raise self.exc
        self.q.put((writer, frame))

    def close(self) -> None:
        self.q.put(None)
        self.th.join()
        if self.exc is not None:
            raise self.exc


def _tile_layout(n: int) -> tuple[int, int]:
    if n <= 3:
        return 1, n
    cols = math.ceil(math.sqrt(n))
    return math.ceil(n / cols), cols


# =============================================================================================
# Public API
# =============================================================================================
def render_results(
    results: dict[str, EpisodeResult],
    sc: Any,
    out_dir: Path,
    robot: Any = None,
    *,
    settings: RenderSettings | None = None,
    side_by_side: bool = True,
    duration: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    threaded: bool = True,
) -> Path:
    """Write out_dir/<controller>.mp4 per result and out_dir/side_by_side.mp4; returns out_dir.

    `sc` (a Scenario, or None) supplies obstacles and the duration; `robot` is accepted for the
    runner's call signature.  All videos share one timeline (frame_times), so diverged episodes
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
    enc = _EncodeThread() if threaded else None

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
            writers.append(VideoWriter(out_dir / f"{_safe(name)}.mp4", s.width, s.height, s.fps, s.crf, s.preset))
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


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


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


@functools.lru_cache(maxsize=4)
def _bench_episode(duration: float) -> tuple[EpisodeResult, Any]:
    from deltaftc.engine.episode import run_episode
    from deltaftc.scenario.scenario import load_scenario

    sc = load_scenario()
    sc = dataclasses.replace(sc, duration=min(sc.duration, duration))
    return run_episode(sc, sc.controllers[0]), sc


def measure_fps(
    width: int = 640, height: int = 480, n_frames: int = 60, settings: RenderSettings | None = None
) -> float:
    """Frames per second of render + overlay + H.264 encode (to a temporary MP4, flushed) of
    n_frames real frames: the default scenario's first controller, t = j / fps (cycling past
    the scenario's end).  The episode is run once per process and not timed, nor is the GL
    context's creation.  `settings` (width/height overridden) selects what is measured."""
    import tempfile

    s = dataclasses.replace(settings or RenderSettings(), width=width, height=height)
    r, sc = _bench_episode(round(n_frames / s.fps + 0.05, 3))
    times = frame_times(sc.duration, s.fps)
    with tempfile.TemporaryDirectory() as tmp:
        v = EpisodeView(r, sc, s)
        try:
            v.render(0)  # warm-up: shaders, plate
            w = VideoWriter(Path(tmp) / "bench.mp4", width, height, s.fps, s.crf, s.preset)
            enc = _EncodeThread()
            t0 = time.perf_counter()
            for i in range(n_frames):
                enc.put(w, v.render(v.step_index(times[i % len(times)])))
            enc.close()
            w.close()
            dt = time.perf_counter() - t0
        finally:
            v.close()
    return n_frames / dt


# =============================================================================================
# CLI
# =============================================================================================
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


def _load_episodes(d: Path, names: list[str] | None) -> tuple[dict[str, EpisodeResult], dict[str, Any]]:
    ep = d / "episodes" if (d / "episodes").is_dir() else d
    files = sorted(ep.glob("*.npz"))
    if not files:
        raise ConfigError(f"--episodes {d}: no episodes/*.npz found (write them with `deltaftc run --out {d}`)")
    doc: dict[str, Any] = {}
    for cand in (d / "metrics.json", ep.parent / "metrics.json"):
        if cand.is_file():
            with contextlib.suppress(OSError, ValueError):
                doc = json.loads(cand.read_text())
            break
    loaded = {}
    for f in files:
        try:
            r = EpisodeResult.load(f)
        except Exception as exc:  # noqa: BLE001 - a corrupt or foreign file: name it
            raise ConfigError(f"--episodes: cannot read {f} ({type(exc).__name__}: {exc})") from None
        loaded[r.controller] = r
    order = list(doc.get("controllers", {})) or list(loaded)
    order += [n for n in loaded if n not in order]
    if names:
        missing = [n for n in names if n not in loaded]
        if missing:
            raise ConfigError(f"--controllers: no saved episode for {missing} in {ep} (have {sorted(loaded)})")
        order = names
    return {n: loaded[n] for n in order if n in loaded}, doc


def run(args: argparse.Namespace) -> int:
    from deltaftc.model.robot import DeltaRobot
    from deltaftc.scenario.scenario import load_scenario

    w, h = parse_size(args.size)
    if not (1 <= args.fps <= 240):
        raise ConfigError(f"--fps must be in [1, 240], got {args.fps}")
    slowmo = parse_slowmo(args.slowmo) if args.slowmo else None
    settings = RenderSettings(width=w, height=h, fps=args.fps, camera=args.camera, slowmo=slowmo, shadows=args.shadows)
    names = [c.strip() for c in args.controllers.split(",") if c.strip()] if args.controllers else None
    robot = DeltaRobot.default()
    if args.episodes:
        d = Path(args.episodes)
        results, doc = _load_episodes(d, names)
        sc = None
        src = args.scenario or doc.get("source")
        if src:
            try:
                sc = load_scenario(src, robot)
            except DeltaFTCError as exc:
                if args.scenario:
                    raise
                print(f"note: scenario {src} not loaded ({exc}); rendering without obstacles", file=sys.stderr)
        if sc is not None and not all(_same_trajectory(sc, r) for r in results.values()):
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
        from deltaftc.cli.run import prepare, run_all

        ns = argparse.Namespace(scenario=args.scenario, controllers=args.controllers, seed=args.seed)
        sc, robot, ref = prepare(ns)
        out = Path(args.out) if args.out else Path("out") / sc.name
        duration = sc.duration
        plant = sc.plant
        results = None
    if slowmo is not None and slowmo[1] > duration + 1e-9:
        raise ConfigError(f"--slowmo: T1={slowmo[1]:g} s is past the episode end ({duration:g} s)")
    _check_camera(plant, settings.camera)
    backend = check_gl()  # fail before the (long) episodes run
    if results is None:
        results = run_all(sc, robot, ref, quiet=args.quiet)
    vdir = out / "videos"
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=len(frame_times(duration, settings.fps, slowmo)), unit="frame", desc="render", file=sys.stderr)
    t0 = time.perf_counter()
    try:
        render_results(
            results,
            sc,
            vdir,
            robot=robot,
            settings=settings,
            side_by_side=not args.no_side_by_side,
            duration=duration,
            progress=(lambda j, n: bar.update(1)) if bar else None,
        )
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    nfr = len(frame_times(duration, settings.fps, slowmo))
    files = [f"{_safe(n)}.mp4" for n in results] + ([] if args.no_side_by_side else ["side_by_side.mp4"])
    print(
        f"wrote {vdir}/: {', '.join(files)} ({nfr} frames each, {w}x{h} @ {settings.fps} fps, "
        f"MUJOCO_GL={backend}, {wall:.1f} s)"
    )
    return 0


def _same_trajectory(sc: Any, r: EpisodeResult, tol: float = 1e-3) -> bool:
    """Whether the episode's desired path passes the scenario's accuracy points (the scenario
    file may have changed since the run)."""
    k = np.round(np.asarray(sc.traj_times) / r.dt).astype(int)
    ok = k < r.n
    return bool(ok.any()) and bool(np.all(np.abs(r["p_d"][k[ok]] - np.asarray(sc.traj_points)[ok]) < tol))


def _check_camera(plant: str, camera: str) -> None:
    from deltaftc.sim.plant import load_model

    if camera in FREE_CAMERAS:
        return
    m = load_model(plant)
    if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
        raise ConfigError(f"--camera: unknown camera {camera!r} (expected one of {camera_names(m)})")


__all__ = [
    "EpisodeView",
    "GL_BACKENDS",
    "RenderSettings",
    "VideoWriter",
    "check_gl",
    "frame_times",
    "make_renderer",
    "measure_fps",
    "render_frame",
    "render_results",
]
