"""Exact shortest path around grown obstacles in the working plane (paper §7).

Shortest paths among disjoint convex obstacles grown by a disc consist of straight segments
tangent to the grown boundaries and arcs along them.  Every grown obstacle is the convex hull
of discs of equal radius rho (a circle: one disc of radius r + margin; a polygon: one disc of
radius margin at each vertex, whose common outer tangents are the offset edges), so the graph
is built from the bitangents of all those discs, kept where they do not enter any grown
obstacle, and the arcs between consecutive tangent points on each disc, kept where they lie
on the hull boundary (inside the vertex's normal cone) and outside every other obstacle.
Dijkstra on that graph gives the exact minimum length (up to floating point).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from deltaftc.scenario.obstacles import (
    GEOM_TOL,
    GrownObstacle,
    Obstacle,
    PlanningError,
    edge_normals,
    grow,
    point_segment_distance,
    vertex_cones,
)

_ANG_TOL = 1e-7  # rad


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
            d = point_segment_distance(g.core[0][None, :], P, Q)
            blocked |= d < g.rho - tol
            continue
        v = g.core
        n, b = edge_normals(v)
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
                point_segment_distance(v[None, :, :], P[:, None, :], Q[:, None, :]).min(axis=1),
                np.minimum(
                    point_segment_distance(P[:, None, :], A[None], B[None]).min(axis=1),
                    point_segment_distance(Q[:, None, :], A[None], B[None]).min(axis=1),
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
            for v, a0, span in vertex_cones(g.core):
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
