"""PNG figures of a `deltaftc run` (the paper's Figures 3-11, plus three of the testbed's own).

    write_all(results, doc, sc, out, robot) -> [DIR/figures/fig03_actuator_motion.png, ...]

One file per figure, every controller overlaid in the same colour in every figure, the fault
onset T_f and the detection instant marked by vertical lines, axes in mm, mm/s and N.  The
figures are drawn with matplotlib's object API on the Agg canvas (no pyplot, no global state),
all at the fixed size FIGSIZE_PX.  Episodes that diverged are drawn as far as they got, their
end marked with a cross and "(diverged)" in the legend; the axis limits follow the episodes
that did not diverge so a blown-up trace does not flatten the others.

At the end `write_all` calls `deltaftc.viz.report.write_report`, which writes DIR/report.md and
DIR/report.html around these figures.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from deltaftc.analysis.sensor_story import has_sensor_story

DPI = 100
FIGSIZE_IN = (10.0, 7.0)
FIGSIZE_PX = (int(FIGSIZE_IN[0] * DPI), int(FIGSIZE_IN[1] * DPI))  # (width, height) of every PNG

MM = 1e3

# Fixed colours for the known controllers (the same in every figure and every run); any
# other controller gets the next unused colour of FALLBACK_COLORS, in results order.
CONTROLLER_COLORS = {
    "ftc_hinf": "#1f77b4",  # blue: the proposed FTC
    "hinf": "#ff7f0e",  # orange
    "smc": "#2ca02c",  # green
    "fl": "#9467bd",  # purple
    "hinf_truevel": "#8c564b",  # brown
}
FALLBACK_COLORS = ["#17becf", "#e377c2", "#bcbd22", "#7f7f7f", "#393b79", "#843c39", "#637939", "#7b4173"]
DESIRED = {"color": "0.45", "ls": "-", "lw": 3.4, "alpha": 0.45}  # a grey band under the traces
FAULT_LINE = {"color": "#d62728", "ls": "-.", "lw": 1.3}
DETECT_STYLE = {"ls": ":", "lw": 1.6}
TRUE_STYLE = {"lw": 2.6, "alpha": 0.35}  # "true" traces: thick and light ...
EST_STYLE = {"lw": 0.9}  # ... estimates drawn thin on top

# (file stem, caption) in the order of the paper's figures; the report uses the captions.
FIGURES: list[tuple[str, str]] = [
    ("fig03_actuator_motion", "Actuator motion: slider positions q_i against the desired q_d,i (Fig. 3)."),
    ("fig04_joint_errors", "Joint tracking errors q_i - q_d,i (Fig. 4)."),
    ("fig05_workspace_trajectories", "End-effector position x, y, z against the desired trajectory (Fig. 5)."),
    ("fig06_task_errors", "Task-space tracking error components p - p_d (Fig. 6)."),
    ("fig07_paths", "End-effector paths in the working plane with the accuracy points (Fig. 7)."),
    ("fig08_forces", "Actuator forces: command sent to the motors and total force on the sliders (Fig. 8)."),
    ("fig09_criteria", "Error criteria ITAE, ITASE and IASE of eq 62 per controller, log scale (Fig. 9)."),
    ("fig10_velocity_estimates", "Observer velocity estimates against the true velocities (Fig. 10)."),
    ("fig11_residuals", "Fault-detection residuals against the threshold (Fig. 11)."),
    ("fig12_fault_estimate", "True actuator fault + disturbance against the observer's force-domain estimate."),
    ("fig13_fault_transient", "Zoom on the fault transient: joint errors and fault estimate."),
    ("fig14_sensor_faults", "Sensor-fault story: measured and reconstructed positions, kinematic residual, decisions."),
]
TRANSIENT_WINDOW = (-0.05, 0.3)  # s around T_f for fig13


# ------------------------------------------------------------------------------------------
# context and helpers
# ------------------------------------------------------------------------------------------
@dataclass
class _Ctx:
    results: dict[str, Any]  # name -> EpisodeResult
    colors: dict[str, str]
    sc: Any
    robot: Any
    doc: dict[str, Any]
    tf: float | None
    saturation: float
    threshold: np.ndarray

    @property
    def ok(self) -> list[str]:
        return [n for n, r in self.results.items() if r.status == "ok"]

    def z(self, name: str, base: float = 3.0) -> float:
        """z-order of a controller's traces: the first controller (the proposed one) on top."""
        names = list(self.results)
        return base + 0.01 * (len(names) - names.index(name))

    def label(self, name: str) -> str:
        r = self.results[name]
        if r.status == "ok":
            return name
        t_end = float(r.t[-1]) if r.n else 0.0
        return f"{name} (diverged, {t_end:.3f} s)"


