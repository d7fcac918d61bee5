"""The end-effector paths in the working plane (the paper's Figure 7), with the obstacles, safety
margins and clearances of an obstacles scenario."""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from deltaftc.analysis.metrics import obstacle_clearances
from deltaftc.viz.figures.common import (
    DESIRED,
    MM,
    TRANSIENT_WINDOW,
    FigureContext,
    legend,
    mark_divergence,
    new_figure,
    reference_run,
    series,
)
from deltaftc.viz.figures.plan import plot_plan


def _plot_paths_xy(ax: Any, ctx: FigureContext, t_window: tuple[float, float] | None = None) -> list[np.ndarray]:
    """Actual xy paths (mm) of every controller, a dot where the fault starts; returns the drawn xy."""
    drawn = []
    for n, r in ctx.results.items():
        p = series(r, "p", MM)
        sel = np.ones(r.n, bool) if t_window is None else (r.t >= t_window[0]) & (r.t <= t_window[1])
        if not sel.any():
            continue
        ax.plot(p[sel, 0], p[sel, 1], color=ctx.colors[n], lw=1.2, zorder=ctx.z(n, 7))
        mark_divergence(ax, ctx, n, p[sel, 0], p[sel, 1])
        drawn.append(p[sel, :2])
        if ctx.tf is not None and r.n and r.t[0] <= ctx.tf <= r.t[-1]:
            k = int(np.searchsorted(r.t, ctx.tf))
            if sel[min(k, r.n - 1)]:
                ax.plot(*p[min(k, r.n - 1), :2], "o", color=ctx.colors[n], mec="k", mew=0.5, ms=5, zorder=8)
    return drawn


