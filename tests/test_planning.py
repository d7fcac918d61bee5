"""Obstacle-avoiding path planning (paper §7): exact shortest paths, splines, feasibility, CLI."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from deltaftc import cli
from deltaftc.errors import ConfigError, DeltaFTCError, PlanningError, WorkspaceError
from deltaftc.model.kinematics import inverse_dynamics, reachable
from deltaftc.model.robot import DeltaRobot
from deltaftc.scenario.feasibility import check_feasibility
from deltaftc.scenario.obstacles import Circle, Polygon
from deltaftc.scenario.planning import EXAMPLE_SCENARIO, make_trajectory, trajectory_from_config
from deltaftc.scenario.shortest_path import Arc, plan_path
from deltaftc.scenario.trajectory import Trajectory

Z0 = -0.42
REL = 5e-3  # the planned length is within 0.5 % of the exact shortest path


@pytest.fixture(scope="module")
def robot() -> DeltaRobot:
    return DeltaRobot.default()


def example_cfg() -> dict:
    return tomllib.loads(EXAMPLE_SCENARIO.read_text())["trajectory"]


# ------------------------------------------------------------------------------------------
# independent references
# ------------------------------------------------------------------------------------------
def _seg_point_dist(P, Q, c):
    """Distance of point c to each segment P[k]-Q[k]."""
    d = Q - P
    den = np.maximum(np.einsum("...j,...j->...", d, d), 1e-300)
    t = np.clip(np.einsum("...j,...j->...", c - P, d) / den, 0, 1)
    return np.linalg.norm(P + t[..., None] * d - c, axis=-1)


def dense_visibility_circles(start, goal, discs, n=360):
    """Shortest path on a visibility graph of points on polygons circumscribing the grown discs.

    Every chord between neighbouring points stays outside its disc, so the result is a feasible
    polyline: an upper bound that converges to the exact length (error ~ (1/cos(pi/n) - 1))."""
    pts = [np.asarray(start, float), np.asarray(goal, float)]
    a = 2 * np.pi * np.arange(n) / n
    for c, rho in discs:
        ring = np.asarray(c) + rho / math.cos(math.pi / n) * np.stack([np.cos(a), np.sin(a)], axis=1)
        keep = np.all([np.linalg.norm(ring - np.asarray(c2), axis=1) > rho2 for c2, rho2 in discs], axis=0)
        pts.extend(ring[keep])
    P = np.array(pts)
    A = P[:, None, :].repeat(len(P), 1)
    B = P[None, :, :].repeat(len(P), 0)
    ok = np.ones((len(P), len(P)), bool)
    for c, rho in discs:
        ok &= _seg_point_dist(A, B, np.asarray(c, float)) >= rho - 1e-12
    W = np.where(ok, np.linalg.norm(A - B, axis=-1), 0.0)
    return float(dijkstra(W, indices=0)[1])


def _inside_convex(v, pts, eps=1e-9):
    """Points strictly inside the CCW convex polygon v (deeper than eps), by edge cross products."""
    e0, e1 = v, np.roll(v, -1, axis=0)
    ed = e1 - e0
    L = np.linalg.norm(ed, axis=1)
    cr = (ed[None, :, 0] * (pts[:, None, 1] - e0[None, :, 1]) - ed[None, :, 1] * (pts[:, None, 0] - e0[None, :, 0])) / L
    return np.all(cr > eps, axis=1)


def vertex_visibility_polygon(start, goal, v):
    """Classic visibility graph over the vertices of one convex polygon (margin 0): exact."""
    v = np.asarray(v, float)
    area = 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    if area < 0:
        v = v[::-1]
    P = np.vstack([start, goal, v])
    W = np.zeros((len(P), len(P)))
    s = np.linspace(0, 1, 401)[1:-1]
    for i in range(len(P)):
        for j in range(i + 1, len(P)):
            samples = P[i] + s[:, None] * (P[j] - P[i])
            if not np.any(_inside_convex(v, samples)):
                W[i, j] = W[j, i] = np.linalg.norm(P[j] - P[i])
    return float(dijkstra(W, indices=0)[1])


def circumscribed(ob, m, step_deg=5.0):
    """CCW convex polygon containing the obstacle grown by m, with vertices within (1/cos(step/2) - 1) of it."""
    d = math.radians(step_deg)
    if isinstance(ob, Circle):
        n = int(math.ceil(2 * math.pi / d))
        a = 2 * math.pi * np.arange(n) / n
        R = (ob.radius + m) / math.cos(math.pi / n)
        return np.array(ob.center) + R * np.stack([np.cos(a), np.sin(a)], axis=1)
    v = ob.vertices
    if m == 0:
        return v
    e = np.roll(v, -1, axis=0) - v
    nrm = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]
    pts = []
    for j in range(len(v)):
        a0 = math.atan2(nrm[j - 1][1], nrm[j - 1][0])
        span = (math.atan2(nrm[j][1], nrm[j][0]) - a0) % (2 * math.pi)
        k = max(1, int(math.ceil(span / d)))
        R = m / math.cos(span / k / 2)
        # tangent-point polygon: vertices at the intersections of tangent lines at angles a0 + i span/k
        a = a0 + span / k * (np.arange(k) + 0.5)
        pts += list(v[j] + R * np.stack([np.cos(a), np.sin(a)], axis=1))
    return np.array(pts)


def sat_blocked(P, Q, poly, eps=1e-12):
    """Segments P[k]-Q[k] whose interiors overlap the convex polygon's interior (separating axes)."""
    e = np.roll(poly, -1, axis=0) - poly
    ax = np.stack([e[:, 1], -e[:, 0]], axis=1)
    ax /= np.linalg.norm(ax, axis=1)[:, None]
    pp = poly @ ax.T  # (n, a)
    lo, hi = pp.min(0), pp.max(0)
    sp, sq = P @ ax.T, Q @ ax.T  # (k, a)
    sep = np.any((np.maximum(sp, sq) <= lo + eps) | (np.minimum(sp, sq) >= hi - eps), axis=1)
    d = Q - P
    nrm = np.stack([-d[:, 1], d[:, 0]], axis=1)
    nrm /= np.linalg.norm(nrm, axis=1)[:, None] + 1e-300
    out = np.empty(len(P), bool)
    for c in range(0, len(P), 4096):
        sl = slice(c, c + 4096)
        pr = nrm[sl] @ poly.T  # (k, n)
        s0 = np.einsum("kj,kj->k", nrm[sl], P[sl])
        sep_n = (s0 <= pr.min(1) + eps) | (s0 >= pr.max(1) - eps)
        out[sl] = ~(sep[sl] | sep_n)
    return out


