"""Obstacle-avoiding path planning in the working plane (paper §7, eqs 59-61).

Pipeline::

    obstacles (circles, convex polygons)  --grow by margin-->  rounded convex obstacles
    plan_path        exact shortest path: visibility graph of tangent segments + boundary arcs
    make_trajectory  accuracy points P_i @ T_i along the path (eq 59), quintic time scaling
    PlannedTrajectory clamped cubic splines x_d(t), y_d(t), z_d(t) = z0 through them (eq 60)
    check_feasibility dense check of the spline: workspace, slider range, singularity distance,
                     clearance >= margin, actuator force by inverse dynamics within the saturation

Shortest paths among disjoint convex obstacles grown by a disc consist of straight segments
tangent to the grown boundaries and arcs along them.  Every grown obstacle is the convex hull
of discs of equal radius rho (a circle: one disc of radius r + margin; a polygon: one disc of
radius margin at each vertex, whose common outer tangents are the offset edges), so the graph
is built from the bitangents of all those discs, kept where they do not enter any grown
obstacle, and the arcs between consecutive tangent points on each disc, kept where they lie
on the hull boundary (inside the vertex's normal cone) and outside every other obstacle.
Dijkstra on that graph gives the exact minimum length (up to floating point).

A cubic spline through the accuracy points follows the arcs only approximately (the path's
curvature jumps at the tangent points), so trajectories are planned around obstacles grown by
``margin + buffer`` (``buffer`` defaults to 0.5 mm) and the spline is then checked against the
declared ``margin`` on a dense sampling.

All lengths in m, times in s, forces in N.  The `deltaftc plan` sub-command is at the end.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from deltaftc.config import read_toml
from deltaftc.errors import ConfigError, DeltaFTCError, WorkspaceError
from deltaftc.model.robot import DeltaRobot
from deltaftc.resources import DEFAULT_SCENARIO, SCENARIO_DIR, scenario_path

EXAMPLE_SCENARIO = SCENARIO_DIR / "plan_example.toml"

FORCE_LIMIT = 100.0  # N, actuator saturation (the MJCF motors' ctrlrange is +-100 N)
DEFAULT_BUFFER = 5e-4  # m, extra growth used for planning so the spline keeps >= margin
GEOM_TOL = 1e-9  # m, geometric tolerance of "touching" (tangent segments, arcs on the boundary)
CLEARANCE_TOL = 1e-9  # m, floating-point slack of the clearance check
_ANG_TOL = 1e-7  # rad


class PlanningError(DeltaFTCError):
    """No feasible path or trajectory: blocked goal, clearance, force or timing violation."""


# ==========================================================================================
# obstacles
# ==========================================================================================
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


def _edge_normals(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals of the CCW polygon's edges v_i -> v_{i+1} and offsets b (n.x <= b inside)."""
    e = np.roll(v, -1, axis=0) - v
    n = np.stack([e[:, 1], -e[:, 0]], axis=1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return n, np.einsum("ij,ij->i", n, v)


def _point_segment_dist(P: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Distance of points P (k,2) to segments A-B (broadcasting)."""
    AB = B - A
    den = np.einsum("...j,...j->...", AB, AB)
    t = np.einsum("...j,...j->...", P - A, AB) / np.where(den > 0, den, 1.0)
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(P - (A + t[..., None] * AB), axis=-1)


def _polygon_sdist(v: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Signed distance of points P (k,2) to the CCW convex polygon v (negative inside)."""
    n, b = _edge_normals(v)
    h = P @ n.T - b  # (k, m)
    inside = np.all(h <= 0, axis=1)
    A = v[None, :, :]
    B = np.roll(v, -1, axis=0)[None, :, :]
    d = _point_segment_dist(P[:, None, :], A, B).min(axis=1)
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
        for c, a0, span in _vertex_cones(self.core):
            k = max(2, int(n * span / (2 * np.pi)))
            a = a0 + np.linspace(0, span, k)
            pts.append(c + self.rho * np.stack([np.cos(a), np.sin(a)], axis=1))
        pts.append(pts[0][:1])
        return np.concatenate(pts)


def _vertex_cones(v: np.ndarray) -> list[tuple[np.ndarray, float, float]]:
    """(vertex, start angle, span) of the outward normal cone at each vertex of a CCW polygon."""
    n, _ = _edge_normals(v)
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


# ==========================================================================================
# exact shortest path
# ==========================================================================================
@dataclass(frozen=True)
class Segment:
    """A straight piece from a to b."""

    a: np.ndarray
    b: np.ndarray

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.b - self.a))

    def point(self, s: np.ndarray) -> np.ndarray:
        """Points at arc lengths s (k,) from a."""
        L = self.length
        t = np.asarray(s, float) / (L if L > 0 else 1.0)
        return self.a + t[:, None] * (self.b - self.a)

    def to_dict(self) -> dict:
        return {"type": "segment", "a": self.a.tolist(), "b": self.b.tolist(), "length": self.length}


@dataclass(frozen=True)
class Arc:
    """A piece along a circle: centre, radius, start angle theta0, signed sweep dtheta (ccw > 0)."""

    center: np.ndarray
    radius: float
    theta0: float
    dtheta: float
    obstacle: int

    @property
    def length(self) -> float:
        return abs(self.dtheta) * self.radius

    def point(self, s: np.ndarray) -> np.ndarray:
        L = self.length
        th = self.theta0 + self.dtheta * np.asarray(s, float) / (L if L > 0 else 1.0)
        return self.center + self.radius * np.stack([np.cos(th), np.sin(th)], axis=1)

    @property
    def a(self) -> np.ndarray:
        return self.center + self.radius * np.array([math.cos(self.theta0), math.sin(self.theta0)])

    @property
    def b(self) -> np.ndarray:
        th = self.theta0 + self.dtheta
        return self.center + self.radius * np.array([math.cos(th), math.sin(th)])

    def to_dict(self) -> dict:
        return {
            "type": "arc",
            "center": self.center.tolist(),
            "radius": self.radius,
            "theta0": self.theta0,
            "dtheta": self.dtheta,
            "obstacle": self.obstacle + 1,
            "length": self.length,
        }


@dataclass
class PlannedPath:
    """The exact shortest path: ``pieces`` (segments and arcs, in travel order), their total
    ``length``, the ``grown`` obstacles it avoids and ``waypoints``, a dense polyline (k,2) of it
    (spacing <= 1 mm, every piece boundary included)."""

    start: np.ndarray
    goal: np.ndarray
    pieces: list[Segment | Arc]
    length: float
    grown: list[GrownObstacle]
    margin: float
    waypoints: np.ndarray = field(repr=False)
    breaks: np.ndarray = field(repr=False)  # cumulative arc length at the piece boundaries
    n_nodes: int = 0
    n_edges: int = 0

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """Points (k,2) at arc lengths s (k,) from the start (clipped to [0, length])."""
        s = np.clip(np.atleast_1d(np.asarray(s, float)), 0.0, self.length)
        out = np.empty((len(s), 2))
        if not self.pieces:
            out[:] = self.start
            return out
        idx = np.clip(np.searchsorted(self.breaks, s, side="right") - 1, 0, len(self.pieces) - 1)
        for k, piece in enumerate(self.pieces):
            m = idx == k
            if np.any(m):
                out[m] = piece.point(s[m] - self.breaks[k])
        return out

    def to_dict(self) -> dict:
        return {
            "start": self.start.tolist(),
            "goal": self.goal.tolist(),
            "length": self.length,
            "margin": self.margin,
            "pieces": [p.to_dict() for p in self.pieces],
        }


