"""The offscreen OpenGL context of the videos (mujoco.Renderer on EGL, OSMesa or GLFW).

The backend is MUJOCO_GL's when it is set.  Unset, the first context tries EGL (headless, the
fast path on a GPU and fine on software Mesa) and falls back to OSMesa when no EGL display
can be initialised; the backend that worked is then written into MUJOCO_GL.  Nothing is set
on import.  Any failure is one `GLUnavailableError` naming the MUJOCO_GL choices (the CLI
exits 2).
"""

from __future__ import annotations

import contextlib
import ctypes.util
import os
import sys
import warnings

import mujoco

from deltaftc.errors import GLUnavailableError
from deltaftc.sim.plant import load_model

GL_BACKENDS = ("egl", "osmesa", "glfw")
DEFAULT_BACKENDS = ("egl", "osmesa")  # MUJOCO_GL unset: egl, osmesa as fallback
_GL_VALID = ("egl", "osmesa", "glfw", "glx")

_GL_OK: str | None = None  # backend that worked in this process


def _gl_help(detail: str) -> str:
    """The one-line error: the backend's reason (its first sentence, clipped) and how to get a context."""
    detail = detail.split(". ")[0].rstrip(".")
    detail = detail if len(detail) <= 90 else detail[:89] + "…"
    return (
        f"no OpenGL context for offscreen rendering ({detail}). Set MUJOCO_GL to egl (headless; "
        "Debian packages libegl1 libegl-mesa0 libgl1-mesa-dri), osmesa (software; libosmesa6) or glfw (a display)"
    )


def _gl_candidates() -> list[str]:
    """The backends to try: MUJOCO_GL's, or (unset) egl with osmesa as fallback."""
    chosen = os.environ.get("MUJOCO_GL")
    if chosen is None:
        return list(DEFAULT_BACKENDS)
    v = chosen.strip().lower()
    if v not in _GL_VALID:
        raise GLUnavailableError(_gl_help(f"MUJOCO_GL={v!r} is not a valid choice"))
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
    mujoco was first imported (often before MUJOCO_GL was set): swap in ours meanwhile."""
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
        os.environ.setdefault("MUJOCO_GL", name)  # the choice, for what this process starts later
        return r
    raise GLUnavailableError(_gl_help("; ".join(errors)))


def check_gl() -> str:
    """Create (and free) a tiny context; returns the backend name or raises GLUnavailableError."""
    r = make_renderer(load_model("ideal"), 16, 16)
    r.close()
    return str(_GL_OK)