def sat_reference(start, goal, obstacles, m):
    """Exact shortest path around the circumscribed polygons (vertex visibility graph, SAT test)."""
    polys = [circumscribed(o, m) for o in obstacles]
    nodes = [np.array(start, float), np.array(goal, float)]
    for pg in polys:
        nodes.extend(pg)
    N = np.array(nodes)
    I, J = np.triu_indices(len(N), 1)
    blocked = np.zeros(len(I), bool)
    for pg in polys:
        blocked |= sat_blocked(N[I], N[J], pg)
    W = np.zeros((len(N), len(N)))
    L = np.linalg.norm(N[I] - N[J], axis=1)
    W[I[~blocked], J[~blocked]] = L[~blocked]
    W = W + W.T
    return float(dijkstra(W, indices=0)[1])


def exact_clearance(pts, obstacles):
    """Distance of points (k,2) to the nearest obstacle, computed independently of the planner."""
    out = np.full(len(pts), np.inf)
    for ob in obstacles:
        if isinstance(ob, Circle):
            d = np.linalg.norm(pts - np.array(ob.center), axis=1) - ob.radius
        else:
            v = ob.vertices
            d = np.min([_seg_point_dist(v[i], v[(i + 1) % len(v)], pts) for i in range(len(v))], axis=0)
            d = np.where(_inside_convex(v, pts, 0.0), -d, d)
        out = np.minimum(out, d)
    return out