def _bitangents(c1: np.ndarray, r1: float, c2: np.ndarray, r2: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Tangent points (t1, t2) of the common tangent lines of circles (c1,r1), (c2,r2) (r = 0: a point)."""
    D = c2 - c1
    L = float(np.linalg.norm(D))
    if L < 1e-12:
        return []
    e = D / L
    e_perp = np.array([-e[1], e[0]])
    out = []
    for k1 in (1.0, -1.0) if r1 > 0 else (1.0,):
        for k2 in (1.0, -1.0) if r2 > 0 else (1.0,):
            dr = k2 * r2 - k1 * r1
            c = dr / L
            if abs(c) > 1.0:
                continue
            s = math.sqrt(max(0.0, 1.0 - c * c))
            for sg in (1.0, -1.0) if s > 0 else (1.0,):
                n = c * e + sg * s * e_perp
                out.append((c1 - k1 * r1 * n, c2 - k2 * r2 * n))
    return out


def _segments_blocked(P: np.ndarray, Q: np.ndarray, grown: list[GrownObstacle], tol: float) -> np.ndarray:
    """True for segments P[k]-Q[k] that enter the interior of some grown obstacle."""
    blocked = np.zeros(len(P), bool)
    if len(P) == 0:
        return blocked
    for g in grown:
        if len(g.core) == 1:
            d = _point_segment_dist(g.core[0][None, :], P, Q)
            blocked |= d < g.rho - tol
            continue
        v = g.core
        n, b = _edge_normals(v)
        # Cyrus-Beck clip against the core shrunk by tol: a non-empty piece enters the core
        t_in = np.zeros(len(P))
        t_out = np.ones(len(P))
        outside = np.zeros(len(P), bool)
        for ne, be in zip(n, b, strict=True):
            num = (be - tol) - P @ ne
            den = (Q - P) @ ne
            par = np.abs(den) < 1e-15
            outside |= par & (num < 0)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = num / np.where(par, 1.0, den)
            t_in = np.where(~par & (den < 0), np.maximum(t_in, t), t_in)
            t_out = np.where(~par & (den > 0), np.minimum(t_out, t), t_out)
        blocked |= ~outside & (t_out > t_in + 1e-12)
        if g.rho > tol:
            A, B = v, np.roll(v, -1, axis=0)
            d = np.minimum(
                _point_segment_dist(v[None, :, :], P[:, None, :], Q[:, None, :]).min(axis=1),
                np.minimum(
                    _point_segment_dist(P[:, None, :], A[None], B[None]).min(axis=1),
                    _point_segment_dist(Q[:, None, :], A[None], B[None]).min(axis=1),
                ),
            )
            blocked |= d < g.rho - tol
    return blocked


def _arc_blocked(c: np.ndarray, rho: float, a0: float, da: float, grown: list[GrownObstacle], own: int) -> bool:
    """True when the arc (ccw from a0 by da) runs inside a grown obstacle other than its own."""
    n = max(8, int(math.ceil(da / math.radians(0.5))), int(math.ceil(rho * da / 2e-4)))
    a = a0 + np.linspace(0.0, da, n + 1)[1:-1]
    pts = c + rho * np.stack([np.cos(a), np.sin(a)], axis=1)
    return any(np.any(g.contains(pts)) for g in grown if g.index != own)


def plan_path(start_xy, goal_xy, obstacles: list[Obstacle], margin: float) -> PlannedPath:
    """Minimum-length path from start to goal around the obstacles grown by ``margin``.

    Raises PlanningError when start or goal lies inside a grown obstacle or no free path exists.
    """
    start = np.asarray(start_xy, float).reshape(-1)[:2]
    goal = np.asarray(goal_xy, float).reshape(-1)[:2]
    if not (math.isfinite(margin) and margin >= 0):
        raise PlanningError(f"margin must be a number >= 0, got {margin!r}")
    grown = grow(list(obstacles), float(margin))
    for name, p in (("start", start), ("goal", goal)):
        for g in grown:
            depth = g.rho - float(g.sdist(p[None, :])[0])
            if depth > GEOM_TOL:
                raise PlanningError(
                    f"{name} ({p[0]:.4f}, {p[1]:.4f}) m lies inside obstacle {g.index + 1} ({g.source.describe()}) "
                    f"grown by the margin {margin} m ({depth * 1e3:.2f} mm too close)"
                )

    # discs: (centre, radius, obstacle index, cone start, cone span); start/goal are radius-0 discs
    discs: list[tuple[np.ndarray, float, int, float, float]] = [(start, 0.0, -1, 0.0, 0.0), (goal, 0.0, -1, 0.0, 0.0)]
    for g in grown:
        if len(g.core) == 1:
            discs.append((g.core[0], g.rho, g.index, 0.0, 2 * np.pi))
        else:
            for v, a0, span in _vertex_cones(g.core):
                discs.append((v, g.rho, g.index, a0, span))

    nodes: list[np.ndarray] = []
    node_disc: list[int] = []
    node_angle: list[float] = []
    point_node: dict[int, int] = {}  # radius-0 disc -> its single node

    def add_node(di: int, pt: np.ndarray) -> int | None:
        c, r, _, a0, span = discs[di]
        if r <= 0:
            if di not in point_node:
                point_node[di] = len(nodes)
                nodes.append(np.array(c, float))
                node_disc.append(di)
                node_angle.append(0.0)
            return point_node[di]
        ang = math.atan2(pt[1] - c[1], pt[0] - c[0])
        if span < 2 * np.pi:
            rel = (ang - a0) % (2 * np.pi)
            if rel > 2 * np.pi - _ANG_TOL:
                rel = 0.0
            if rel > span + _ANG_TOL:
                return None  # tangent point inside the obstacle (off the hull boundary)
            ang = a0 + min(rel, span)
        nodes.append(c + r * np.array([math.cos(ang), math.sin(ang)]))
        node_disc.append(di)
        node_angle.append(ang)
        return len(nodes) - 1

    add_node(0, start)
    add_node(1, goal)
    cand: list[tuple[int, np.ndarray, int, np.ndarray]] = []
    for i in range(len(discs)):
        for k in range(i + 1, len(discs)):
            if i < 2 and k < 2:
                cand.append((i, discs[i][0], k, discs[k][0]))
                continue
            for t1, t2 in _bitangents(discs[i][0], discs[i][1], discs[k][0], discs[k][1]):
                cand.append((i, t1, k, t2))
    edges: dict[tuple[int, int], tuple[float, Segment | Arc]] = {}

    def add_edge(u: int, v: int, cost: float, piece: Segment | Arc) -> None:
        key = (u, v) if u < v else (v, u)
        if key not in edges or cost < edges[key][0]:
            edges[key] = (cost, piece)

    if cand:
        P = np.array([c[1] for c in cand])
        Q = np.array([c[3] for c in cand])
        blocked = _segments_blocked(P, Q, grown, GEOM_TOL)
        for (i, t1, k, t2), bad in zip(cand, blocked, strict=True):
            if bad:
                continue
            u = add_node(i, t1)
            v = add_node(k, t2)
            if u is None or v is None or u == v:
                continue
            add_edge(u, v, float(np.linalg.norm(nodes[v] - nodes[u])), Segment(nodes[u], nodes[v]))

    # arcs between consecutive tangent points on each disc
    by_disc: dict[int, list[int]] = {}
    for idx, di in enumerate(node_disc):
        if discs[di][1] > 0:
            by_disc.setdefault(di, []).append(idx)
    for di, idxs in by_disc.items():
        c, r, own, a0, span = discs[di]
        full = span >= 2 * np.pi
        rel = [((node_angle[j] - a0) % (2 * np.pi)) if full else (node_angle[j] - a0) for j in idxs]
        order = np.argsort(rel)
        ids = [idxs[o] for o in order]
        rs = [rel[o] for o in order]
        pairs = [(m, m + 1) for m in range(len(ids) - 1)]
        if full and len(ids) > 1:
            pairs.append((len(ids) - 1, 0))
        for m1, m2 in pairs:
            da = (rs[m2] - rs[m1]) % (2 * np.pi) if full else rs[m2] - rs[m1]
            u, v = ids[m1], ids[m2]
            if da < 1e-12:
                add_edge(u, v, 0.0, Segment(nodes[u], nodes[v]))
                continue
            if _arc_blocked(c, r, node_angle[u], da, grown, own):
                continue
            add_edge(u, v, r * da, Arc(np.array(c, float), r, node_angle[u], da, own))

    # Dijkstra (heapq) from node 0 (start) to node 1 (goal)
    adj: list[list[tuple[int, float]]] = [[] for _ in nodes]
    for (u, v), (cost, _) in edges.items():
        adj[u].append((v, cost))
        adj[v].append((u, cost))
    dist = [math.inf] * len(nodes)
    prev = [-1] * len(nodes)
    dist[0] = 0.0
    heap = [(0.0, 0)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        if u == 1:
            break
        for v, w in adj[u]:
            nd = d + w
            if nd < dist[v]:
                dist[v] = nd
                prev[v] = u
                heapq.heappush(heap, (nd, v))
    if not math.isfinite(dist[1]):
        raise PlanningError(
            f"no collision-free path from start ({start[0]:.4f}, {start[1]:.4f}) m to goal "
            f"({goal[0]:.4f}, {goal[1]:.4f}) m: the obstacles grown by the margin {margin} m wall it off"
        )
    seq = [1]
    while seq[-1] != 0:
        seq.append(prev[seq[-1]])
    seq.reverse()
    pieces: list[Segment | Arc] = []
    for u, v in zip(seq[:-1], seq[1:], strict=True):
        _, piece = edges[(u, v) if u < v else (v, u)]
        if piece.length <= 0:
            continue
        if isinstance(piece, Segment):
            if np.linalg.norm(piece.a - nodes[u]) > 1e-12:
                piece = Segment(piece.b, piece.a)
        elif np.linalg.norm(piece.a - nodes[u]) > 1e-9:
            piece = Arc(piece.center, piece.radius, piece.theta0 + piece.dtheta, -piece.dtheta, piece.obstacle)
        last = pieces[-1] if pieces else None
        if (
            isinstance(piece, Arc)
            and isinstance(last, Arc)
            and np.array_equal(last.center, piece.center)
            and last.radius == piece.radius
            and last.dtheta * piece.dtheta > 0
        ):
            piece = Arc(last.center, last.radius, last.theta0, last.dtheta + piece.dtheta, last.obstacle)
            pieces.pop()
        pieces.append(piece)
    lengths = np.array([p.length for p in pieces])
    breaks = np.concatenate([[0.0], np.cumsum(lengths)])
    length = float(breaks[-1])
    path = PlannedPath(
        start=start,
        goal=goal,
        pieces=pieces,
        length=length,
        grown=grown,
        margin=float(margin),
        waypoints=np.empty((0, 2)),
        breaks=breaks,
        n_nodes=len(nodes),
        n_edges=len(edges),
    )
    s = [np.array([0.0])]
    for k, p in enumerate(pieces):
        m = max(1, int(math.ceil(p.length / 1e-3)))
        s.append(breaks[k] + np.linspace(0.0, p.length, m + 1)[1:])
    path.waypoints = path.point_at(np.concatenate(s)) if pieces else np.array([start, goal])
    return path


# ==========================================================================================
# accuracy points and splines (eqs 59-61)
# ==========================================================================================
_SIG_V = 15.0 / 8.0  # peak of d(sigma)/d(tau) for the quintic 10 t^3 - 15 t^4 + 6 t^5
_SIG_A = 10.0 / math.sqrt(3.0)  # peak of |d2(sigma)/d(tau)2|


def _sigma(tau: np.ndarray) -> np.ndarray:
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def _sigma_inv(x: float) -> float:
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _sigma(np.array(mid)) < x:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def motion_time(length: float, total_time=None, v_max=None, a_max=None) -> float:
    """Duration of the quintic time scaling s(t) = L sigma(t/T): ``total_time`` if given (checked
    against v_max/a_max when those are given too), else the shortest T meeting v_max and a_max."""
    for name, val in (("total_time", total_time), ("v_max", v_max), ("a_max", a_max)):
        if val is not None and not (math.isfinite(val) and val > 0):
            raise PlanningError(f"{name} must be a number > 0, got {val!r}")
    if total_time is None and v_max is None and a_max is None:
        raise PlanningError("give total_time, or v_max and/or a_max, to time the path")
    if total_time is not None:
        T = float(total_time)
        if v_max is not None and _SIG_V * length / T > v_max * (1 + 1e-9):
            raise PlanningError(
                f"duration {T} s is too short for v_max = {v_max} m/s: the path of {length:.4f} m "
                f"needs a peak speed of {_SIG_V * length / T:.4f} m/s (T >= {_SIG_V * length / v_max:.3f} s)"
            )
        if a_max is not None and _SIG_A * length / T**2 > a_max * (1 + 1e-9):
            raise PlanningError(
                f"duration {T} s is too short for a_max = {a_max} m/s^2: the path of {length:.4f} m "
                f"needs {_SIG_A * length / T**2:.4f} m/s^2 (T >= {math.sqrt(_SIG_A * length / a_max):.3f} s)"
            )
        return T
    T = 0.0
    if v_max is not None:
        T = max(T, _SIG_V * length / v_max)
    if a_max is not None:
        T = max(T, math.sqrt(_SIG_A * length / a_max))
    return T


def make_trajectory(
    path: PlannedPath,
    z0: float,
    total_time: float | None = None,
    v_max: float | None = None,
    a_max: float | None = None,
    n_points: int | None = None,
    t0: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Accuracy points P_i @ T_i (eq 59): times (n,) from t0 to t0 + T and points (n,3) at z = z0.

    The arc length follows the quintic time scaling s(t) = L (10 tau^3 - 15 tau^4 + 6 tau^5),
    tau = (t - t0)/T (zero velocity and acceleration at both ends); T comes from ``total_time``
    or from ``v_max``/``a_max`` (peak speed 15/8 L/T, peak acceleration 10/sqrt(3) L/T^2).
    The points are equally spaced in time, by default densely enough for the spline to follow the
    arcs (<= 3 mm apart along the path and <= 20 ms apart), with one point moved onto each tangent
    point (piece boundary).  Build x_d, y_d, z_d with `PlannedTrajectory(times, points)`.
    """
    L = path.length
    if L < 1e-9:
        raise PlanningError("start and goal coincide: nothing to plan")
    T = motion_time(L, total_time, v_max, a_max)
    if n_points is None:
        n_points = max(int(math.ceil(_SIG_V * L / 3e-3)), int(math.ceil(T / 0.02)), 8) + 1
    if n_points < 2:
        raise PlanningError(f"n_points must be >= 2, got {n_points}")
    tau = np.linspace(0.0, 1.0, int(n_points))
    dt = 1.0 / (n_points - 1)
    fixed = np.zeros(len(tau), bool)
    fixed[[0, -1]] = True
    for sb in path.breaks[1:-1]:
        tb = _sigma_inv(sb / L)
        k = int(np.argmin(np.abs(tau - tb)))
        if not fixed[k] and abs(tau[k] - tb) < 0.5 * dt and tb - tau[k - 1] > 0.25 * dt and tau[k + 1] - tb > 0.25 * dt:
            tau[k] = tb
            fixed[k] = True
    s = L * _sigma(tau)
    xy = path.point_at(s)
    points = np.column_stack([xy, np.full(len(tau), float(z0))])
    return float(t0) + T * tau, points


class PlannedTrajectory:
    """Clamped cubic splines through the accuracy points (eq 60): x_d(t), y_d(t), z_d(t).

    Zero velocity at both ends; before times[0] and after times[-1] the reference holds the
    first/last point at rest (no spline extrapolation).
    """

    def __init__(self, times: np.ndarray, points: np.ndarray):
        self.times = np.asarray(times, float)
        self.points = np.asarray(points, float)
        if self.times.ndim != 1 or len(self.times) < 2 or np.any(np.diff(self.times) <= 0):
            raise PlanningError("accuracy-point times must be a strictly increasing list of >= 2 values")
        if self.points.shape != (len(self.times), 3):
            raise PlanningError(f"accuracy points must have shape ({len(self.times)}, 3), got {self.points.shape}")
        self.spline = CubicSpline(self.times, self.points, axis=0, bc_type="clamped")
        self._d1 = self.spline.derivative(1)
        self._d2 = self.spline.derivative(2)

    @property
    def t0(self) -> float:
        return float(self.times[0])

    @property
    def tf(self) -> float:
        return float(self.times[-1])

    def _eval(self, f, t, order: int) -> np.ndarray:
        t = np.asarray(t, float)
        tc = np.clip(t, self.t0, self.tf)
        out = f(tc)
        if order > 0:
            out = np.where(((t < self.t0) | (t > self.tf))[..., None], 0.0, out)
        return out

    def position(self, t) -> np.ndarray:
        return self._eval(self.spline, t, 0)

    def velocity(self, t) -> np.ndarray:
        return self._eval(self._d1, t, 1)

    def acceleration(self, t) -> np.ndarray:
        return self._eval(self._d2, t, 2)

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p_d, pdot_d, pddot_d) at time(s) t."""
        return self.position(t), self.velocity(t), self.acceleration(t)


# ==========================================================================================
# feasibility
# ==========================================================================================
@dataclass
class FeasibilityReport:
    """Result of `check_feasibility` on ``n_samples`` times of the spline (all limits held)."""

    n_samples: int
    t_span: tuple[float, float]
    margin: float
    min_clearance: float  # m, to the nearest (ungrown) obstacle; inf without obstacles
    min_clearance_time: float
    min_clearance_point: np.ndarray
    max_force: float  # N, max |tau_i| by inverse dynamics
    max_force_time: float
    force_allowed: float  # N, force_limit * (1 - headroom)
    force_limit: float  # N, the actuator saturation
    max_cond: float  # max of cond J_p, cond J_q
    cond_max: float
    q_range: tuple[float, float]  # min and max slider position, m
    max_speed: float  # m/s
    max_accel: float  # m/s^2
    spline_length: float  # m, length of the sampled spline

    def to_dict(self) -> dict:
        return {
            "n_samples": self.n_samples,
            "t_span": list(self.t_span),
            "margin": self.margin,
            "min_clearance": self.min_clearance if math.isfinite(self.min_clearance) else None,
            "min_clearance_time": self.min_clearance_time,
            "min_clearance_point": self.min_clearance_point.tolist(),
            "max_force": self.max_force,
            "max_force_time": self.max_force_time,
            "force_allowed": self.force_allowed,
            "force_limit": self.force_limit,
            "max_cond": self.max_cond,
            "cond_max": self.cond_max,
            "q_range": list(self.q_range),
            "max_speed": self.max_speed,
            "max_accel": self.max_accel,
            "spline_length": self.spline_length,
        }


def _batch_kinematics(robot: DeltaRobot, p: np.ndarray) -> dict[str, np.ndarray]:
    """Vectorised IK of robot.py for points (N,3): q (NaN where unreachable), rod vectors s, s.n."""
    P = robot.params
    d0 = P.r * robot.u - robot.A  # (r - R) u_i
    d = p[:, None, :] + d0[None, :, :]
    dn = np.einsum("kij,ij->ki", d, robot.n)
    disc = dn * dn - np.einsum("kij,kij->ki", d, d) + P.l**2
    ok = np.all(disc >= 0, axis=1) & np.all(np.isfinite(disc), axis=1)
    q = -dn - np.sqrt(np.where(disc >= 0, disc, np.nan))
    s = d + q[:, :, None] * robot.n[None, :, :]
    sn = np.einsum("kij,ij->ki", s, robot.n)
    return {"q": q, "s": s, "sn": sn, "reach": ok}


def _batch_workspace(robot: DeltaRobot, p: np.ndarray, cond_max: float) -> tuple[np.ndarray, dict]:
    """Vectorised `robot.workspace_violation(p) is None` for points (N,3); also returns the kinematics."""
    kin = _batch_kinematics(robot, p)
    P = robot.params
    ok = kin["reach"].copy()
    q = np.where(ok[:, None], kin["q"], 0.0)
    ok &= np.all((q >= P.q_min) & (q <= P.q_max), axis=1)
    s = np.where(ok[:, None, None], kin["s"], np.eye(3)[None])
    cp = np.linalg.cond(s / P.l)
    adq = np.abs(np.where(ok[:, None], kin["sn"], 1.0)) / P.l
    cq = np.where(adq.min(axis=1) > 0, adq.max(axis=1) / np.maximum(adq.min(axis=1), 1e-300), np.inf)
    cond = np.maximum(cp, cq)
    kin["cond"] = np.where(ok, cond, np.inf)
    ok &= (cp <= cond_max) & (cq <= cond_max)
    return ok, kin


def reachable(robot: DeltaRobot, points: np.ndarray, cond_max: float = 20.0) -> np.ndarray:
    """Boolean mask of points (N,3) that are usable poses (same test as robot.workspace_violation)."""
    return _batch_workspace(robot, np.atleast_2d(np.asarray(points, float)), cond_max)[0]


def inverse_dynamics(
    robot: DeltaRobot, p: np.ndarray, pd: np.ndarray, pdd: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Slider forces along Cartesian trajectories, vectorised over N samples (arrays (N,3)).

    q = IK(p), qd = J^{-1} pd, qdd = J^{-1}(pdd - Jdot qd), tau = M(q) qdd + C(q,qd) qd + G(q)
    with the analytical model of robot.py (M = m_q I + m_p J^T J, C = m_p J^T Jdot,
    G = -m_q g sin(beta) 1 + m_p g J^T e_z).  Returns (tau, q, qd, qdd).
    """
    P = robot.params
    kin = _batch_kinematics(robot, p)
    if not np.all(kin["reach"]):
        k = int(np.argmin(kin["reach"]))
        raise WorkspaceError(robot.workspace_violation(p[k]) or f"point {p[k]} is unreachable")
    S, sn, q = kin["s"], kin["sn"], kin["q"]
    eye = np.eye(3)[None]
    J = -np.linalg.solve(S, sn[:, :, None] * eye)  # J = -J_p^{-1} diag(s.n)
    qd = np.linalg.solve(J, pd[:, :, None])[:, :, 0]
    sd = (J @ qd[:, :, None])[:, None, :, 0] + qd[:, :, None] * robot.n[None]
    Jd = -np.linalg.solve(S, sd @ J + np.einsum("kij,ij->ki", sd, robot.n)[:, :, None] * eye)
    qdd = np.linalg.solve(J, (pdd - (Jd @ qd[:, :, None])[:, :, 0])[:, :, None])[:, :, 0]
    JT = np.swapaxes(J, 1, 2)
    M = P.m_q * eye + P.m_p * JT @ J
    C = P.m_p * JT @ Jd
    G = -P.m_q * P.g * math.sin(P.beta) + P.m_p * P.g * J[:, 2, :]
    tau = (M @ qdd[:, :, None])[:, :, 0] + (C @ qd[:, :, None])[:, :, 0] + G
    return tau, q, qd, qdd


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:.4f}" for x in np.asarray(v, float).ravel()) + ")"


