"""What the figures share: the figure context, the common styles, and helpers for event marks,
legends, divergence and axis limits."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import rc_context
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FixedFormatter, LogFormatterSciNotation

from deltaftc.analysis.timeline import Timeline
from deltaftc.viz import style

DPI = 100
FIGSIZE_IN = (10.0, 7.0)
FIGSIZE_PX = (int(FIGSIZE_IN[0] * DPI), int(FIGSIZE_IN[1] * DPI))  # (width, height) of every PNG

MM = 1e3

DESIRED = {"color": "0.45", "ls": "-", "lw": 3.4, "alpha": 0.45}  # a grey band under the traces
FAULT_LINE = {"color": style.ONSET_LINE, "ls": "-.", "lw": 1.3}
DETECT_STYLE = {"ls": ":", "lw": 1.6}
TRUE_STYLE = {"lw": 2.6, "alpha": 0.35}  # "true" traces: thick and light ...
EST_STYLE = {"lw": 0.9}  # ... estimates drawn thin on top
TRANSIENT_WINDOW = (-0.05, 0.3)  # s around T_f: the zoom on the fault transient


@dataclass
class FigureContext:
    """What every figure draws from: the episodes, their fault timelines, colours, the scenario."""

    results: dict[str, Any]  # name -> EpisodeResult
    timelines: dict[str, Timeline]
    colors: dict[str, str]
    sc: Any
    robot: Any
    doc: dict[str, Any]
    tf: float | None
    saturation: float
    threshold: np.ndarray

    @property
    def ok(self) -> list[str]:
        """The controllers whose episodes ran to their end (ok or unrecoverable)."""
        return [n for n, r in self.results.items() if r.status != "diverged"]

    def z(self, name: str, base: float = 3.0) -> float:
        """z-order of a controller's traces: the first controller (the proposed one) on top."""
        names = list(self.results)
        return base + 0.01 * (len(names) - names.index(name))

    def label(self, name: str) -> str:
        r = self.results[name]
        if r.status == "unrecoverable":
            return f"{name} (unrecoverable)"
        if r.status != "diverged":
            return name
        t_end = float(r.t[-1]) if r.n else 0.0
        return f"{name} (diverged, {t_end:.3f} s)"


def series(r: Any, key: str, scale: float = 1.0) -> np.ndarray:
    """A copy of a series with non-finite entries set to NaN (so plots and limits ignore them)."""
    a = np.array(r[key], dtype=float, copy=True)
    a[~np.isfinite(a)] = np.nan
    return a * scale