# ------------------------------------------------------------------------------------------
# exact shortest paths: known answers
# ------------------------------------------------------------------------------------------
def test_straight_line_without_obstacles():
    p = plan_path((-0.1, -0.08), (0.12, 0.05), [], 0.01)
    assert p.length == pytest.approx(math.hypot(0.22, 0.13), rel=1e-12)
    assert len(p.pieces) == 1
    # an obstacle well off the line changes nothing
    p2 = plan_path((-0.1, -0.08), (0.12, 0.05), [Circle((0.0, 0.1), 0.02)], 0.01)
    assert p2.length == pytest.approx(p.length, rel=1e-12)


@pytest.mark.parametrize("a,r,m", [(0.1, 0.03, 0.01), (0.12, 0.05, 0.0), (0.08, 0.02, 0.02)])
def test_single_circle_tangent_arc_tangent(a, r, m):
    # start (-a, 0), goal (a, 0), disc of radius rho = r + m at the origin.  The tangent from the
    # start touches at an angle phi from the start direction with cos(phi) = rho / a (right
    # triangle start-centre-tangent point); the arc between the two tangent points spans
    # pi - 2 phi, so L = 2 sqrt(a^2 - rho^2) + rho (pi - 2 acos(rho / a)).
    rho = r + m
    exact = 2 * math.sqrt(a * a - rho * rho) + rho * (math.pi - 2 * math.acos(rho / a))
    p = plan_path((-a, 0.0), (a, 0.0), [Circle((0.0, 0.0), r)], m)
    assert p.length == pytest.approx(exact, rel=REL)
    assert p.length == pytest.approx(exact, rel=1e-9)  # the method is exact, not just within 0.5 %
    assert [type(x).__name__ for x in p.pieces] == ["Segment", "Arc", "Segment"]


def test_two_circles_symmetric_closed_form():
    # equal discs (radius rho) at (+-b, 0), start (-a, 0), goal (a, 0): tangent, arc of
    # pi/2 - acos(rho / D) (D = a - b), the common outer tangent y = rho of length 2b, arc, tangent.
    a, b, r, m = 0.14, 0.05, 0.025, 0.01
    rho, D = r + m, a - b
    exact = 2 * math.sqrt(D * D - rho * rho) + 2 * rho * (math.pi / 2 - math.acos(rho / D)) + 2 * b
    p = plan_path((-a, 0.0), (a, 0.0), [Circle((-b, 0.0), r), Circle((b, 0.0), r)], m)
    assert p.length == pytest.approx(exact, rel=1e-9)
    assert sum(isinstance(x, Arc) for x in p.pieces) == 2


@pytest.mark.parametrize(
    "discs",
    [
        [((-0.04, 0.01), 0.03), ((0.05, -0.02), 0.025)],  # path weaves between them (inner tangent)
        [((-0.02, 0.0), 0.03), ((0.03, 0.01), 0.03)],  # grown discs overlap: go around the union
    ],
)
def test_two_circles_vs_dense_visibility(discs):
    m = 0.01
    start, goal = (-0.12, -0.02), (0.12, 0.03)
    p = plan_path(start, goal, [Circle(c, r) for c, r in discs], m)
    ref = dense_visibility_circles(start, goal, [(c, r + m) for c, r in discs])
    assert p.length == pytest.approx(ref, rel=REL)
    assert p.length <= ref * (1 + 1e-9)  # the reference is a feasible polyline: never shorter
    assert p.length >= ref * (1 - 2e-4)  # ... and converges to the exact length


def test_square_closed_form():
    h, a = 0.02, 0.1
    sq = Polygon(np.array([[h, h], [-h, -h], [h, -h], [-h, h]]))  # any vertex order
    # margin 0: to the corner (-h, h), along the top edge, down to the goal
    assert plan_path((-a, 0), (a, 0), [sq], 0.0).length == pytest.approx(2 * math.hypot(a - h, h) + 2 * h, rel=1e-9)
    # margin m: tangent to the corner disc (radius m), arc, the offset edge y = h + m, arc, tangent
    m = 0.01
    D = math.hypot(a - h, h)
    heading = math.atan2(h, a - h) + math.asin(m / D)  # of the tangent segment; the arc turns it to 0
    exact = 2 * math.sqrt(D * D - m * m) + 2 * m * heading + 2 * h
    p = plan_path((-a, 0), (a, 0), [sq], m)
    assert p.length == pytest.approx(exact, rel=1e-9)
    assert [type(x).__name__ for x in p.pieces] == ["Segment", "Arc", "Segment", "Arc", "Segment"]