def check_feasibility(
    times: np.ndarray,
    points: np.ndarray,
    robot: DeltaRobot,
    obstacles: list[Obstacle],
    margin: float,
    z0: float,
    cond_max: float = 20.0,
    force_headroom: float = 0.1,
    n_samples: int = 10000,
    force_limit: float = FORCE_LIMIT,
) -> FeasibilityReport:
    """Check the clamped spline through (times, points) on ``n_samples`` equally spaced times.

    Every sample must be a usable pose (reachable, sliders in [q_min, q_max], cond J_p and
    cond J_q <= cond_max: WorkspaceError), lie in the plane z = z0 and keep a clearance >= margin
    from every obstacle (PlanningError), and need slider forces |tau_i| <= force_limit (1 - headroom)
    by inverse dynamics of the analytical model (PlanningError).  Messages name the time, point
    and limit.
    """
    if not 0.0 <= force_headroom < 1.0:
        raise PlanningError(f"force_headroom must be in [0, 1), got {force_headroom!r}")
    traj = PlannedTrajectory(times, points)
    t = np.linspace(traj.t0, traj.tf, int(n_samples))
    p, pd, pdd = traj.position(t), traj.velocity(t), traj.acceleration(t)

    ok, kin = _batch_workspace(robot, p, cond_max)
    if not np.all(ok):
        k = int(np.argmin(ok))
        why = robot.workspace_violation(p[k], cond_max) or f"point {_fmt(p[k])} m fails the workspace test"
        raise WorkspaceError(f"trajectory leaves the usable workspace at t={t[k]:.3f} s: {why}")
    dz = np.abs(p[:, 2] - z0)
    if dz.max() > 1e-9:
        k = int(np.argmax(dz))
        raise PlanningError(f"trajectory leaves the working plane z0={z0} m at t={t[k]:.3f} s: point {_fmt(p[k])} m")

    cl = clearance(p[:, :2], list(obstacles))
    if cl.shape[1]:
        kmin, jmin = np.unravel_index(int(np.argmin(cl)), cl.shape)
        min_cl = float(cl[kmin, jmin])
        if min_cl < margin - CLEARANCE_TOL:
            raise PlanningError(
                f"trajectory violates the safety margin at t={t[kmin]:.3f} s: point {_fmt(p[kmin])} m is "
                f"{min_cl * 1e3:.3f} mm from obstacle {jmin + 1} ({obstacles[jmin].describe()}), "
                f"below the margin {margin * 1e3:.3f} mm"
            )
    else:
        kmin, min_cl = 0, math.inf

    tau, q, _, _ = inverse_dynamics(robot, p, pd, pdd)
    _crosscheck(robot, p, pd, pdd, tau, [int(np.argmax(np.abs(tau).max(axis=1))), 0, len(t) // 2, len(t) - 1])
    allowed = force_limit * (1.0 - force_headroom)
    ft = np.abs(tau).max(axis=1)
    kf = int(np.argmax(ft))
    if ft[kf] > allowed:
        i = int(np.argmax(np.abs(tau[kf])))
        raise PlanningError(
            f"trajectory needs too much actuator force at t={t[kf]:.3f} s, point {_fmt(p[kf])} m: "
            f"|tau_{i + 1}| = {ft[kf]:.2f} N > {allowed:.1f} N (saturation {force_limit:g} N with "
            f"{force_headroom:.0%} headroom); slow down (longer duration or lower v_max/a_max)"
        )
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    return FeasibilityReport(
        n_samples=len(t),
        t_span=(traj.t0, traj.tf),
        margin=float(margin),
        min_clearance=min_cl,
        min_clearance_time=float(t[kmin]),
        min_clearance_point=p[kmin].copy(),
        max_force=float(ft[kf]),
        max_force_time=float(t[kf]),
        force_allowed=allowed,
        force_limit=float(force_limit),
        max_cond=float(kin["cond"].max()),
        cond_max=float(cond_max),
        q_range=(float(q.min()), float(q.max())),
        max_speed=float(np.linalg.norm(pd, axis=1).max()),
        max_accel=float(np.linalg.norm(pdd, axis=1).max()),
        spline_length=float(seg.sum()),
    )


def _crosscheck(robot: DeltaRobot, p, pd, pdd, tau, ks: list[int]) -> None:
    """Guard the vectorised inverse dynamics against robot.py's own methods at a few samples."""
    for k in ks:
        q = robot.inverse_kinematics(p[k])
        J = robot.jacobian(q, p[k])
        qd = np.linalg.solve(J, pd[k])
        Jd = robot.jacobian_dot(q, qd, p[k])
        qdd = np.linalg.solve(J, pdd[k] - Jd @ qd)
        M, C, G = robot.dynamics(q, qd)
        ref = M @ qdd + C @ qd + G
        if not np.allclose(ref, tau[k], rtol=1e-6, atol=1e-6):
            raise RuntimeError(f"vectorised inverse dynamics disagrees with DeltaRobot.dynamics: {tau[k]} vs {ref}")


# ==========================================================================================
# scenario [trajectory] table
# ==========================================================================================
_TRAJ_KEYS = {
    "mode": '"obstacles"',
    "z0": "a number (m), the working plane",
    "start": "a list of 2 numbers [x, y] (m)",
    "goal": "a list of 2 numbers [x, y] (m)",
    "margin": "a number >= 0 (m)",
    "duration": "a number > 0 (s)",
    "v_max": "a number > 0 (m/s)",
    "a_max": "a number > 0 (m/s^2)",
    "hold": "a number >= 0 (s)",
    "n_points": "an integer >= 4",
    "buffer": "a number >= 0 (m)",
    "cond_max": "a number > 1",
    "force_headroom": "a number in [0, 1)",
    "obstacles": "an array of tables [[trajectory.obstacles]]",
}
_OBST_KEYS = {
    "circle": {"type", "center", "radius"},
    "polygon": {"type", "vertices"},
    "cylinder": {"type", "center", "radius", "z_range"},
    "box": {"type", "center", "size", "yaw_deg", "z_range"},
}


def _num(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(float(x))


def _vec(x: object, n: int) -> bool:
    return isinstance(x, list) and len(x) == n and all(_num(v) for v in x)


def parse_obstacles(items: object, source: str, z0: float) -> list[Obstacle]:
    """Validate ``[[trajectory.obstacles]]`` and cut 3-D shapes with the plane z = z0."""
    if not isinstance(items, list) or not all(isinstance(it, dict) for it in items):
        raise ConfigError(f"{source}: key 'trajectory.obstacles' must be {_TRAJ_KEYS['obstacles']}")
    out: list[Obstacle] = []
    for i, it in enumerate(items):
        where = f"{source}: trajectory.obstacles[{i}]"
        typ = it.get("type")
        if typ not in _OBST_KEYS:
            raise ConfigError(f"{where}: key 'type' must be one of {sorted(_OBST_KEYS)}, got {typ!r}")
        extra = set(it) - _OBST_KEYS[typ]
        if extra:
            raise ConfigError(
                f"{where}: unknown key(s) {sorted(extra)} for a {typ} (expected {sorted(_OBST_KEYS[typ])})"
            )
        for k in _OBST_KEYS[typ] - {"type", "yaw_deg", "z_range"}:
            if k not in it:
                raise ConfigError(f"{where}: missing key '{k}'")
        if "z_range" in it:
            zr = it["z_range"]
            if not (_vec(zr, 2) and zr[0] < zr[1]):
                raise ConfigError(f"{where}: key 'z_range' must be [z_min, z_max] with z_min < z_max, got {zr!r}")
            if not zr[0] <= z0 <= zr[1]:
                continue  # does not reach the working plane
        if "center" in it and not _vec(it["center"], 2):
            raise ConfigError(f"{where}: key 'center' must be a list of 2 numbers [x, y] (m), got {it['center']!r}")
        try:
            if typ in ("circle", "cylinder"):
                r = it["radius"]
                if not (_num(r) and r > 0):
                    raise ConfigError(f"{where}: key 'radius' must be a number > 0 (m), got {r!r}")
                out.append(Circle(tuple(it["center"]), float(r)))
            elif typ == "polygon":
                v = it["vertices"]
                if not (isinstance(v, list) and len(v) >= 3 and all(_vec(p, 2) for p in v)):
                    raise ConfigError(f"{where}: key 'vertices' must be a list of >= 3 points [x, y] (m), got {v!r}")
                out.append(Polygon(np.array(v, float)))
            else:
                sz, yaw = it["size"], it.get("yaw_deg", 0.0)
                if not (_vec(sz, 2) and sz[0] > 0 and sz[1] > 0):
                    raise ConfigError(f"{where}: key 'size' must be [sx, sy] > 0 (m), got {sz!r}")
                if not _num(yaw):
                    raise ConfigError(f"{where}: key 'yaw_deg' must be a number (deg), got {yaw!r}")
                c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
                half = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * np.array(sz) / 2
                v = half @ np.array([[c, s], [-s, c]]) + np.array(it["center"], float)
                out.append(Polygon(v))
        except PlanningError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    return out


def trajectory_from_config(cfg: dict, robot: DeltaRobot, source: str) -> tuple[np.ndarray, np.ndarray, dict]:
    """Plan the ``[trajectory]`` table of a scenario in "obstacles" mode.

    Returns (times (n,), points (n,3), info): the accuracy points, times[0] = hold (the reference
    rests at the start before that; use info["trajectory"], a PlannedTrajectory, or clamp t to
    [times[0], times[-1]] and build a clamped CubicSpline), and info with "path" (PlannedPath),
    "report" (FeasibilityReport), "trajectory", "obstacles", "z0", "margin", "buffer", "hold",
    "duration", "length".  Errors (DeltaFTCError subclasses) name ``source`` and the key.
    """
    if not isinstance(cfg, dict):
        raise ConfigError(f"{source}: [trajectory] must be a table")
    if cfg.get("mode") != "obstacles":
        raise ConfigError(
            f"{source}: key 'trajectory.mode' must be \"obstacles\" for obstacle planning, got {cfg.get('mode')!r}"
        )
    unknown = set(cfg) - set(_TRAJ_KEYS)
    if unknown:
        raise ConfigError(
            f"{source}: unknown key(s) {sorted('trajectory.' + k for k in unknown)} in [trajectory] "
            f'(mode "obstacles" takes {sorted(_TRAJ_KEYS)})'
        )

    def bad(key: str) -> ConfigError:
        return ConfigError(f"{source}: key 'trajectory.{key}' must be {_TRAJ_KEYS[key]}, got {cfg.get(key)!r}")

    for key in ("z0", "start", "goal", "margin"):
        if key not in cfg:
            raise ConfigError(f"{source}: missing key 'trajectory.{key}' ({_TRAJ_KEYS[key]})")
    if not _num(cfg["z0"]):
        raise bad("z0")
    for key in ("start", "goal"):
        if not _vec(cfg[key], 2):
            raise bad(key)
    if not (_num(cfg["margin"]) and cfg["margin"] >= 0):
        raise bad("margin")
    opt: dict[str, float | None] = {}
    for key, lo, strict in (
        ("duration", 0, True),
        ("v_max", 0, True),
        ("a_max", 0, True),
        ("buffer", 0, False),
        ("hold", 0, False),
        ("cond_max", 1, True),
    ):
        v = cfg.get(key)
        if v is not None and not (_num(v) and (v > lo if strict else v >= lo)):
            raise bad(key)
        opt[key] = None if v is None else float(v)
    if all(opt[k] is None for k in ("duration", "v_max", "a_max")):
        raise ConfigError(f"{source}: [trajectory] needs 'duration' (s) or 'v_max' (m/s) and/or 'a_max' (m/s^2)")
    fh = cfg.get("force_headroom", 0.1)
    if not (_num(fh) and 0 <= fh < 1):
        raise bad("force_headroom")
    n_points = cfg.get("n_points")
    if n_points is not None and not (isinstance(n_points, int) and not isinstance(n_points, bool) and n_points >= 4):
        raise bad("n_points")
    z0 = float(cfg["z0"])
    margin = float(cfg["margin"])
    buffer = DEFAULT_BUFFER if opt["buffer"] is None else opt["buffer"]
    hold = opt["hold"] or 0.0
    cond_max = opt["cond_max"] or 20.0
    obstacles = parse_obstacles(cfg.get("obstacles", []), source, z0)
    start = np.array(cfg["start"], float)
    goal = np.array(cfg["goal"], float)
    for key, xy in (("start", start), ("goal", goal)):
        why = robot.workspace_violation(np.array([xy[0], xy[1], z0]), cond_max)
        if why is not None:
            raise ConfigError(f"{source}: key 'trajectory.{key}' = {cfg[key]} (z0 = {z0}) is not a usable pose: {why}")
        for j, d in enumerate(clearance(xy[None, :], obstacles)[0]):
            if d < margin:
                raise ConfigError(
                    f"{source}: key 'trajectory.{key}' = {cfg[key]} is {d * 1e3:.2f} mm from obstacle {j + 1} "
                    f"({obstacles[j].describe()}), closer than the margin {margin * 1e3:.2f} mm"
                )
            buffer = min(buffer, max(0.0, float(d) - margin))  # the end points must stay outside
    try:
        path = plan_path(start, goal, obstacles, margin + buffer)
        times, points = make_trajectory(path, z0, opt["duration"], opt["v_max"], opt["a_max"], n_points, t0=hold)
        report = check_feasibility(times, points, robot, obstacles, margin, z0, cond_max, float(fh))
    except DeltaFTCError as exc:
        msg = str(exc)
        if buffer > 0 and isinstance(exc, PlanningError) and "walls it off" in msg:
            msg += f" (planned with margin + buffer = {margin + buffer} m)"
        raise type(exc)(f"{source}: [trajectory]: {msg}") from None
    info = {
        "path": path,
        "report": report,
        "trajectory": PlannedTrajectory(times, points),
        "obstacles": obstacles,
        "z0": z0,
        "margin": margin,
        "buffer": buffer,
        "hold": hold,
        "duration": float(times[-1] - times[0]),
        "length": path.length,
    }
    return times, points, info


# ==========================================================================================
# plotting
# ==========================================================================================
_SLICE_CACHE: dict[tuple[int, float, float], tuple[DeltaRobot, tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}


def _workspace_slice(robot: DeltaRobot, z0: float, cond_max: float, n: int = 241):
    """Grid (X, Y) over +-0.32 m and the usable-pose mask in the plane z0 (cached per robot)."""
    key = (id(robot), float(z0), float(cond_max))
    hit = _SLICE_CACHE.get(key)
    if hit is not None and hit[0] is robot:
        return hit[1]
    g = np.linspace(-0.32, 0.32, n)
    X, Y = np.meshgrid(g, g)
    ok = reachable(robot, np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, z0)]), cond_max).reshape(X.shape)
    _SLICE_CACHE.clear()
    _SLICE_CACHE[key] = (robot, (X, Y, ok))
    return X, Y, ok


def plot_plan(
    ax,
    robot: DeltaRobot,
    z0: float,
    obstacles: list[Obstacle],
    margin: float,
    path: PlannedPath | None = None,
    times: np.ndarray | None = None,
    points: np.ndarray | None = None,
    actual_paths: dict[str, np.ndarray] | None = None,
    cond_max: float = 20.0,
    zoom: bool = True,
    title: str | None = None,
):
    """Draw the working plane z = z0 (axes in mm): the usable-workspace slice (shaded outside),
    the obstacles (grey) and their margins (dashed), the exact planned path, the spline through
    the accuracy points (dots) and optional end-effector paths ``actual_paths`` {label: (k,2) m}.
    ``zoom``: limits around the path and obstacles (else the whole workspace slice)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    from matplotlib.patches import Polygon as MplPolygon

    mm = 1e3
    X, Y, ok = _workspace_slice(robot, z0, cond_max)
    g = X[0]
    ax.contourf(X * mm, Y * mm, (~ok).astype(float), levels=[0.5, 1.5], colors=["#f4c7c3"], zorder=0)
    if ok.any() and not ok.all():
        ax.contour(X * mm, Y * mm, ok.astype(float), levels=[0.5], colors=["#c0392b"], linewidths=1.0, zorder=1)
    handles = [
        Patch(
            facecolor="#f4c7c3",
            edgecolor="#c0392b",
            label=f"not usable (unreachable, slider range, cond > {cond_max:g})",
        )
    ]

    for g_ in grow(list(obstacles), margin):
        src = g_.source
        if isinstance(src, Circle):
            a = np.linspace(0, 2 * np.pi, 200)
            xy = np.array(src.center) + src.radius * np.stack([np.cos(a), np.sin(a)], axis=1)
        else:
            xy = src.vertices
        ax.add_patch(MplPolygon(xy * mm, closed=True, facecolor="0.55", edgecolor="0.2", zorder=2))
        c = xy.mean(axis=0) * mm
        ax.text(c[0], c[1], str(g_.index + 1), ha="center", va="center", color="white", fontsize=9, zorder=3)
        if margin > 0:
            b = g_.boundary()
            ax.plot(b[:, 0] * mm, b[:, 1] * mm, "--", color="0.3", lw=1.0, zorder=2)
    if obstacles:
        handles.append(Patch(facecolor="0.55", edgecolor="0.2", label="obstacle"))
        if margin > 0:
            handles.append(Line2D([], [], ls="--", color="0.3", label=f"safety margin {margin * mm:g} mm"))

    extent = []
    if path is not None:
        w = path.waypoints
        ax.plot(w[:, 0] * mm, w[:, 1] * mm, "-", color="k", lw=2.2, zorder=4)
        handles.append(Line2D([], [], color="k", lw=2.2, label=f"shortest path ({path.length * mm:.1f} mm)"))
        extent.append(w)
    if times is not None and points is not None:
        traj = PlannedTrajectory(times, points)
        pp = traj.position(np.linspace(traj.t0, traj.tf, 2000))
        ax.plot(pp[:, 0] * mm, pp[:, 1] * mm, "-", color="#f1c40f", lw=1.0, zorder=5)
        step = max(1, len(points) // 40)
        ax.plot(points[::step, 0] * mm, points[::step, 1] * mm, "o", ms=3, color="#e67e22", zorder=6)
        handles.append(
            Line2D(
                [],
                [],
                color="#f1c40f",
                lw=1.0,
                marker="o",
                ms=3,
                mfc="#e67e22",
                mec="#e67e22",
                label="spline + accuracy points" + (f" (every {step}th)" if step > 1 else ""),
            )
        )
        extent.append(points[:, :2])
        ends = points[[0, -1], :2]
    elif path is not None:
        ends = np.array([path.start, path.goal])
    else:
        ends = None
    colors = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#8c564b", "#17becf"]
    for i, (label, xy) in enumerate((actual_paths or {}).items()):
        xy = np.asarray(xy, float)
        ax.plot(xy[:, 0] * mm, xy[:, 1] * mm, "-", color=colors[i % len(colors)], lw=1.2, zorder=7)
        handles.append(Line2D([], [], color=colors[i % len(colors)], lw=1.2, label=label))
        extent.append(xy[:, :2])
    if ends is not None:
        ax.plot(*(ends[0] * mm), marker="s", ms=8, color="#27ae60", zorder=8, ls="none")
        ax.plot(*(ends[1] * mm), marker="*", ms=13, color="#8e44ad", zorder=8, ls="none")
        handles += [
            Line2D([], [], marker="s", ms=8, color="#27ae60", ls="none", label="start P0"),
            Line2D([], [], marker="*", ms=13, color="#8e44ad", ls="none", label="goal Pf"),
        ]
    for g_ in grow(list(obstacles), margin):
        extent.append(g_.boundary(60))
    if zoom and extent:
        allp = np.concatenate(extent)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        pad = 0.15 * max(hi - lo) + 0.01
        ax.set_xlim((lo[0] - pad) * mm, (hi[0] + pad) * mm)
        ax.set_ylim((lo[1] - pad) * mm, (hi[1] + pad) * mm)
    else:
        ax.set_xlim(g[0] * mm, g[-1] * mm)
        ax.set_ylim(g[0] * mm, g[-1] * mm)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(title or f"working plane z0 = {z0 * mm:g} mm")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=3, fontsize=8, frameon=False)
    return ax


# ==========================================================================================
# CLI: deltaftc plan
# ==========================================================================================
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "scenario",
        nargs="?",
        default=None,
        help='scenario TOML with a [trajectory] table in mode "obstacles" '
        "(default: scenarios/paper.toml, or scenarios/plan_example.toml while that does not exist)",
    )
    parser.add_argument(
        "--out", default="out/plan", help="output folder for plan.png and plan.json (default: out/plan)"
    )


def load_trajectory_table(path: Path) -> dict:
    data = read_toml(path, "scenario file")
    if "trajectory" not in data:
        raise ConfigError(f"{path}: missing table [trajectory]")
    return data["trajectory"]


def _points_from_config(cfg: dict, robot: DeltaRobot, source: str) -> tuple[np.ndarray, np.ndarray, dict]:
    """A ``mode = "points"`` table (times, points, z0): no planning, the feasibility check only."""
    times, pts, z0 = cfg.get("times"), cfg.get("points"), cfg.get("z0")
    if z0 is not None and not _num(z0):
        raise ConfigError(f"{source}: key 'trajectory.z0' must be a number (m), got {z0!r}")
    if not (isinstance(times, list) and len(times) >= 2 and all(_num(t) for t in times)):
        raise ConfigError(f"{source}: key 'trajectory.times' must be a list of >= 2 times (s), got {times!r}")
    if not (isinstance(pts, list) and len(pts) == len(times)):
        raise ConfigError(f"{source}: key 'trajectory.points' must be a list of {len(times)} points (one per time)")
    arr = []
    for i, p in enumerate(pts):
        if not (_vec(p, 3) or (_vec(p, 2) and z0 is not None)):
            raise ConfigError(
                f"{source}: key 'trajectory.points'[{i}] must be [x, y, z] (or [x, y] with z0), got {p!r}"
            )
        arr.append([p[0], p[1], p[2] if len(p) == 3 else z0])
    t_arr, p_arr = np.array(times, float), np.array(arr, float)
    if np.any(np.diff(t_arr) <= 0):
        raise ConfigError(f"{source}: key 'trajectory.times' must increase strictly, got {times}")
    if np.ptp(p_arr[:, 2]) > 1e-12:
        raise ConfigError(f"{source}: `deltaftc plan` checks planar trajectories only (all points at one z)")
    z = float(p_arr[0, 2])
    try:
        report = check_feasibility(t_arr, p_arr, robot, [], 0.0, z, float(cfg.get("cond_max", 20.0)))
    except DeltaFTCError as exc:
        raise type(exc)(f"{source}: [trajectory]: {exc}") from None
    info = {
        "path": None,
        "report": report,
        "obstacles": [],
        "z0": z,
        "margin": 0.0,
        "buffer": 0.0,
        "hold": float(t_arr[0]),
        "duration": float(t_arr[-1] - t_arr[0]),
        "length": report.spline_length,
    }
    return t_arr, p_arr, info


def run(args: argparse.Namespace) -> int:
    if args.scenario is not None:
        scen = scenario_path(args.scenario)
        cfg = load_trajectory_table(scen)
    else:
        scen = DEFAULT_SCENARIO
        cfg = load_trajectory_table(scen) if scen.exists() else None
        if cfg is None or cfg.get("mode") != "obstacles":
            why = "not found" if cfg is None else 'has no obstacles (mode is not "obstacles")'
            print(f"note: {DEFAULT_SCENARIO} {why}; using {EXAMPLE_SCENARIO}")
            scen = EXAMPLE_SCENARIO
            cfg = load_trajectory_table(scen)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")
    if not isinstance(cfg, dict):
        raise ConfigError(f"{scen}: 'trajectory' must be a table")
    robot = DeltaRobot.default()
    mode = cfg.get("mode", "points")
    if mode == "obstacles":
        times, points, info = trajectory_from_config(cfg, robot, str(scen))
    elif mode == "points":
        times, points, info = _points_from_config(cfg, robot, str(scen))
    else:
        raise ConfigError(f'{scen}: key \'trajectory.mode\' must be "obstacles" or "points", got {mode!r}')
    path: PlannedPath | None = info["path"]
    rep: FeasibilityReport = info["report"]

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(14, 6.6), constrained_layout=True)
    common = dict(path=path, times=times, points=points, cond_max=rep.cond_max)
    what = f"planned path {path.length * 1e3:.1f} mm" if path else f"spline {rep.spline_length * 1e3:.1f} mm"
    clr = f"min clearance {rep.min_clearance * 1e3:.2f} mm, " if math.isfinite(rep.min_clearance) else ""
    plot_plan(
        axes[0],
        robot,
        info["z0"],
        info["obstacles"],
        info["margin"],
        zoom=False,
        title=f"usable workspace slice, z0 = {info['z0'] * 1e3:g} mm",
        **common,
    )
    plot_plan(
        axes[1],
        robot,
        info["z0"],
        info["obstacles"],
        info["margin"],
        zoom=True,
        title=f"{what} in {info['duration']:g} s, {clr}max |tau| {rep.max_force:.1f} N",
        **common,
    )
    doc = {
        "scenario": str(scen),
        "mode": mode,
        "z0": info["z0"],
        "margin": info["margin"],
        "buffer": info["buffer"],
        "hold": info["hold"],
        "duration": info["duration"],
        "obstacles": [o.to_dict() for o in info["obstacles"]],
        "path": path.to_dict() if path else None,
        "accuracy_points": {"times": times.tolist(), "points": points.tolist()},
        "feasibility": rep.to_dict(),
    }
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "plan.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    (out / "plan.json").write_text(json.dumps(doc, indent=1) + "\n")

    print(f"scenario        {scen} (mode {mode})")
    if path is not None:
        straight = float(np.linalg.norm(path.goal - path.start))
        n_arcs = sum(isinstance(p, Arc) for p in path.pieces)
        print(
            f"path length     {path.length:.4f} m (straight line {straight:.4f} m; "
            f"{len(path.pieces) - n_arcs} segments, {n_arcs} arcs; grown by margin {info['margin']} m "
            f"+ buffer {info['buffer']} m)"
        )
    print(f"spline length   {rep.spline_length:.4f} m")
    print(f"accuracy points {len(times)} over t = {times[0]:g} .. {times[-1]:g} s")
    if math.isfinite(rep.min_clearance):
        print(f"min clearance   {rep.min_clearance:.5f} m at t={rep.min_clearance_time:.3f} s (margin {rep.margin} m)")
    print(
        f"max |tau|       {rep.max_force:.2f} N at t={rep.max_force_time:.3f} s "
        f"(allowed {rep.force_allowed:.1f} N of {rep.force_limit:g} N)"
    )
    print(f"max cond        {rep.max_cond:.2f} (limit {rep.cond_max:g})")
    print(f"slider range    {rep.q_range[0]:.4f} .. {rep.q_range[1]:.4f} m")
    print(f"peak speed      {rep.max_speed:.3f} m/s, peak accel {rep.max_accel:.3f} m/s^2")
    print(f"wrote           {out / 'plan.png'}, {out / 'plan.json'}")
    return 0
