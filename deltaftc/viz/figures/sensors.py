"""The sensor-fault figure: measured and reconstructed positions, the kinematic residual and the decisions."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from deltaftc.viz import style
from deltaftc.viz.figures.common import (
    MM,
    FigureContext,
    absmax,
    event_handles,
    legend,
    mark_events,
    new_figure,
    series,
    t_max,
    time_axes,
)


def fig14_sensor_faults(ctx: FigureContext) -> Figure:
    """Measurement error (q_meas - q) and reconstruction error (q_used - q) per channel, the
    kinematic-consistency residual against its threshold, and every diagnosis decision."""
    name = next(iter(ctx.results))
    r = ctx.results[name]
    fig, axes = new_figure(f"Sensor faults and their diagnosis ({name})", 3, 2, sharex=True)
    kin_thr = float(getattr(getattr(ctx.sc, "diagnosis", None), "kin_threshold", 5e-4)) * MM
    decisions = ctx.timelines[name].decisions
    cam = bool(getattr(getattr(ctx.sc, "camera", None), "enabled", False))
    for i in range(3):
        ax, axr = axes[i, 0], axes[i, 1]
        meas = (series(r, "q_meas") - series(r, "q"))[:, i] * MM
        used = (series(r, "q_used") - series(r, "q"))[:, i] * MM
        ax.plot(r.t, meas, color="#d62728", lw=1.8, alpha=0.6, label="measured - true")
        ax.plot(r.t, used, color="#1f77b4", lw=0.9, label="used for control - true")
        ax.set_ylabel(f"channel {i + 1} (mm)")
        kr = series(r, "kin_residual")[:, i] * MM
        good = np.isfinite(kr)
        if good.any():
            axr.plot(r.t[good], kr[good], color="#2ca02c", lw=0.9, label="q_meas - IK(p_cam)")
            for s_ in (1, -1):
                axr.axhline(s_ * kin_thr, color="k", lw=1.0, ls="--")
            lim = max(3 * kin_thr, min(absmax(kr[good]) * 1.1, 50 * kin_thr))
            axr.set_ylim(-lim, lim)
        else:
            axr.text(
                0.5,
                0.5,
                "no camera: no kinematic residual" if not cam else "no camera sample",
                ha="center",
                va="center",
                transform=axr.transAxes,
                color="0.4",
            )
        axr.set_ylabel(f"r_kin{i + 1} (mm)")
        for d in decisions:
            if d.channel in (i + 1, None):
                color = style.SENSOR_DECISION if d.cls == "sensor" else style.ACTUATOR_DECISION
                for a_ in (ax, axr):
                    a_.axvline(d.t, color=color, lw=1.2, ls=":")
        mark_events(ax, ctx)
    axes[0, 0].set_title("position error of the reading (mm)")
    axes[0, 1].set_title(f"kinematic-consistency residual vs ±{kin_thr:g} mm")
    time_axes(axes, ctx, t_max(ctx))
    handles = [
        Line2D([], [], color="#d62728", lw=1.8, alpha=0.6, label="measured - true"),
        Line2D([], [], color="#1f77b4", lw=0.9, label="used for control - true (reconstruction)"),
        Line2D([], [], color="#2ca02c", lw=0.9, label="q_meas - IK(p_cam)"),
        Line2D([], [], color="k", lw=1.0, ls="--", label="kinematic threshold"),
        Line2D([], [], color=style.SENSOR_DECISION, lw=1.2, ls=":", label="decision: sensor fault"),
        Line2D([], [], color=style.ACTUATOR_DECISION, lw=1.2, ls=":", label="decision: actuator fault"),
    ]
    legend(fig, handles + event_handles(ctx))
    return fig