def test_polygon_margin0_vs_vertex_visibility_graph():
    v = np.array([[0.03, -0.05], [0.04, 0.03], [-0.02, 0.05], [-0.05, -0.01]])
    start, goal = (-0.1, -0.06), (0.11, 0.07)
    p = plan_path(start, goal, [Polygon(v)], 0.0)
    assert p.length == pytest.approx(vertex_visibility_polygon(start, goal, v), rel=1e-9)


def test_polygons_and_circles_vs_separating_axis_reference():
    # an independent exact method on slightly larger convex polygons (the grown obstacles'
    # circumscribed polygons): an upper bound within ~1e-3 of the exact length
    obst = [
        Polygon(np.array([[-0.01, -0.06], [0.04, -0.07], [0.05, -0.02], [0.0, -0.01]])),
        Circle((-0.06, -0.02), 0.03),
        Circle((0.035, 0.055), 0.025),
        Polygon(np.array([[0.06, 0.0], [0.09, 0.01], [0.07, 0.04]])),
    ]
    start, goal, m = (-0.1, -0.08), (0.12, 0.07), 0.008
    p = plan_path(start, goal, obst, m)
    ref = sat_reference(start, goal, obst, m)
    assert p.length == pytest.approx(ref, rel=REL)
    assert ref * (1 - 1e-3) <= p.length <= ref * (1 + 1e-9)


def test_path_is_continuous_and_tangent():
    cfg = example_cfg()
    obst = [Circle(tuple(o["center"]), o["radius"]) if o["type"] == "circle" else Polygon(o["vertices"])
            for o in cfg["obstacles"]]  # fmt: skip
    p = plan_path(cfg["start"], cfg["goal"], obst, cfg["margin"])
    assert np.allclose(p.pieces[0].a, cfg["start"]) and np.allclose(p.pieces[-1].b, cfg["goal"])

    def direction(piece, end):
        if isinstance(piece, Arc):
            th = piece.theta0 + (piece.dtheta if end else 0.0)
            return np.sign(piece.dtheta) * np.array([-math.sin(th), math.cos(th)])
        d = piece.b - piece.a
        return d / np.linalg.norm(d)

    for p1, p2 in zip(p.pieces[:-1], p.pieces[1:], strict=True):
        assert np.linalg.norm(p1.b - p2.a) < 1e-9
        assert np.linalg.norm(direction(p1, True) - direction(p2, False)) < 1e-6  # G1: no corners
    seg = np.linalg.norm(np.diff(p.waypoints, axis=0), axis=1)
    assert seg.max() <= 1e-3 + 1e-12 and seg.sum() == pytest.approx(p.length, rel=1e-4)


# ------------------------------------------------------------------------------------------
# splines and feasibility
# ------------------------------------------------------------------------------------------
LAYOUTS = {
    "example": None,
    "square": (
        (-0.1, 0.0),
        (0.1, 0.0),
        [Polygon(np.array([[-0.02, -0.02], [0.02, -0.02], [0.02, 0.02], [-0.02, 0.02]]))],
    ),
    "two_circles": ((-0.12, -0.02), (0.12, 0.03), [Circle((-0.04, 0.01), 0.03), Circle((0.05, -0.02), 0.025)]),
}


@pytest.mark.parametrize("name", list(LAYOUTS))
def test_planned_spline_keeps_margin(name, robot):
    margin = 0.01
    if name == "example":
        times, points, info = trajectory_from_config(example_cfg(), robot, "example")
        obst, margin = info["obstacles"], info["margin"]
        assert times[0] == pytest.approx(example_cfg().get("hold", 0.0))
    else:
        start, goal, obst = LAYOUTS[name]
        path = plan_path(start, goal, obst, margin + 5e-4)
        times, points = make_trajectory(path, Z0, total_time=4.0)
    rep = check_feasibility(times, points, robot, obst, margin, Z0, n_samples=10000)
    # independent re-check on 10^4 samples: zero margin violations
    tr = Trajectory(times, points)
    pts = tr.position(np.linspace(times[0], times[-1], 10000))
    cl = exact_clearance(pts[:, :2], obst)
    assert np.count_nonzero(cl < margin) == 0
    assert rep.min_clearance == pytest.approx(cl.min(), abs=1e-9)
    assert rep.max_force < 90.0 and rep.max_cond <= 20.0
    assert np.allclose(pts[:, 2], Z0, atol=1e-12)


