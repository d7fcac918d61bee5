"""The observer and the detection: velocity estimates, residuals, the fault estimate and the
fault transient (the paper's Figures 10 and 11, and two of the testbed's own)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from deltaftc.viz.figures.common import (
    EST_STYLE,
    MM,
    TRANSIENT_WINDOW,
    TRUE_STYLE,
    FigureContext,
    controller_handles,
    event_handles,
    legend,
    mark_divergence,
    mark_events,
    new_figure,
    robust_ylim,
    series,
    t_max,
    time_axes,
)


def fig10_velocity_estimates(ctx: FigureContext) -> Figure:
    fig, axes = new_figure(
        "Observer velocity estimates vs true (thick light: true, thin: estimate)",
        4,
        2,
        sharex=True,
        gridspec_kw={"height_ratios": [1, 1, 1, 0.9]},
    )
    for col, (est, true, names) in enumerate(
        (("qd_hat", "qd", [f"qd{i + 1}" for i in range(3)]), ("pd_hat", "pd", [f"v_{c}" for c in "xyz"]))
    ):
        for i in range(3):
            ax = axes[i, col]
            ok_data, all_data = [], []
            for n, r in ctx.results.items():
                yt = series(r, true, MM)[:, i]
                ye = series(r, est, MM)[:, i]
                ax.plot(r.t, yt, color=ctx.colors[n], **TRUE_STYLE, zorder=ctx.z(n, 2))
                ax.plot(r.t, ye, color=ctx.colors[n], **EST_STYLE, zorder=ctx.z(n))
                mark_divergence(ax, ctx, n, r.t, ye)
                all_data += [yt, ye]
                if r.status != "diverged":
                    ok_data += [yt, ye]
            mark_events(ax, ctx)
            robust_ylim(ax, ctx, ok_data, all_data)
            ax.set_ylabel(f"{names[i]} (mm/s)")
        ax = axes[3, col]
        for n, r in ctx.results.items():
            err = np.linalg.norm(series(r, est, MM) - series(r, true, MM), axis=1)
            ax.plot(r.t, moving_rms(err, RMS_WINDOW / r.dt), color=ctx.colors[n], lw=1.0, zorder=ctx.z(n))
        mark_events(ax, ctx)
        ax.set_ylim(bottom=0.0)
        ax.set_ylabel(f"error norm\n{RMS_WINDOW * 1e3:g} ms RMS (mm/s)")
        axes[0, col].set_title(
            "joint space: qd_hat vs qd" if col == 0 else "workspace: pd_hat = J(q) qd_hat vs pd", fontsize=10
        )
    time_axes(axes, ctx, t_max(ctx))
    style = [
        Line2D([], [], color="0.4", **TRUE_STYLE, label="true (MuJoCo)"),
        Line2D([], [], color="0.2", **EST_STYLE, label="estimate (observer)"),
    ]
    legend(fig, controller_handles(ctx) + style + event_handles(ctx))
    return fig


RMS_WINDOW = 0.02  # s, moving RMS of the velocity-estimation error in fig10


def moving_rms(x: np.ndarray, n: float) -> np.ndarray:
    """Centred moving RMS over about n samples (NaNs count as zero; no RuntimeWarnings)."""
    n = max(1, min(int(round(n)), len(x)))  # a window no longer than the series (a one-step episode)
    x2 = np.where(np.isfinite(x), x, 0.0) ** 2
    if len(x2) == 0:
        return x2
    k = np.ones(n) / n
    return np.sqrt(np.convolve(x2, k, mode="same"))


# the actuator decisions marked on a channel's residual (deltaftc.fdi.actuator), and their legend text
DECISION_MARKERS = {"isolated": "s", "changed": "D", "cleared": "o", "suspected mismatch": "X"}
DECISION_LABELS = {
    "isolated": "isolated",
    "changed": "changed (new fault, same channel)",
    "cleared": "cleared (back in the band)",
    "suspected mismatch": "suspected mismatch",
}


def fig11_residuals(ctx: FigureContext) -> Figure:
    fig, axes = new_figure("Fault-detection residuals (equivalent injection) vs alarm limits", 3, 1, sharex=True)
    shown: set[str] = set()
    for i, ax in enumerate(axes[:, 0]):
        ok_data, all_data = [], []
        thr = float(ctx.threshold[i]) if len(ctx.threshold) > i else None
        for n, r in ctx.results.items():
            y = series(r, "residual")[:, i]
            ax.plot(r.t, y, color=ctx.colors[n], lw=1.0, zorder=ctx.z(n))
            mark_divergence(ax, ctx, n, r.t, y)
            t_end = float(r.t[-1]) if r.n else -np.inf
            al = [a for a in r.alarms if int(a[1]) == i + 1 and a[0] <= t_end + 1e-12]
            if al:
                ta = np.array([a[0] for a in al], float)
                k = np.clip(np.searchsorted(r.t, ta), 0, max(r.n - 1, 0))
                ax.plot(ta, y[k], "v", color=ctx.colors[n], mec="k", mew=0.4, ms=6, zorder=5)
            for kind, marker in DECISION_MARKERS.items():  # the diagnosis' later decisions on this channel
                td = np.array([e["t"] for e in r.events if e["type"] == kind and e["channel"] == i + 1], float)
                td = td[td <= t_end + 1e-12]
                if len(td):
                    k = np.clip(np.searchsorted(r.t, td), 0, max(r.n - 1, 0))
                    ax.plot(td, y[k], marker, color=ctx.colors[n], mec="k", mew=0.5, ms=6, zorder=6)
                    shown.add(kind)
            all_data.append(y)
            if r.status != "diverged":
                ok_data.append(y)
        first = next(iter(ctx.results.values()), None)
        if first is not None and "alarm_hi" in first.series:
            for key in ("alarm_lo", "alarm_hi"):
                lim = series(first, key)[:, i]
                ax.plot(first.t, lim, color="k", lw=1.1, ls="--", zorder=2)
                ok_data.append(lim[np.isfinite(lim)])
                all_data.append(lim[np.isfinite(lim)])
        elif thr is not None:
            for s in (1, -1):
                ax.axhline(s * thr, color="k", lw=1.1, ls="--", zorder=2)
            ok_data.append(np.array([thr, -thr]))
            all_data.append(np.array([thr, -thr]))
        mark_events(ax, ctx)
        robust_ylim(ax, ctx, ok_data, all_data)
        ax.set_ylabel(f"r{i + 1} (N)")
    time_axes(axes, ctx, t_max(ctx))
    thr_txt = ", ".join(f"{x:.2f}" for x in ctx.threshold)
    extra = [
        Line2D([], [], color="k", lw=1.1, ls="--", label=f"alarm limits: fault-free band ±[{thr_txt}] N"),
        Line2D([], [], ls="none", marker="v", mfc="0.6", mec="k", mew=0.4, ms=6, label="alarm (rising edge)"),
    ]
    extra += [
        Line2D([], [], ls="none", marker=m, mfc="0.6", mec="k", mew=0.5, ms=6, label=DECISION_LABELS[kind])
        for kind, m in DECISION_MARKERS.items()
        if kind in shown
    ]
    legend(fig, controller_handles(ctx) + extra + event_handles(ctx))
    return fig


def fault_panels(ctx: FigureContext, axes: Sequence[Any], window: tuple[float, float] | None) -> None:
    for i, ax in enumerate(axes):
        ok_data, all_data = [], []
        for n, r in ctx.results.items():
            sel = np.ones(r.n, bool) if window is None else (r.t >= window[0]) & (r.t <= window[1])
            truth = (series(r, "fault") + series(r, "dist"))[sel, i]
            est = series(r, "fault_est")[sel, i]
            ax.plot(r.t[sel], truth, color=ctx.colors[n], **TRUE_STYLE, zorder=ctx.z(n, 2))
            ax.plot(r.t[sel], est, color=ctx.colors[n], **EST_STYLE, zorder=ctx.z(n))
            mark_divergence(ax, ctx, n, r.t[sel], est)
            all_data += [truth, est]
            if r.status != "diverged":
                ok_data += [truth, est]
        mark_events(ax, ctx, window)
        robust_ylim(ax, ctx, ok_data, all_data)
        ax.set_ylabel(f"channel {i + 1} (N)")


def fig12_fault_estimate(ctx: FigureContext) -> Figure:
    fig, axes = new_figure(
        "Fault estimate M z_hat vs true fault + disturbance (thick light: true, thin: estimate)", 3, 1, sharex=True
    )
    fault_panels(ctx, axes[:, 0], None)
    time_axes(axes, ctx, t_max(ctx))
    style = [
        Line2D([], [], color="0.4", **TRUE_STYLE, label="true delta_tau + d"),
        Line2D([], [], color="0.2", **EST_STYLE, label="estimate M z_hat"),
    ]
    legend(fig, controller_handles(ctx) + style + event_handles(ctx))
    return fig


def fig13_fault_transient(ctx: FigureContext) -> Figure:
    if ctx.tf is not None:
        win = (ctx.tf + TRANSIENT_WINDOW[0], ctx.tf + TRANSIENT_WINDOW[1])
        lo, hi = TRANSIENT_WINDOW
        title = f"Fault transient: t = {win[0]:.2f} .. {win[1]:.2f} s (T_f {lo:+g} s .. T_f {hi:+g} s)"
    else:
        win = (0.0, t_max(ctx))
        title = "No fault in this scenario: whole episode"
    fig, axes = new_figure(title, 3, 2, sharex=True)
    for i in range(3):
        ax = axes[i, 0]
        ok_data, all_data = [], []
        for n, r in ctx.results.items():
            sel = (r.t >= win[0]) & (r.t <= win[1])
            e = (series(r, "q", MM) - series(r, "q_d", MM))[sel, i]
            ax.plot(r.t[sel], e, color=ctx.colors[n], lw=1.1, zorder=ctx.z(n))
            mark_divergence(ax, ctx, n, r.t[sel], e)
            all_data.append(e)
            if r.status != "diverged":
                ok_data.append(e)
        ax.axhline(0.0, color="0.6", lw=0.6, zorder=0)
        mark_events(ax, ctx, win)
        robust_ylim(ax, ctx, ok_data, all_data)
        ax.set_ylabel(f"e{i + 1} (mm)")
    axes[0, 0].set_title("joint errors q_i - q_d,i", fontsize=10)
    fault_panels(ctx, axes[:, 1], win)
    axes[0, 1].set_title("fault: true delta_tau + d (thick light) vs estimate M z_hat (thin)", fontsize=10)
    for ax in axes.ravel():
        ax.set_xlim(*win)
        ax.grid(True, lw=0.3, alpha=0.6)
    for ax in axes[-1, :]:
        ax.set_xlabel("time t (s)")
    legend(fig, controller_handles(ctx) + event_handles(ctx))
    return fig
