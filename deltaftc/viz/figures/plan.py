"""Plot of a plan in the working plane: the usable-workspace slice, the obstacles and their
margins, the exact path, the spline through the accuracy points and measured paths."""

from __future__ import annotations

import numpy as np

from deltaftc.memo import Identity, Memo
from deltaftc.model.kinematics import reachable
from deltaftc.model.robot import DeltaRobot
from deltaftc.scenario.obstacles import Circle, Obstacle, grow
from deltaftc.scenario.shortest_path import PlannedPath
from deltaftc.scenario.trajectory import Trajectory

_SLICES: Memo[tuple[np.ndarray, np.ndarray, np.ndarray]] = Memo(maxsize=1)


def _workspace_slice(robot: DeltaRobot, z0: float, cond_max: float, n: int = 241):
    """Grid (X, Y) over +-0.32 m and the usable-pose mask in the plane z0 (cached per robot)."""

    def make() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        g = np.linspace(-0.32, 0.32, n)
        X, Y = np.meshgrid(g, g)
        ok = reachable(robot, np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, z0)]), cond_max)
        return X, Y, ok.reshape(X.shape)

    return _SLICES.get_or_make((Identity(robot), float(z0), float(cond_max), n), make)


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
        traj = Trajectory(times, points)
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