def absmax(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(np.abs(a).max()) if a.size else 0.0


def new_figure(title: str, nrows: int = 1, ncols: int = 1, **kw: Any) -> tuple[Figure, np.ndarray]:
    """A figure of FIGSIZE_PX with a grid of axes, laid out by `arrange` when it is saved."""
    fig = Figure(figsize=FIGSIZE_IN, dpi=DPI)
    FigureCanvasAgg(fig)
    # titles at a fixed height (no top tick labels to clear): matplotlib need not measure every
    # axis below a title at each draw to place it
    with rc_context({"axes.titley": 1.0}):
        axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    fig.suptitle(title, fontsize=12)
    return fig, axes


# The fixed layout (pixels).  A layout engine (constrained layout) measured every tick label and
# title twice before the figure was drawn -- half the cost of a figure; these margins hold the
# figures' labels (up to 7-character tick labels and two-line axis labels) without measuring them.
LEFT_PX, RIGHT_PX, TOP_PX, BOTTOM_PX = 74, 22, 36, 46  # around the grid; the legend is added below
TITLE_PX, LINE_PX = 20, 14  # an axes title above the first row; one more line of a label
HGAP_PX, HGAP_SHARED_PX, WGAP_PX = 50, 10, 84  # between rows (with / without x tick labels), columns
LEGEND_PAD_PX = 4


def _lines(text: str) -> int:
    return text.count("\n") + 1 if text else 0


def _fixed_labels(axis: Any) -> list[str]:
    """The tick labels an axis was given as text (`set_xticklabels`); numbers (every other
    formatter) are one line each, and need not be formatted to know it."""
    fmt = axis.get_major_formatter()
    return [str(t) for t in fmt.seq] if isinstance(fmt, FixedFormatter) else []


def arrange(fig: Figure) -> None:
    """Place the grid of axes (and the figure legend below it) at fixed pixel margins: no layout
    engine, no text measured but the legend's.  Called by `save`; idempotent."""
    axes = [ax for ax in fig.axes if ax.get_subplotspec() is not None]
    if not axes:
        return
    w, h = fig.bbox.width, fig.bbox.height
    gs = axes[0].get_subplotspec().get_gridspec()
    nrows, ncols = gs.get_geometry()
    bottom = BOTTOM_PX
    if fig.legends:
        leg = fig.legends[0]
        leg.set_bbox_to_anchor((0.5, LEGEND_PAD_PX / h), transform=fig.transFigure)
        bottom += leg.get_window_extent(fig.canvas.get_renderer()).height + LEGEND_PAD_PX
    first_row = [ax for ax in axes if ax.get_subplotspec().is_first_row()]
    top = TOP_PX + (TITLE_PX * max(_lines(ax.get_title()) for ax in first_row) if first_row else 0)
    ylab = max(_lines(ax.get_ylabel()) for ax in axes)
    left = LEFT_PX + LINE_PX * max(ylab - 1, 0)
    xtick = max((_lines(t) for ax in axes for t in _fixed_labels(ax.xaxis)), default=1)
    bottom += LINE_PX * max(xtick - 1, 0)
    inner_labels = any(
        ax.xaxis.get_tick_params()["labelbottom"] for ax in axes if not ax.get_subplotspec().is_last_row()
    )
    hgap = HGAP_PX if inner_labels else HGAP_SHARED_PX
    wgap = WGAP_PX + LINE_PX * max(ylab - 1, 0)
    avail_h = h - top - bottom
    avail_w = w - left - RIGHT_PX
    cell_h = max((avail_h - (nrows - 1) * hgap) / nrows, 1.0)
    cell_w = max((avail_w - (ncols - 1) * wgap) / ncols, 1.0)
    fig.subplots_adjust(
        left=left / w,
        right=1 - RIGHT_PX / w,
        top=1 - top / h,
        bottom=bottom / h,
        hspace=hgap / cell_h,
        wspace=wgap / cell_w,
    )


_SUPERSCRIPT = str.maketrans("0123456789-.", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻·")


class LogFormatter(LogFormatterSciNotation):
    """matplotlib's log-axis labels (10^k at the decades, m×10^k where it labels more) as plain
    text with Unicode superscripts: the same labels without the mathtext parser, which cost a
    third of a figure with a log axis."""

    def __call__(self, x: float, pos: int | None = None) -> str:
        text = super().__call__(x, pos)
        if not text.startswith("$"):
            return text
        body = text.strip("$").replace(r"\mathdefault", "").replace("{", "").replace("}", "")
        body = body.replace(r"\times", "×").replace("\\", "")
        mant, _, exp = body.partition("^")
        return mant + exp.translate(_SUPERSCRIPT)


def log_axis(ax: Any) -> None:
    """A log y axis with `LogFormatter` labels."""
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(LogFormatter())
    ax.yaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False))


def save(fig: Figure, path: Path, fmt: str = "png") -> Path:
    """Lay the figure out (`arrange`) and write it to `path` in `fmt` (png, svg or pdf)."""
    arrange(fig)
    kw = {"pil_kwargs": {"compress_level": 3}} if fmt == "png" else {}
    fig.savefig(path, dpi=DPI, format=fmt, **kw)
    return path


def detect_times(ctx: FigureContext) -> dict[str, float]:
    """The actuator detection time of each controller that detected one."""
    return {n: tl.t_detect for n, tl in ctx.timelines.items() if tl.t_detect is not None}


def mark_events(ax: Any, ctx: FigureContext, xlim: tuple[float, float] | None = None) -> None:
    """Vertical lines at the fault onset and the detection instant(s)."""
    if ctx.tf is not None:
        ax.axvline(ctx.tf, **FAULT_LINE, zorder=1)
    det = detect_times(ctx)
    common = len(set(det.values())) == 1
    for n, td in det.items():
        if xlim is not None and not (xlim[0] <= td <= xlim[1]):
            continue
        ax.axvline(td, color=style.DETECT_LINE if common else ctx.colors[n], **DETECT_STYLE, zorder=1)
        if common:
            break


def event_handles(ctx: FigureContext) -> list[Any]:
    h: list[Any] = []
    if ctx.tf is not None:
        h.append(Line2D([], [], **FAULT_LINE, label=f"fault onset T_f = {ctx.tf:g} s"))
    det = detect_times(ctx)
    if det:
        if len(set(det.values())) == 1:
            td = next(iter(det.values()))
            delay = f", delay {1e3 * (td - ctx.tf):.0f} ms" if ctx.tf is not None else ""
            kind = " (false alarm: before T_f)" if ctx.tf is not None and td < ctx.tf else ""
            h.append(
                Line2D(
                    [], [], color=style.DETECT_LINE, **DETECT_STYLE, label=f"detection t_d = {td:.3f} s{delay}{kind}"
                )
            )
        else:
            for n, td in det.items():
                h.append(Line2D([], [], color=ctx.colors[n], **DETECT_STYLE, label=f"detection {n}: {td:.3f} s"))
    return h