def controller_colors(names: Sequence[str]) -> dict[str, str]:
    """Colour per controller: the fixed CONTROLLER_COLORS where known, else the next free fallback."""
    out: dict[str, str] = {}
    free = [c for c in FALLBACK_COLORS if c not in CONTROLLER_COLORS.values()]
    i = 0
    for n in names:
        if n in CONTROLLER_COLORS:
            out[n] = CONTROLLER_COLORS[n]
        else:
            out[n] = free[i % len(free)]
            i += 1
    return out


def _series(r: Any, key: str, scale: float = 1.0) -> np.ndarray:
    """A copy of a series with non-finite entries set to NaN (so plots and limits ignore them)."""
    a = np.array(r[key], dtype=float, copy=True)
    a[~np.isfinite(a)] = np.nan
    return a * scale


def _absmax(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(np.abs(a).max()) if a.size else 0.0


def _new_figure(title: str, nrows: int = 1, ncols: int = 1, **kw: Any) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    fig.suptitle(title, fontsize=12)
    return fig, axes


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, format="png")
    return path


def _detect_times(ctx: _Ctx) -> dict[str, float]:
    return {n: float(r.t_detect) for n, r in ctx.results.items() if r.t_detect is not None}


def _mark_events(ax: Any, ctx: _Ctx, xlim: tuple[float, float] | None = None) -> None:
    """Vertical lines at the fault onset and the detection instant(s)."""
    if ctx.tf is not None:
        ax.axvline(ctx.tf, **FAULT_LINE, zorder=1)
    det = _detect_times(ctx)
    common = len(set(det.values())) == 1
    for n, td in det.items():
        if xlim is not None and not (xlim[0] <= td <= xlim[1]):
            continue
        ax.axvline(td, color="0.25" if common else ctx.colors[n], **DETECT_STYLE, zorder=1)
        if common:
            break


def _event_handles(ctx: _Ctx) -> list[Any]:
    h: list[Any] = []
    if ctx.tf is not None:
        h.append(Line2D([], [], **FAULT_LINE, label=f"fault onset T_f = {ctx.tf:g} s"))
    det = _detect_times(ctx)
    if det:
        if len(set(det.values())) == 1:
            td = next(iter(det.values()))
            delay = f", delay {1e3 * (td - ctx.tf):.0f} ms" if ctx.tf is not None else ""
            kind = " (false alarm: before T_f)" if ctx.tf is not None and td < ctx.tf else ""
            h.append(Line2D([], [], color="0.25", **DETECT_STYLE, label=f"detection t_d = {td:.3f} s{delay}{kind}"))
        else:
            for n, td in det.items():
                h.append(Line2D([], [], color=ctx.colors[n], **DETECT_STYLE, label=f"detection {n}: {td:.3f} s"))
    return h


def _controller_handles(ctx: _Ctx, lw: float = 1.4) -> list[Any]:
    return [Line2D([], [], color=ctx.colors[n], lw=lw, label=ctx.label(n)) for n in ctx.results]


def _legend(fig: Figure, handles: list[Any], ncol: int | None = None) -> None:
    """The figure legend below the axes, with as many columns as fit in the figure's width."""
    if not handles:
        return
    ncol = ncol or min(len(handles), 5)
    renderer = fig.canvas.get_renderer()
    while True:
        leg = fig.legend(
            handles=handles,
            loc="outside lower center",
            ncol=ncol,
            fontsize=8.5,
            frameon=False,
            handlelength=2.6,
        )
        if ncol == 1 or leg.get_window_extent(renderer).width <= 0.97 * fig.bbox.width:
            return
        leg.remove()
        ncol -= 1


def _mark_divergence(ax: Any, ctx: _Ctx, name: str, x: np.ndarray, y: np.ndarray) -> None:
    """A cross at the last finite sample of a diverged episode."""
    if ctx.results[name].status == "ok" or len(x) == 0:
        return
    good = np.isfinite(x) & np.isfinite(y)
    if good.any():
        i = np.flatnonzero(good)[-1]
        ax.plot(x[i], y[i], "x", color=ctx.colors[name], ms=9, mew=2, zorder=6)


