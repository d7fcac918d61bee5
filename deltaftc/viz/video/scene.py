"""Primitives of the scene's decorations (user geoms in MuJoCo's scene): lines, boxes, the
obstacle shapes of a scenario, polyline simplification, and the slot count they take."""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from deltaftc.analysis.sensor_story import sensor_channels
from deltaftc.record import EpisodeResult
from deltaftc.viz.video.settings import PATH_TOLERANCE


def obstacle_shapes(sc: Any) -> tuple[list[Any], float | None]:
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


def init_geom(g, type_, size, pos, mat, rgba) -> None:
    mujoco.mjv_initGeom(
        g,
        type_,
        np.asarray(size, float),
        np.asarray(pos, float),
        np.asarray(mat, float).ravel(),
        np.asarray(rgba, np.float32),
    )
    g.category = mujoco.mjtCatBit.mjCAT_DECOR


EYE = np.eye(3).ravel()
_Z3 = np.zeros(3)


def line_geom(g, a, b, rgba, width: float) -> None:
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, _Z3, _Z3, EYE, rgba)
    g.category = mujoco.mjtCatBit.mjCAT_DECOR
    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width, a, b)


def rotz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def geoms_needed(r: EpisodeResult, sc: Any = None, simplified: tuple[np.ndarray, np.ndarray] | None = None) -> int:
    """Scene slots the user geoms of one episode's frames take (path, trail, obstacles, shadow)."""
    path, trail = simplified or (simplify_polyline(r["p_d"], PATH_TOLERANCE), simplify_polyline(r["p"], PATH_TOLERANCE))
    shapes, _ = obstacle_shapes(sc)
    obst = sum(2 * len(x[1]) if x[0] == "polygon" else 1 for x in shapes)
    return len(path) + len(trail) + obst + 12 * len(sensor_channels(r)) + 8