def controller_handles(ctx: FigureContext, lw: float = 1.4) -> list[Any]:
    return [Line2D([], [], color=ctx.colors[n], lw=lw, label=ctx.label(n)) for n in ctx.results]


def legend(fig: Figure, handles: list[Any], ncol: int | None = None) -> None:
    """The figure legend below the axes, with as many columns as fit in the figure's width."""
    if not handles:
        return
    ncol = ncol or min(len(handles), 5)
    renderer = fig.canvas.get_renderer()
    while True:
        leg = fig.legend(
            handles=handles,
            loc="lower center",
            ncol=ncol,
            fontsize=8.5,
            frameon=False,
            handlelength=2.6,
        )
        if ncol == 1 or leg.get_window_extent(renderer).width <= 0.97 * fig.bbox.width:
            return
        leg.remove()
        ncol -= 1


def mark_divergence(ax: Any, ctx: FigureContext, name: str, x: np.ndarray, y: np.ndarray) -> None:
    """A cross at the last finite sample of a diverged episode."""
    if ctx.results[name].status != "diverged" or len(x) == 0:
        return
    good = np.isfinite(x) & np.isfinite(y)
    if good.any():
        i = np.flatnonzero(good)[-1]
        ax.plot(x[i], y[i], "x", color=ctx.colors[name], ms=9, mew=2, zorder=6)


def robust_ylim(
    ax: Any, ctx: FigureContext, ok_data: list[np.ndarray], all_data: list[np.ndarray], pad: float = 0.08
) -> None:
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


def time_axes(axes: np.ndarray, ctx: FigureContext, t_max: float) -> None:
    for ax in axes.ravel():
        ax.set_xlim(0.0, t_max)
        ax.grid(True, lw=0.3, alpha=0.6)
    for ax in axes[-1, :]:
        ax.set_xlabel("time t (s)")


def t_max(ctx: FigureContext) -> float:
    ends = [float(r.t[-1]) for r in ctx.results.values() if r.n]
    return max([ctx.sc.duration] + ends) if ends else float(ctx.sc.duration)


def stacked(
    ctx: FigureContext,
    title: str,
    key: Callable[[Any], np.ndarray],
    ylabels: Sequence[str],
    desired: Callable[[Any], np.ndarray] | None = None,
    zero_line: bool = False,
) -> Figure:
    """Three stacked time plots (one per channel), every controller overlaid."""
    fig, axes = new_figure(title, 3, 1, sharex=True)
    for i, ax in enumerate(axes[:, 0]):
        ok_data, all_data = [], []
        for n, r in ctx.results.items():
            y = key(r)[:, i]
            ax.plot(r.t, y, color=ctx.colors[n], lw=1.1, zorder=ctx.z(n))
            mark_divergence(ax, ctx, n, r.t, y)
            all_data.append(y)
            if r.status != "diverged":
                ok_data.append(y)
        if desired is not None:
            ref = reference_run(ctx)
            if ref is not None:
                yd = desired(ref)[:, i]
                ax.plot(ref.t, yd, **DESIRED, zorder=2)
                ok_data.append(yd)
                all_data.append(yd)
        if zero_line:
            ax.axhline(0.0, color="0.6", lw=0.6, zorder=0)
        mark_events(ax, ctx)
        robust_ylim(ax, ctx, ok_data, all_data)
        ax.set_ylabel(ylabels[i])
    time_axes(axes, ctx, t_max(ctx))
    handles = controller_handles(ctx)
    if desired is not None:
        handles.append(Line2D([], [], **DESIRED, label="desired"))
    legend(fig, handles + event_handles(ctx))
    return fig


def reference_run(ctx: FigureContext) -> Any | None:
    """The longest episode (its desired series cover the most time; all share the reference)."""
    runs = [r for r in ctx.results.values() if r.n]
    return max(runs, key=lambda r: r.n) if runs else None


def make_context(results: dict[str, Any], doc: dict[str, Any], sc: Any, robot: Any) -> FigureContext:
    """The context of a set of episodes (the metrics.json document `doc`, scenario `sc`)."""
    first = next(iter(results.values()), None)
    # the scenario is authoritative; the episodes' record is the fallback for a scenario-less call
    tf = sc.fault_time if hasattr(sc, "fault_time") else getattr(first, "fault_time", None)
    thr = np.asarray(doc.get("threshold_N") or (first.threshold if first is not None else sc.detection.margin), float)
    return FigureContext(
        results=dict(results),
        timelines={n: Timeline.from_result(r) for n, r in results.items()},
        colors=style.controller_colors(list(results)),
        sc=sc,
        robot=robot,
        doc=doc,
        tf=None if tf is None else float(tf),
        saturation=float(getattr(sc, "saturation", 100.0)),
        threshold=thr,
    )