def _robust_ylim(ax: Any, ctx: _Ctx, ok_data: list[np.ndarray], all_data: list[np.ndarray], pad: float = 0.08) -> None:
    """If some episode diverged, fit the y-limits to the others (allowing the diverged traces up
    to 3x that range), so a blown-up trace does not flatten the rest."""
    if len(ctx.ok) == len(ctx.results) or not ok_data:
        return
    ok = np.concatenate([d[np.isfinite(d)].ravel() for d in ok_data]) if ok_data else np.array([])
    if ok.size == 0:
        return
    lo, hi = float(ok.min()), float(ok.max())
    span = max(hi - lo, 1e-12)
    al = np.concatenate([d[np.isfinite(d)].ravel() for d in all_data]) if all_data else ok
    lo = max(float(al.min()), lo - 3 * span) if al.size else lo
    hi = min(float(al.max()), hi + 3 * span) if al.size else hi
    span = max(hi - lo, 1e-12)
    ax.set_ylim(lo - pad * span, hi + pad * span)


def _time_axes(axes: np.ndarray, ctx: _Ctx, t_max: float) -> None:
    for ax in axes.ravel():
        ax.set_xlim(0.0, t_max)
        ax.grid(True, lw=0.3, alpha=0.6)
    for ax in axes[-1, :]:
        ax.set_xlabel("time t (s)")


def _t_max(ctx: _Ctx) -> float:
    ends = [float(r.t[-1]) for r in ctx.results.values() if r.n]
    return max([ctx.sc.duration] + ends) if ends else float(ctx.sc.duration)


def _stacked(
    ctx: _Ctx,
    title: str,
    key: Callable[[Any], np.ndarray],
    ylabels: Sequence[str],
    desired: Callable[[Any], np.ndarray] | None = None,
    zero_line: bool = False,
) -> Figure:
    """Three stacked time plots (one per channel), every controller overlaid."""
    fig, axes = _new_figure(title, 3, 1, sharex=True)
    for i, ax in enumerate(axes[:, 0]):
        ok_data, all_data = [], []
        for n, r in ctx.results.items():
            y = key(r)[:, i]
            ax.plot(r.t, y, color=ctx.colors[n], lw=1.1, zorder=ctx.z(n))
            _mark_divergence(ax, ctx, n, r.t, y)
            all_data.append(y)
            if r.status == "ok":
                ok_data.append(y)
        if desired is not None:
            ref = _reference_run(ctx)
            if ref is not None:
                yd = desired(ref)[:, i]
                ax.plot(ref.t, yd, **DESIRED, zorder=2)
                ok_data.append(yd)
                all_data.append(yd)
        if zero_line:
            ax.axhline(0.0, color="0.6", lw=0.6, zorder=0)
        _mark_events(ax, ctx)
        _robust_ylim(ax, ctx, ok_data, all_data)
        ax.set_ylabel(ylabels[i])
    _time_axes(axes, ctx, _t_max(ctx))
    handles = _controller_handles(ctx)
    if desired is not None:
        handles.append(Line2D([], [], **DESIRED, label="desired"))
    _legend(fig, handles + _event_handles(ctx))
    return fig


def _reference_run(ctx: _Ctx) -> Any | None:
    """The longest episode (its desired series cover the most time; all share the reference)."""
    runs = [r for r in ctx.results.values() if r.n]
    return max(runs, key=lambda r: r.n) if runs else None


# ------------------------------------------------------------------------------------------
# the figures
# ------------------------------------------------------------------------------------------
def fig03_actuator_motion(ctx: _Ctx) -> Figure:
    return _stacked(
        ctx,
        "Actuator motion: slider positions q_i vs desired",
        lambda r: _series(r, "q", MM),
        [f"q{i + 1} (mm)" for i in range(3)],
        desired=lambda r: _series(r, "q_d", MM),
    )


def fig04_joint_errors(ctx: _Ctx) -> Figure:
    return _stacked(
        ctx,
        "Joint tracking errors e_i = q_i - q_d,i",
        lambda r: _series(r, "q", MM) - _series(r, "q_d", MM),
        [f"e{i + 1} (mm)" for i in range(3)],
        zero_line=True,
    )


def fig05_workspace_trajectories(ctx: _Ctx) -> Figure:
    return _stacked(
        ctx,
        "End-effector position vs desired trajectory (workspace)",
        lambda r: _series(r, "p", MM),
        [f"{c} (mm)" for c in "xyz"],
        desired=lambda r: _series(r, "p_d", MM),
    )