def fig07_paths(ctx: FigureContext) -> Figure:
    sc = ctx.sc
    info = getattr(sc, "trajectory_info", {}) or {}
    has_zoom = ctx.tf is not None and any(r.n and r.t[-1] >= ctx.tf for r in ctx.results.values())
    fig, axes = new_figure("End-effector paths in the working plane", 1, 2 if has_zoom else 1)
    ax = axes[0, 0]
    ref = reference_run(ctx)
    pts = np.asarray(getattr(sc, "traj_points", np.zeros((0, 3))), float)
    handles: list[Any] = []
    planned = False
    if info.get("mode") == "obstacles":
        planned = _try_plot_plan(ax, ctx, info, pts, handles)
    if not planned:
        if ref is not None:
            pd_ = series(ref, "p_d", MM)
            ax.plot(pd_[:, 0], pd_[:, 1], **DESIRED, zorder=2)
        if len(pts):
            ax.plot(pts[:, 0] * MM, pts[:, 1] * MM, "o", ms=6, mfc="none", mec="k", mew=1.2, zorder=9)
            if len(pts) <= 12:
                for i, p in enumerate(pts):
                    ax.annotate(f"P{i}", (p[0] * MM, p[1] * MM), xytext=(6, 6), textcoords="offset points", fontsize=8)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        z0 = info.get("z0")
        if z0 is None and len(pts):
            z0 = float(np.median(pts[:, 2]))
        ax.set_title(f"working plane z = {z0 * MM:g} mm" if z0 is not None else "xy plane", fontsize=10)
        ax.grid(True, lw=0.3, alpha=0.6)
        handles.append(Line2D([], [], **DESIRED, label="desired path"))
        if len(pts):
            handles.append(
                Line2D([], [], ls="none", marker="o", ms=6, mfc="none", mec="k", mew=1.2, label="accuracy points")
            )
    _plot_paths_xy(ax, ctx)
    clear = obstacle_clearances(ctx.results, sc) if planned else {}
    margin = float(info.get("margin", 0.0) or 0.0)
    if has_zoom:
        ax2 = axes[0, 1]
        win = (ctx.tf + TRANSIENT_WINDOW[0], ctx.tf + 0.5)
        if planned:  # the obstacles and margins again, under the zoomed paths
            if _try_plot_plan(ax2, ctx, info, np.zeros((0, 3)), [], with_path=False):
                for txt in ax2.texts:  # obstacle numbers outside the zoom must not count for the layout
                    txt.set_clip_on(True)
                    txt.set_in_layout(False)
        drawn = []
        if ref is not None:
            pd_ = series(ref, "p_d", MM)
            sel = (ref.t >= win[0]) & (ref.t <= win[1])
            ax2.plot(pd_[sel, 0], pd_[sel, 1], **DESIRED, zorder=6)
            drawn.append(pd_[sel, :2])
        drawn += _plot_paths_xy(ax2, ctx, win)
        xy = np.concatenate(drawn) if drawn else np.zeros((0, 2))
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if len(xy):  # a square window around the zoomed paths
            lo, hi = xy.min(axis=0), xy.max(axis=0)
            c, half = (lo + hi) / 2, 0.55 * float(max(hi - lo)) + 0.5
            ax2.set_xlim(c[0] - half, c[0] + half)
            ax2.set_ylim(c[1] - half, c[1] + half)
        ax2.set_aspect("equal", adjustable="box")
        ax2.set_xlabel("x (mm)")
        ax2.set_ylabel("y (mm)")
        ax2.set_title(f"zoom: t = {win[0]:.2f} .. {win[1]:.2f} s (fault transient)", fontsize=10)
        ax2.grid(True, lw=0.3, alpha=0.6)
    ctrl = []
    for n in ctx.results:
        label = ctx.label(n)
        if n in clear:
            c, j, _t = clear[n]
            flag = ", COLLISION" if c < 0 else (", inside margin" if c < margin else "")
            label += f": clearance {c * MM:.1f} mm (obst. {j}{flag})"
        ctrl.append(Line2D([], [], color=ctx.colors[n], lw=1.4, label=label))
    closest = [(n, v) for n, v in clear.items() if v[0] < margin]
    for n, (_c, _j, tc) in closest:
        r = ctx.results[n]
        k = int(np.argmin(np.abs(np.asarray(r.t) - tc)))
        p = series(r, "p", MM)[k]
        for a in axes[0, :]:
            a.plot(p[0], p[1], "D", ms=6, mfc="none", mec=ctx.colors[n], mew=1.6, zorder=9)
    if closest:
        ctrl.append(
            Line2D([], [], ls="none", marker="D", ms=6, mfc="none", mec="0.3", mew=1.6, label="closest approach")
        )
    if ctx.tf is not None:
        ctrl.append(Line2D([], [], ls="none", marker="o", mfc="0.5", mec="k", mew=0.5, ms=5, label="position at T_f"))
    legend(fig, ctrl + handles, ncol=3 if clear else 4)
    return fig


def _try_plot_plan(
    ax: Any, ctx: FigureContext, info: dict[str, Any], pts: np.ndarray, handles: list[Any], with_path: bool = True
) -> bool:
    """Obstacles mode: the planner's own drawing (workspace slice, obstacles, margins, plan);
    its legend entries are moved to ``handles`` (for the figure legend).  False if unavailable."""
    obstacles = info.get("obstacles", [])
    z0 = info.get("z0", float(np.median(pts[:, 2])) if len(pts) else -0.42)
    try:
        plot_plan(
            ax,
            ctx.robot,
            z0,
            obstacles,
            info.get("margin", 0.0),
            path=info.get("path") if with_path else None,
            times=np.asarray(ctx.sc.traj_times, float) if len(pts) else None,
            points=pts if len(pts) else None,
        )
    except Exception:  # the planner's drawing is a bonus: fall back to the plain paths
        ax.cla()
        return False
    leg = ax.get_legend()
    if leg is not None:
        for h, txt in zip(leg.legend_handles, leg.get_texts(), strict=False):
            label = txt.get_text()
            if len(label) > 32 and " (" in label:  # long planner labels: keep the head
                label = label.split(" (")[0]
            h.set_label(label)
            handles.append(h)
        leg.remove()
    return True