def test_spline_is_c2_with_zero_end_velocity():
    start, goal, obst = LAYOUTS["two_circles"]
    path = plan_path(start, goal, obst, 0.0105)
    times, points = make_trajectory(path, Z0, total_time=4.0, n_points=60)
    tr = Trajectory(times, points)
    assert np.allclose(tr.position(times), points, atol=1e-15)  # passes through the accuracy points
    c, x = tr.spline.c, tr.spline.x  # c[k, i, dim]: coefficient of (t - x_i)^(3-k)
    h = np.diff(x)[:-1, None]
    v_left = 3 * c[0, :-1] * h**2 + 2 * c[1, :-1] * h + c[2, :-1]
    a_left = 6 * c[0, :-1] * h + 2 * c[1, :-1]
    assert np.abs(v_left - c[2, 1:]).max() < 1e-9 * np.abs(c[2]).max()
    assert np.abs(a_left - 2 * c[1, 1:]).max() < 1e-8 * np.abs(2 * c[1]).max()
    jump = np.abs(tr.acceleration(times[1:-1] + 1e-9) - tr.acceleration(times[1:-1] - 1e-9)).max()
    assert jump < 1e-5
    assert np.abs(tr.velocity(times[[0, -1]])).max() < 1e-12
    # rest outside the spline's interval (no extrapolation)
    assert np.allclose(tr.position(times[0] - 1.0), points[0]) and np.allclose(tr.position(times[-1] + 1), points[-1])
    assert np.abs(tr.velocity(np.array([times[0] - 1.0, times[-1] + 1.0]))).max() == 0.0


def test_accuracy_points_lie_on_the_path_with_the_time_law():
    start, goal, obst = LAYOUTS["square"]
    path = plan_path(start, goal, obst, 0.01)
    times, points = make_trajectory(path, Z0, total_time=2.0, t0=0.5)
    assert times[0] == 0.5 and times[-1] == pytest.approx(2.5) and np.all(np.diff(times) > 0)
    assert np.allclose(points[0, :2], start) and np.allclose(points[-1, :2], goal)
    assert exact_clearance(points[:, :2], obst).min() >= 0.01 - 1e-12  # on the (grown) boundary or outside
    # every tangent point (piece boundary) is an accuracy point
    for piece in path.pieces[1:]:
        assert np.min(np.linalg.norm(points[:, :2] - piece.a, axis=1)) < 1e-9


def test_timing_from_speed_and_acceleration_limits(robot):
    path = plan_path((-0.1, -0.08), (0.1, 0.07), [Circle((-0.06, -0.02), 0.03)], 0.0105)
    v_max, a_max = 0.1, 0.5
    times, points = make_trajectory(path, Z0, v_max=v_max, a_max=a_max)
    T = times[-1] - times[0]
    assert T == pytest.approx(max(15 / 8 * path.length / v_max, math.sqrt(10 / math.sqrt(3) * path.length / a_max)))
    rep = check_feasibility(times, points, robot, [Circle((-0.06, -0.02), 0.03)], 0.01, Z0)
    assert rep.max_speed <= v_max * 1.01
    with pytest.raises(PlanningError, match="too short for v_max"):
        make_trajectory(path, Z0, total_time=1.0, v_max=v_max)


def test_vectorised_inverse_dynamics_matches_robot(robot):
    rng = np.random.default_rng(1)
    p = np.column_stack([rng.uniform(-0.12, 0.12, (20, 2)), np.full(20, Z0)])
    pd, pdd = rng.normal(0, 0.2, (20, 3)), rng.normal(0, 2.0, (20, 3))
    tau, q, qd, qdd = inverse_dynamics(robot, p, pd, pdd)
    for k in range(20):
        qk = robot.inverse_kinematics(p[k])
        J = robot.jacobian(qk, p[k])
        qdk = np.linalg.solve(J, pd[k])
        qddk = np.linalg.solve(J, pdd[k] - robot.jacobian_dot(qk, qdk, p[k]) @ qdk)
        M, C, G = robot.dynamics(qk, qdk)
        assert np.allclose(tau[k], M @ qddk + C @ qdk + G, rtol=1e-9, atol=1e-9)
        assert np.allclose(q[k], qk, atol=1e-12)