def fig06_task_errors(ctx: _Ctx) -> Figure:
    return _stacked(
        ctx,
        "Task-space tracking errors p - p_d",
        lambda r: _series(r, "p", MM) - _series(r, "p_d", MM),
        [f"e_{c} (mm)" for c in "xyz"],
        zero_line=True,
    )


def _plot_paths_xy(ax: Any, ctx: _Ctx, t_window: tuple[float, float] | None = None) -> list[np.ndarray]:
    """Actual xy paths (mm) of every controller, a dot where the fault starts; returns the drawn xy."""
    drawn = []
    for n, r in ctx.results.items():
        p = _series(r, "p", MM)
        sel = np.ones(r.n, bool) if t_window is None else (r.t >= t_window[0]) & (r.t <= t_window[1])
        if not sel.any():
            continue
        ax.plot(p[sel, 0], p[sel, 1], color=ctx.colors[n], lw=1.2, zorder=ctx.z(n, 7))
        _mark_divergence(ax, ctx, n, p[sel, 0], p[sel, 1])
        drawn.append(p[sel, :2])
        if ctx.tf is not None and r.n and r.t[0] <= ctx.tf <= r.t[-1]:
            k = int(np.searchsorted(r.t, ctx.tf))
            if sel[min(k, r.n - 1)]:
                ax.plot(*p[min(k, r.n - 1), :2], "o", color=ctx.colors[n], mec="k", mew=0.5, ms=5, zorder=8)
    return drawn


def min_clearance(results: dict[str, Any], sc: Any) -> dict[str, tuple[float, int, float]]:
    """Per controller (clearance m, 1-based obstacle, time s) -- see metrics.obstacle_clearance."""
    from deltaftc.analysis.metrics import obstacle_clearance

    out = {}
    for n, r in results.items():
        c = obstacle_clearance(r, sc)
        if c is not None:
            out[n] = c
    return out


def fig07_paths(ctx: _Ctx) -> Figure:
    sc = ctx.sc
    info = getattr(sc, "trajectory_info", {}) or {}
    has_zoom = ctx.tf is not None and any(r.n and r.t[-1] >= ctx.tf for r in ctx.results.values())
    fig, axes = _new_figure("End-effector paths in the working plane", 1, 2 if has_zoom else 1)
    ax = axes[0, 0]
    ref = _reference_run(ctx)
    pts = np.asarray(getattr(sc, "traj_points", np.zeros((0, 3))), float)
    handles: list[Any] = []
    planned = False
    if info.get("mode") == "obstacles":
        planned = _try_plot_plan(ax, ctx, info, pts, handles)
    if not planned:
        if ref is not None:
            pd_ = _series(ref, "p_d", MM)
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
    clear = min_clearance(ctx.results, sc) if planned else {}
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
            pd_ = _series(ref, "p_d", MM)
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
        p = _series(r, "p", MM)[k]
        for a in axes[0, :]:
            a.plot(p[0], p[1], "D", ms=6, mfc="none", mec=ctx.colors[n], mew=1.6, zorder=9)
    if closest:
        ctrl.append(
            Line2D([], [], ls="none", marker="D", ms=6, mfc="none", mec="0.3", mew=1.6, label="closest approach")
        )
    if ctx.tf is not None:
        ctrl.append(Line2D([], [], ls="none", marker="o", mfc="0.5", mec="k", mew=0.5, ms=5, label="position at T_f"))
    _legend(fig, ctrl + handles, ncol=3 if clear else 4)
    return fig


def _try_plot_plan(
    ax: Any, ctx: _Ctx, info: dict[str, Any], pts: np.ndarray, handles: list[Any], with_path: bool = True
) -> bool:
    """Obstacles mode: the planner's own drawing (workspace slice, obstacles, margins, plan);
    its legend entries are moved to ``handles`` (for the figure legend).  False if unavailable."""
    try:
        from deltaftc.scenario import planning

        plot_plan = planning.plot_plan
    except (ImportError, AttributeError):
        return False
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


