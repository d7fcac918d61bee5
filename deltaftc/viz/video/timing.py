"""The video's clock: simulation time of each frame (real time, with an optional slow-motion
interval), and the parsing of the frame size and slow-motion arguments."""

from __future__ import annotations

import math

import numpy as np

from deltaftc.errors import ConfigError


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