def test_reachable_mask_matches_workspace_violation(robot):
    g = np.linspace(-0.32, 0.32, 23)
    P = np.array([[x, y, Z0] for x in g for y in g])
    mask = reachable(robot, P)
    ref = np.array([robot.workspace_violation(p) is None for p in P])
    assert np.array_equal(mask, ref) and 0 < mask.sum() < len(P)


# ------------------------------------------------------------------------------------------
# errors
# ------------------------------------------------------------------------------------------
def test_start_inside_grown_obstacle():
    with pytest.raises(PlanningError, match=r"start \(-0\.0350, 0\.0000\) m lies inside obstacle 1"):
        plan_path((-0.035, 0.0), (0.1, 0.0), [Circle((0.0, 0.0), 0.03)], 0.01)
    with pytest.raises(PlanningError, match="goal .* inside obstacle 2"):
        plan_path((-0.1, 0.0), (0.005, 0.0), [Circle((0.1, 0.1), 0.01), Polygon([[0, 0], [0.01, 0], [0, 0.01]])], 0.01)


def test_no_free_path_when_goal_is_walled_off():
    ring = [
        Circle((0.05 * math.cos(a), 0.05 * math.sin(a)), 0.015) for a in np.pi / 8 + np.linspace(0, 2 * np.pi, 9)[:-1]
    ]
    with pytest.raises(PlanningError, match="no collision-free path .* wall it off"):
        plan_path((-0.15, 0.0), (0.0, 0.0), ring, 0.01)
    # with a zero margin the gaps between the rings open up
    assert plan_path((-0.15, 0.0), (0.0, 0.0), ring, 0.0).length == pytest.approx(0.15, rel=1e-9)


def test_spline_leaving_the_workspace(robot):
    # the short way around the disc passes x = 0.28 m, beyond the singularity bound cond <= 20
    obst = [Circle((0.23, 0.0), 0.04)]
    path = plan_path((0.25, -0.07), (0.25, 0.07), obst, 0.0105)
    times, points = make_trajectory(path, Z0, total_time=4.0)
    with pytest.raises(WorkspaceError, match=r"leaves the usable workspace at t=\d+\.\d+ s: point .* singularity"):
        check_feasibility(times, points, robot, obst, 0.01, Z0)
    cfg = dict(example_cfg(), start=[0.25, -0.07], goal=[0.25, 0.07], obstacles=[
        {"type": "circle", "center": [0.23, 0.0], "radius": 0.04}])  # fmt: skip
    with pytest.raises(WorkspaceError, match="^scen.toml: .*usable workspace"):
        trajectory_from_config(cfg, robot, "scen.toml")


def test_force_and_margin_violations_are_reported(robot):
    obst = [Circle((-0.06, -0.02), 0.03)]
    path = plan_path((-0.1, -0.08), (0.1, 0.07), obst, 0.0105)
    times, points = make_trajectory(path, Z0, total_time=0.25)
    with pytest.raises(PlanningError, match=r"too much actuator force at t=.* > 90\.0 N"):
        check_feasibility(times, points, robot, obst, 0.01, Z0)
    # planned without the buffer, sparse accuracy points: the spline cuts the margin
    path0 = plan_path((-0.1, -0.08), (0.1, 0.07), obst, 0.01)
    times, points = make_trajectory(path0, Z0, total_time=4.0, n_points=12)
    with pytest.raises(PlanningError, match=r"violates the safety margin at t=.*below the margin 10\.000 mm"):
        check_feasibility(times, points, robot, obst, 0.01, Z0)