def fig08_forces(ctx: _Ctx) -> Figure:
    sat = ctx.saturation
    peak = max((_absmax(_series(r, k)) for r in ctx.results.values() for k in ("tau_cmd", "tau_sat")), default=0.0)
    near = peak >= 0.6 * sat  # draw the bounds in view only when the forces come near them
    note = "" if near else f": bounds off scale, peak |tau_cmd| = {peak:.1f} N"
    fig, axes = _new_figure(f"Actuator forces (saturation |tau| <= {sat:g} N{note})", 3, 2, sharex=True)
    for col, key in enumerate(("tau_sat", "tau_applied")):
        for i in range(3):
            ax = axes[i, col]
            ok_data, all_data = [], []
            for n, r in ctx.results.items():
                y = _series(r, key)[:, i]
                ax.plot(r.t, y, color=ctx.colors[n], lw=1.0, zorder=ctx.z(n))
                _mark_divergence(ax, ctx, n, r.t, y)
                if col == 0:
                    yc = _series(r, "tau_cmd")[:, i]
                    clipped = np.abs(yc - y) > 1e-9
                    if np.any(clipped):  # the command before saturation, where it differs
                        yc = np.where(clipped, yc, np.nan)
                        ax.plot(r.t, yc, color=ctx.colors[n], ls="--", lw=0.8, zorder=ctx.z(n, 2))
                all_data.append(y)
                if r.status == "ok":
                    ok_data.append(y)
            if near:
                for s in (1, -1):
                    ax.axhline(s * sat, color="#d62728", lw=1.0, ls="--", zorder=1)
                ok_data.append(np.array([sat, -sat]))
                all_data.append(np.array([sat, -sat]))
            _mark_events(ax, ctx)
            _robust_ylim(ax, ctx, ok_data, all_data)
            ax.set_ylabel(f"tau_sat,{i + 1} (N)" if col == 0 else f"applied {i + 1} (N)")
        axes[0, col].set_title(
            "command sent to the motors tau_sat (dashed: tau_cmd where clipped)"
            if col == 0
            else "total force on the sliders: tau_sat + delta_tau + d",
            fontsize=10,
        )
    _time_axes(axes, ctx, _t_max(ctx))
    extra = []
    if near:
        extra.append(Line2D([], [], color="#d62728", lw=1.0, ls="--", label=f"saturation ±{sat:g} N"))
    if any(np.any(np.abs(_series(r, "tau_cmd") - _series(r, "tau_sat")) > 1e-9) for r in ctx.results.values()):
        extra.append(Line2D([], [], color="0.3", lw=0.8, ls="--", label="tau_cmd (before saturation)"))
    _legend(fig, _controller_handles(ctx) + extra + _event_handles(ctx))
    return fig


CRITERIA = ("ITAE", "ITASE", "IASE")


def fig09_criteria(ctx: _Ctx) -> Figure:
    fig, axes = _new_figure("Error criteria of eq 62 (lower is better)", 1, 2)
    mdoc = ctx.doc.get("controllers", {})
    names = list(ctx.results)
    units = ctx.doc.get("units", {})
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
        ax.set_yscale("log")
        if vals_all:
            ax.set_ylim(min(vals_all) / 4, max(vals_all) * 12)
        ax.set_xticks(np.arange(len(CRITERIA)))
        ax.set_xticklabels([f"{c}{suffix}\n({units.get(c, '')})" for c in CRITERIA])
        ax.set_title(what, fontsize=10)
        ax.set_ylabel("criterion value (log scale)")
        ax.grid(True, axis="y", which="both", lw=0.3, alpha=0.6)
    handles = [
        Patch(
            facecolor=ctx.colors[n],
            hatch="//" if ctx.results[n].status != "ok" else None,
            label=ctx.label(n) + ("" if ctx.results[n].status == "ok" else ": integrals up to divergence only"),
        )
        for n in names
    ]
    _legend(fig, handles)
    return fig


