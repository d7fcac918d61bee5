"""Obstacles in the working plane and their growth by a safety margin (paper §7).

Circles (vertical cylinders cut by the plane) and convex polygons; `grow` turns each into a
`GrownObstacle`, the convex hull of discs of equal radius around its core (one disc for a
circle, one per vertex for a polygon), and `clearance` measures the distance of points to them.
All lengths in m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deltaftc.errors import PlanningError

GEOM_TOL = 1e-9  # m, geometric tolerance of "touching" (tangent segments, arcs on the boundary)


# ------------------------------------------------------------------------------------------
@dataclass
class Circle:
    """A disc obstacle in the working plane (or a vertical cylinder cut by it)."""

    center: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        c = np.asarray(self.center, dtype=float).reshape(-1)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise PlanningError(f"circle centre must be 2 finite numbers, got {self.center!r}")
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise PlanningError(f"circle radius must be > 0, got {self.radius!r}")
        self.center = (float(c[0]), float(c[1]))
        self.radius = float(self.radius)

    def describe(self) -> str:
        return f"circle centre ({self.center[0]:.4f}, {self.center[1]:.4f}) m, radius {self.radius:.4f} m"

    def to_dict(self) -> dict:
        return {"type": "circle", "center": list(self.center), "radius": self.radius}


@dataclass
class Polygon:
    """A convex polygon obstacle (vertices in any order; stored counter-clockwise)."""

    vertices: np.ndarray

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3 or not np.all(np.isfinite(v)):
            raise PlanningError(f"polygon vertices must be a list of >= 3 points (x, y), got {self.vertices!r}")
        hull = _convex_hull(v)
        if len(hull) < 3 or _polygon_area(hull) <= 1e-12:
            raise PlanningError("polygon is degenerate (zero area)")
        # every given vertex must lie on the hull boundary (collinear points are dropped)
        for p in v:
            if -_polygon_sdist(hull, p[None, :])[0] > 1e-9:
                raise PlanningError(f"polygon is not convex: vertex ({p[0]:.4f}, {p[1]:.4f}) lies inside the hull")
        self.vertices = hull

    def describe(self) -> str:
        c = self.vertices.mean(axis=0)
        return f"polygon with {len(self.vertices)} vertices around ({c[0]:.4f}, {c[1]:.4f}) m"

    def to_dict(self) -> dict:
        return {"type": "polygon", "vertices": self.vertices.tolist()}


Obstacle = Circle | Polygon


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise hull (Andrew's monotone chain), collinear points dropped."""
    pts = sorted({(float(x), float(y)) for x, y in points})
    if len(pts) < 3:
        return np.array(pts, dtype=float).reshape(-1, 2)
    P = [np.array(p) for p in pts]
    lower: list[np.ndarray] = []
    for p in P:
        while len(lower) >= 2 and _cross(lower[-2], lower[-1], p) <= 1e-15:
            lower.pop()
        lower.append(p)
    upper: list[np.ndarray] = []
    for p in reversed(P):
        while len(upper) >= 2 and _cross(upper[-2], upper[-1], p) <= 1e-15:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def _polygon_area(v: np.ndarray) -> float:
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def edge_normals(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals of the CCW polygon's edges v_i -> v_{i+1} and offsets b (n.x <= b inside)."""
    e = np.roll(v, -1, axis=0) - v
    n = np.stack([e[:, 1], -e[:, 0]], axis=1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return n, np.einsum("ij,ij->i", n, v)


def point_segment_distance(P: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Distance of points P (k,2) to segments A-B (broadcasting)."""
    AB = B - A
    den = np.einsum("...j,...j->...", AB, AB)
    t = np.einsum("...j,...j->...", P - A, AB) / np.where(den > 0, den, 1.0)
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(P - (A + t[..., None] * AB), axis=-1)


def _polygon_sdist(v: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Signed distance of points P (k,2) to the CCW convex polygon v (negative inside)."""
    n, b = edge_normals(v)
    h = P @ n.T - b  # (k, m)
    inside = np.all(h <= 0, axis=1)
    A = v[None, :, :]
    B = np.roll(v, -1, axis=0)[None, :, :]
    d = point_segment_distance(P[:, None, :], A, B).min(axis=1)
    return np.where(inside, h.max(axis=1), d)


@dataclass
class GrownObstacle:
    """An obstacle grown by ``rho`` around its ``core`` (CCW convex vertices; one point for a circle)."""

    index: int
    source: Obstacle
    core: np.ndarray
    rho: float

    def sdist(self, P: np.ndarray) -> np.ndarray:
        """Signed distance of points (k,2) to the *core* (subtract rho for the grown boundary)."""
        P = np.atleast_2d(np.asarray(P, float))
        if len(self.core) == 1:
            return np.linalg.norm(P - self.core[0], axis=1)
        return _polygon_sdist(self.core, P)

    def contains(self, P: np.ndarray, tol: float = GEOM_TOL) -> np.ndarray:
        """True for points strictly inside the grown obstacle (deeper than tol)."""
        return self.sdist(P) < self.rho - tol

    def boundary(self, n: int = 400) -> np.ndarray:
        """Closed polyline (k,2) of the grown boundary."""
        if len(self.core) == 1:
            a = np.linspace(0, 2 * np.pi, n)
            return self.core[0] + self.rho * np.stack([np.cos(a), np.sin(a)], axis=1)
        pts = []
        for c, a0, span in vertex_cones(self.core):
            k = max(2, int(n * span / (2 * np.pi)))
            a = a0 + np.linspace(0, span, k)
            pts.append(c + self.rho * np.stack([np.cos(a), np.sin(a)], axis=1))
        pts.append(pts[0][:1])
        return np.concatenate(pts)


def vertex_cones(v: np.ndarray) -> list[tuple[np.ndarray, float, float]]:
    """(vertex, start angle, span) of the outward normal cone at each vertex of a CCW polygon."""
    n, _ = edge_normals(v)
    out = []
    for j in range(len(v)):
        n_in, n_out = n[j - 1], n[j]
        a0 = math.atan2(n_in[1], n_in[0])
        span = (math.atan2(n_out[1], n_out[0]) - a0) % (2 * np.pi)
        out.append((v[j], a0, span))
    return out


def grow(obstacles: list[Obstacle], margin: float) -> list[GrownObstacle]:
    """Grow each obstacle by ``margin`` (circle: radius + margin; polygon: Minkowski sum with a disc)."""
    out = []
    for i, ob in enumerate(obstacles):
        if isinstance(ob, Circle):
            out.append(GrownObstacle(i, ob, np.array([ob.center], float), ob.radius + margin))
        elif isinstance(ob, Polygon):
            out.append(GrownObstacle(i, ob, np.asarray(ob.vertices, float), float(margin)))
        else:
            raise PlanningError(f"obstacle {i + 1}: expected a Circle or Polygon, got {type(ob).__name__}")
    return out


def clearance(P: np.ndarray, obstacles: list[Obstacle]) -> np.ndarray:
    """Distance (k, n_obstacles) of points (k,2) to each (ungrown) obstacle, negative inside."""
    P = np.atleast_2d(np.asarray(P, float))
    cols = [g.sdist(P) - (g.rho) for g in grow(obstacles, 0.0)]
    return np.stack(cols, axis=1) if cols else np.full((len(P), 0), np.inf)