@pytest.mark.parametrize(
    "change,exc,pattern",
    [
        ({"goal": [0.3, 0.05]}, ConfigError, r"'trajectory\.goal' = \[0\.3, 0\.05\] .*not a usable pose"),
        ({"start": [-0.06, -0.055]}, ConfigError, r"'trajectory\.start' .* closer than the margin"),
        ({"margin": -0.01}, ConfigError, r"'trajectory\.margin' must be a number >= 0"),
        ({"duraton": 4.0}, ConfigError, r"key 'trajectory\.duraton' is unknown"),
        ({"duration": None}, ConfigError, r"needs 'duration'"),
        ({"mode": "points"}, ConfigError, r"'trajectory\.mode' must be \"obstacles\""),
        ({"obstacles": [{"type": "cone"}]}, ConfigError, r"key 'trajectory\.obstacles\[0\]\.type' must be one of"),
        ({"obstacles": [{"type": "polygon", "vertices": [[0, 0], [1, 0], [0.1, 0.1], [0, 1]]}]}, ConfigError,
         "not convex"),
        ({"obstacles": [{"type": "circle", "center": [0, 0]}]}, ConfigError, r"key 'trajectory\.obstacles\[0\]\.radius' is missing"),
        ({"duration": 0.2}, PlanningError, r"too much actuator force"),
    ],
)  # fmt: skip
def test_config_errors_name_file_and_key(robot, change, exc, pattern):
    cfg = example_cfg()
    for k, v in change.items():
        if v is None:
            cfg.pop(k)
        else:
            cfg[k] = v
    with pytest.raises(exc, match=pattern) as info:
        trajectory_from_config(cfg, robot, "my/scenario.toml")
    assert str(info.value).startswith("my/scenario.toml:")


def test_3d_shapes_cut_by_the_working_plane(robot):
    cfg = dict(example_cfg(), obstacles=[
        {"type": "cylinder", "center": [-0.06, -0.02], "radius": 0.03, "z_range": [-0.5, -0.3]},
        {"type": "box", "center": [0.02, -0.04], "size": [0.04, 0.04], "yaw_deg": 15.0},
        {"type": "cylinder", "center": [0.035, 0.055], "radius": 0.025, "z_range": [-0.3, -0.2]},  # above z0
    ])  # fmt: skip
    _, _, info = trajectory_from_config(cfg, robot, "s.toml")
    kinds = [type(o).__name__ for o in info["obstacles"]]
    assert kinds == ["Circle", "Polygon"]
    assert info["report"].min_clearance >= 0.01


# ------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------
def test_cli_writes_plot_and_json(tmp_path, capsys):
    out = tmp_path / "o"
    assert cli.main(["plan", str(EXAMPLE_SCENARIO), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "path length" in text and "min clearance" in text and "max |tau|" in text
    assert (out / "plan.png").stat().st_size > 10_000
    doc = json.loads((out / "plan.json").read_text())
    assert doc["path"]["length"] > 0.25 and doc["feasibility"]["min_clearance"] >= doc["margin"]
    assert len(doc["accuracy_points"]["times"]) == len(doc["accuracy_points"]["points"])


@pytest.mark.parametrize(
    "body,pattern",
    [
        ("[trajectory]\nmode='obstacles'\nz0=-0.42\nstart=[-0.1,0]\ngoal=[0.1,0]\nmargin=0.01\nduration=4\n"
         "[[trajectory.obstacles]]\ntype='circle'\ncenter=[0.1,0]\nradius=0.02\n", "trajectory.goal"),
        ("[trajectory]\nmode='obstacles'\nz0=-0.42\nstart=[-0.1,0]\ngoal=[0.35,0]\nmargin=0.01\nduration=4\n",
         "not a usable pose"),
        ("[scenario]\nname='x'\n", "missing table [trajectory]"),
        ("[trajectory\n", "malformed TOML"),
    ],
)  # fmt: skip
def test_cli_error_exits_2_and_writes_nothing(tmp_path, capsys, body, pattern):
    scen = tmp_path / "bad.toml"
    scen.write_text(body)
    out = tmp_path / "o"
    assert cli.main(["plan", str(scen), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("deltaftc plan: error: ") and pattern in err and "Traceback" not in err
    assert not out.exists()


def test_all_errors_are_user_facing():
    assert issubclass(PlanningError, DeltaFTCError)
    assert Path(EXAMPLE_SCENARIO).exists()