def fig10_velocity_estimates(ctx: _Ctx) -> Figure:
    fig, axes = _new_figure(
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
                yt = _series(r, true, MM)[:, i]
                ye = _series(r, est, MM)[:, i]
                ax.plot(r.t, yt, color=ctx.colors[n], **TRUE_STYLE, zorder=ctx.z(n, 2))
                ax.plot(r.t, ye, color=ctx.colors[n], **EST_STYLE, zorder=ctx.z(n))
                _mark_divergence(ax, ctx, n, r.t, ye)
                all_data += [yt, ye]
                if r.status == "ok":
                    ok_data += [yt, ye]
            _mark_events(ax, ctx)
            _robust_ylim(ax, ctx, ok_data, all_data)
            ax.set_ylabel(f"{names[i]} (mm/s)")
        ax = axes[3, col]
        for n, r in ctx.results.items():
            err = np.linalg.norm(_series(r, est, MM) - _series(r, true, MM), axis=1)
            ax.plot(r.t, _moving_rms(err, RMS_WINDOW / r.dt), color=ctx.colors[n], lw=1.0, zorder=ctx.z(n))
        _mark_events(ax, ctx)
        ax.set_ylim(bottom=0.0)
        ax.set_ylabel(f"error norm\n{RMS_WINDOW * 1e3:g} ms RMS (mm/s)")
        axes[0, col].set_title(
            "joint space: qd_hat vs qd" if col == 0 else "workspace: pd_hat = J(q) qd_hat vs pd", fontsize=10
        )
    _time_axes(axes, ctx, _t_max(ctx))
    style = [
        Line2D([], [], color="0.4", **TRUE_STYLE, label="true (MuJoCo)"),
        Line2D([], [], color="0.2", **EST_STYLE, label="estimate (observer)"),
    ]
    _legend(fig, _controller_handles(ctx) + style + _event_handles(ctx))
    return fig


RMS_WINDOW = 0.02  # s, moving RMS of the velocity-estimation error in fig10


def _moving_rms(x: np.ndarray, n: float) -> np.ndarray:
    """Centred moving RMS over about n samples (NaNs count as zero; no RuntimeWarnings)."""
    n = max(1, int(round(n)))
    x2 = np.where(np.isfinite(x), x, 0.0) ** 2
    if len(x2) == 0:
        return x2
    k = np.ones(n) / n
    return np.sqrt(np.convolve(x2, k, mode="same"))


def fig11_residuals(ctx: _Ctx) -> Figure:
    fig, axes = _new_figure("Fault-detection residuals r = LPF(M z_hat) vs threshold", 3, 1, sharex=True)
    for i, ax in enumerate(axes[:, 0]):
        ok_data, all_data = [], []
        thr = float(ctx.threshold[i]) if len(ctx.threshold) > i else None
        for n, r in ctx.results.items():
            y = _series(r, "residual")[:, i]
            ax.plot(r.t, y, color=ctx.colors[n], lw=1.0, zorder=ctx.z(n))
            _mark_divergence(ax, ctx, n, r.t, y)
            t_end = float(r.t[-1]) if r.n else -np.inf
            al = [a for a in r.alarms if int(a[1]) == i + 1 and a[0] <= t_end + 1e-12]
            if al:
                ta = np.array([a[0] for a in al], float)
                k = np.clip(np.searchsorted(r.t, ta), 0, max(r.n - 1, 0))
                ax.plot(ta, y[k], "v", color=ctx.colors[n], mec="k", mew=0.4, ms=6, zorder=5)
            all_data.append(y)
            if r.status == "ok":
                ok_data.append(y)
        if thr is not None:
            for s in (1, -1):
                ax.axhline(s * thr, color="k", lw=1.1, ls="--", zorder=2)
            ok_data.append(np.array([thr, -thr]))
            all_data.append(np.array([thr, -thr]))
        _mark_events(ax, ctx)
        _robust_ylim(ax, ctx, ok_data, all_data)
        ax.set_ylabel(f"r{i + 1} (N)")
    _time_axes(axes, ctx, _t_max(ctx))
    thr_txt = ", ".join(f"{x:g}" for x in ctx.threshold)
    extra = [
        Line2D([], [], color="k", lw=1.1, ls="--", label=f"threshold ±[{thr_txt}] N"),
        Line2D([], [], ls="none", marker="v", mfc="0.6", mec="k", mew=0.4, ms=6, label="alarm (rising edge)"),
    ]
    _legend(fig, _controller_handles(ctx) + extra + _event_handles(ctx))
    return fig


def _fault_panels(ctx: _Ctx, axes: Sequence[Any], window: tuple[float, float] | None) -> None:
    for i, ax in enumerate(axes):
        ok_data, all_data = [], []
        for n, r in ctx.results.items():
            sel = np.ones(r.n, bool) if window is None else (r.t >= window[0]) & (r.t <= window[1])
            truth = (_series(r, "fault") + _series(r, "dist"))[sel, i]
            est = _series(r, "fault_est")[sel, i]
            ax.plot(r.t[sel], truth, color=ctx.colors[n], **TRUE_STYLE, zorder=ctx.z(n, 2))
            ax.plot(r.t[sel], est, color=ctx.colors[n], **EST_STYLE, zorder=ctx.z(n))
            _mark_divergence(ax, ctx, n, r.t[sel], est)
            all_data += [truth, est]
            if r.status == "ok":
                ok_data += [truth, est]
        _mark_events(ax, ctx, window)
        _robust_ylim(ax, ctx, ok_data, all_data)
        ax.set_ylabel(f"channel {i + 1} (N)")


def fig12_fault_estimate(ctx: _Ctx) -> Figure:
    fig, axes = _new_figure(
        "Fault estimate M z_hat vs true fault + disturbance (thick light: true, thin: estimate)", 3, 1, sharex=True
    )
    _fault_panels(ctx, axes[:, 0], None)
    _time_axes(axes, ctx, _t_max(ctx))
    style = [
        Line2D([], [], color="0.4", **TRUE_STYLE, label="true delta_tau + d"),
        Line2D([], [], color="0.2", **EST_STYLE, label="estimate M z_hat"),
    ]
    _legend(fig, _controller_handles(ctx) + style + _event_handles(ctx))
    return fig


def fig13_fault_transient(ctx: _Ctx) -> Figure:
    if ctx.tf is not None:
        win = (ctx.tf + TRANSIENT_WINDOW[0], ctx.tf + TRANSIENT_WINDOW[1])
        lo, hi = TRANSIENT_WINDOW
        title = f"Fault transient: t = {win[0]:.2f} .. {win[1]:.2f} s (T_f {lo:+g} s .. T_f {hi:+g} s)"
    else:
        win = (0.0, _t_max(ctx))
        title = "No fault in this scenario: whole episode"
    fig, axes = _new_figure(title, 3, 2, sharex=True)
    for i in range(3):
        ax = axes[i, 0]
        ok_data, all_data = [], []
        for n, r in ctx.results.items():
            sel = (r.t >= win[0]) & (r.t <= win[1])
            e = (_series(r, "q", MM) - _series(r, "q_d", MM))[sel, i]
            ax.plot(r.t[sel], e, color=ctx.colors[n], lw=1.1, zorder=ctx.z(n))
            _mark_divergence(ax, ctx, n, r.t[sel], e)
            all_data.append(e)
            if r.status == "ok":
                ok_data.append(e)
        ax.axhline(0.0, color="0.6", lw=0.6, zorder=0)
        _mark_events(ax, ctx, win)
        _robust_ylim(ax, ctx, ok_data, all_data)
        ax.set_ylabel(f"e{i + 1} (mm)")
    axes[0, 0].set_title("joint errors q_i - q_d,i", fontsize=10)
    _fault_panels(ctx, axes[:, 1], win)
    axes[0, 1].set_title("fault: true delta_tau + d (thick light) vs estimate M z_hat (thin)", fontsize=10)
    for ax in axes.ravel():
        ax.set_xlim(*win)
        ax.grid(True, lw=0.3, alpha=0.6)
    for ax in axes[-1, :]:
        ax.set_xlabel("time t (s)")
    _legend(fig, _controller_handles(ctx) + _event_handles(ctx))
    return fig


def fig14_sensor_faults(ctx: _Ctx) -> Figure:
    """Measurement error (q_meas - q) and reconstruction error (q_used - q) per channel, the
    kinematic-consistency residual against its threshold, and every diagnosis decision."""
    name = next(iter(ctx.results))
    r = ctx.results[name]
    fig, axes = _new_figure(f"Sensor faults and their diagnosis ({name})", 3, 2, sharex=True)
    kin_thr = float(getattr(getattr(ctx.sc, "diagnosis", None), "kin_threshold", 5e-4)) * MM
    events = list(getattr(r, "events", []) or [])
    cam = bool(getattr(getattr(ctx.sc, "camera", None), "enabled", False))
    for i in range(3):
        ax, axr = axes[i, 0], axes[i, 1]
        meas = (_series(r, "q_meas") - _series(r, "q"))[:, i] * MM
        used = (_series(r, "q_used") - _series(r, "q"))[:, i] * MM
        ax.plot(r.t, meas, color="#d62728", lw=1.8, alpha=0.6, label="measured - true")
        ax.plot(r.t, used, color="#1f77b4", lw=0.9, label="used for control - true")
        ax.set_ylabel(f"channel {i + 1} (mm)")
        kr = _series(r, "kin_residual")[:, i] * MM
        good = np.isfinite(kr)
        if good.any():
            axr.plot(r.t[good], kr[good], color="#2ca02c", lw=0.9, label="q_meas - IK(p_cam)")
            for s_ in (1, -1):
                axr.axhline(s_ * kin_thr, color="k", lw=1.0, ls="--")
            lim = max(3 * kin_thr, min(_absmax(kr[good]) * 1.1, 50 * kin_thr))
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
        for e in events:
            if e.get("channel") in (i + 1, None):
                color = "#9467bd" if e["class"] == "sensor" else "#ff7f0e"
                for a_ in (ax, axr):
                    a_.axvline(e["t"], color=color, lw=1.2, ls=":")
        _mark_events(ax, ctx)
    axes[0, 0].set_title("position error of the reading (mm)")
    axes[0, 1].set_title(f"kinematic-consistency residual vs ±{kin_thr:g} mm")
    _time_axes(axes, ctx, _t_max(ctx))
    handles = [
        Line2D([], [], color="#d62728", lw=1.8, alpha=0.6, label="measured - true"),
        Line2D([], [], color="#1f77b4", lw=0.9, label="used for control - true (reconstruction)"),
        Line2D([], [], color="#2ca02c", lw=0.9, label="q_meas - IK(p_cam)"),
        Line2D([], [], color="k", lw=1.0, ls="--", label="kinematic threshold"),
        Line2D([], [], color="#9467bd", lw=1.2, ls=":", label="decision: sensor fault"),
        Line2D([], [], color="#ff7f0e", lw=1.2, ls=":", label="decision: actuator fault"),
    ]
    _legend(fig, handles + _event_handles(ctx))
    return fig


_DRAW = {
    "fig03_actuator_motion": fig03_actuator_motion,
    "fig04_joint_errors": fig04_joint_errors,
    "fig05_workspace_trajectories": fig05_workspace_trajectories,
    "fig06_task_errors": fig06_task_errors,
    "fig07_paths": fig07_paths,
    "fig08_forces": fig08_forces,
    "fig09_criteria": fig09_criteria,
    "fig10_velocity_estimates": fig10_velocity_estimates,
    "fig11_residuals": fig11_residuals,
    "fig12_fault_estimate": fig12_fault_estimate,
    "fig13_fault_transient": fig13_fault_transient,
    "fig14_sensor_faults": fig14_sensor_faults,
}


def make_context(results: dict[str, Any], doc: dict[str, Any], sc: Any, robot: Any) -> _Ctx:
    first = next(iter(results.values()), None)
    # the scenario is authoritative; the episodes' record is the fallback for a scenario-less call
    tf = sc.fault_time if hasattr(sc, "fault_time") else getattr(first, "fault_time", None)
    thr = np.asarray(
        doc.get("threshold_N") or (first.threshold if first is not None else sc.detection.threshold), float
    )
    return _Ctx(
        results=dict(results),
        colors=controller_colors(list(results)),
        sc=sc,
        robot=robot,
        doc=doc,
        tf=None if tf is None else float(tf),
        saturation=float(getattr(sc, "saturation", 100.0)),
        threshold=thr,
    )


def _any_sensor_story(results: dict[str, Any]) -> bool:
    """Sensor faults, sensor decisions or a redundant camera's samples: otherwise fig14 has nothing to show."""
    return any(has_sensor_story(r) for r in results.values())


# figures drawn only where the episodes have something for them (unless asked for with ``only``)
_ONLY_WHEN: dict[str, Callable[[dict[str, Any]], bool]] = {"fig14_sensor_faults": _any_sensor_story}


def write_all(
    results: dict[str, Any],
    doc: dict[str, Any],
    sc: Any,
    out: Path,
    robot: Any = None,
    report: bool = True,
    only: Sequence[str] | None = None,
) -> list[Path]:
    """Write every figure to OUT/figures/*.png (then OUT/report.md and .html); returns the PNG paths.

    ``only``: draw just these figures (file stems of FIGURES); ``report=False``: no report."""
    out = Path(out)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    if robot is None:
        from deltaftc.model.robot import DeltaRobot

        robot = DeltaRobot.default()
    ctx = make_context(results, doc, sc, robot)
    paths = []
    stems = [stem for stem, _ in FIGURES]
    unknown = sorted(set(only or ()) - set(stems))
    if unknown:
        raise ValueError(f"unknown figure(s) {unknown}; known: {stems}")
    for stem in stems:
        if only is not None and stem not in only:
            continue
        if only is None and stem in _ONLY_WHEN and not _ONLY_WHEN[stem](results):
            continue
        fig = _DRAW[stem](ctx)
        paths.append(_save(fig, fig_dir / f"{stem}.png"))
    if report:
        from deltaftc.viz.report import write_report

        write_report(doc, sc, out, paths, results=results)
    return paths
