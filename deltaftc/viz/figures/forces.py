"""The actuator forces and the error criteria of eq 62 (the paper's Figures 8 and 9)."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from deltaftc.analysis.metrics import metric
from deltaftc.viz.figures.common import (
    FigureContext,
    absmax,
    controller_handles,
    event_handles,
    legend,
    log_axis,
    mark_divergence,
    mark_events,
    new_figure,
    robust_ylim,
    series,
    t_max,
    time_axes,
)


def fig08_forces(ctx: FigureContext) -> Figure:
    sat = ctx.saturation
    peak = max((absmax(series(r, k)) for r in ctx.results.values() for k in ("tau_cmd", "tau_sat")), default=0.0)
    near = peak >= 0.6 * sat  # draw the bounds in view only when the forces come near them
    note = "" if near else f": bounds off scale, peak |tau_cmd| = {peak:.1f} N"
    fig, axes = new_figure(f"Actuator forces (saturation |tau| <= {sat:g} N{note})", 3, 2, sharex=True)
    for col, key in enumerate(("tau_sat", "tau_applied")):
        for i in range(3):
            ax = axes[i, col]
            ok_data, all_data = [], []
            for n, r in ctx.results.items():
                y = series(r, key)[:, i]
                ax.plot(r.t, y, color=ctx.colors[n], lw=1.0, zorder=ctx.z(n))
                mark_divergence(ax, ctx, n, r.t, y)
                if col == 0:
                    yc = series(r, "tau_cmd")[:, i]
                    clipped = np.abs(yc - y) > 1e-9
                    if np.any(clipped):  # the command before saturation, where it differs
                        yc = np.where(clipped, yc, np.nan)
                        ax.plot(r.t, yc, color=ctx.colors[n], ls="--", lw=0.8, zorder=ctx.z(n, 2))
                all_data.append(y)
                if r.status != "diverged":
                    ok_data.append(y)
            if near:
                for s in (1, -1):
                    ax.axhline(s * sat, color="#d62728", lw=1.0, ls="--", zorder=1)
                ok_data.append(np.array([sat, -sat]))
                all_data.append(np.array([sat, -sat]))
            mark_events(ax, ctx)
            robust_ylim(ax, ctx, ok_data, all_data)
            ax.set_ylabel(f"tau_sat,{i + 1} (N)" if col == 0 else f"applied {i + 1} (N)")
        axes[0, col].set_title(
            "command sent to the motors tau_sat (dashed: tau_cmd where clipped)"
            if col == 0
            else "total force on the sliders: tau_sat + delta_tau + d",
            fontsize=10,
        )
    time_axes(axes, ctx, t_max(ctx))
    extra = []
    if near:
        extra.append(Line2D([], [], color="#d62728", lw=1.0, ls="--", label=f"saturation ±{sat:g} N"))
    if any(np.any(np.abs(series(r, "tau_cmd") - series(r, "tau_sat")) > 1e-9) for r in ctx.results.values()):
        extra.append(Line2D([], [], color="0.3", lw=0.8, ls="--", label="tau_cmd (before saturation)"))
    legend(fig, controller_handles(ctx) + extra + event_handles(ctx))
    return fig


CRITERIA = ("ITAE", "ITASE", "IASE")


def fig09_criteria(ctx: FigureContext) -> Figure:
    fig, axes = new_figure("Error criteria of eq 62 (lower is better)", 1, 2)
    mdoc = ctx.doc.get("controllers", {})
    names = list(ctx.results)
    width = 0.8 / max(len(names), 1)
    for col, (suffix, what) in enumerate((("", "joint space: e = q - q_d"), ("_task", "task space: e = p - p_d"))):
        ax = axes[0, col]
        vals_all = []
        for j, n in enumerate(names):
            m = mdoc.get(n, {})
            x = np.arange(len(CRITERIA)) + (j - (len(names) - 1) / 2) * width
            v = np.array([m.get(c + suffix) or np.nan for c in CRITERIA], float)
            v[~(v > 0)] = np.nan
            diverged = m.get("status", "ok") != "ok"
            ax.bar(
                x,
                np.nan_to_num(v, nan=0.0),
                width=width * 0.92,
                color=ctx.colors[n],
                hatch="//" if diverged else None,
                edgecolor="k" if diverged else ctx.colors[n],
                zorder=3,
            )
            for xi, vi in zip(x, v, strict=True):
                if np.isfinite(vi):
                    ax.text(xi, vi * 1.15, f"{vi:.2g}", ha="center", va="bottom", fontsize=7, rotation=90)
            vals_all.extend(v[np.isfinite(v)])
        pos = [v for v in vals_all if v > 0]
        if pos:  # a log axis needs a positive value (not so for a one-step episode: every criterion is 0)
            log_axis(ax)
            ax.set_ylim(min(pos) / 4, max(pos) * 12)
        ax.set_xticks(np.arange(len(CRITERIA)))
        ax.set_xticklabels([f"{c}{suffix}\n({metric(c + suffix).unit})" for c in CRITERIA])
        ax.set_title(what, fontsize=10)
        ax.set_ylabel("criterion value (log scale)")
        ax.grid(True, axis="y", which="both", lw=0.3, alpha=0.6)
    handles = [
        Patch(
            facecolor=ctx.colors[n],
            hatch="//" if ctx.results[n].status == "diverged" else None,
            label=ctx.label(n) + ("" if ctx.results[n].status == "ok" else ": integrals up to divergence only"),
        )
        for n in names
    ]
    legend(fig, handles)
    return fig
