"""The outputs of a run written side by side: the figures drawn in worker processes while this
process writes the data, the report and the recording.

    views = write_run(out, sc, results, doc, robot, figures=True, recording=True, video=False,
                      fmt="png", progress=Progress())

What is written is exactly what `deltaftc.viz.outputs` writes one after the other (`write_data`,
`write_figures`, `write_recording`, `render_results`), file for file; only the order in time
changes.  The figures are split into groups of about equal cost, each drawn by a process forked
from this one (it inherits the episodes and the figure context: nothing is pickled), which
reports every figure it has written back through a pipe (the progress display counts them).
Where processes cannot be forked (no ``fork`` start method) or ``workers`` is 1, the figures are
drawn here, in order.  A figure that fails in a worker fails the run: its error (an OSError as
an OSError, so a full disk reads as one) is raised here once this process's own work is done,
and a Ctrl-C ends the workers with the run.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import threading
import time
import traceback
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from deltaftc.engine.progress import QUIET, Progress
from deltaftc.record import EpisodeResult
from deltaftc.viz.outputs import write_data
from deltaftc.viz.recording import write_recording
from deltaftc.viz.video import render_results

# relative CPU cost of each figure (measured: `deltaftc bench`'s main job), to balance the groups
FIGURE_COST = {
    "fig07_paths": 1.6,
    "fig08_forces": 1.6,
    "fig09_criteria": 1.8,
    "fig10_velocity_estimates": 1.8,
    "fig12_fault_estimate": 1.4,
}


def default_workers() -> int:
    """Figure workers: one per CPU this process may run on, at most 2 (with this process writing
    the recording, two keep a 2-core machine busy), 1 where processes cannot be forked."""
    if "fork" not in mp.get_all_start_methods():
        return 1
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    return max(1, min(2, cpus))


def groups(stems: Sequence[str], k: int) -> list[list[str]]:
    """`stems` in k groups of about equal cost (`FIGURE_COST`, 1 otherwise), each in FIGURES order."""
    k = max(1, min(k, len(stems)))
    load = [0.0] * k
    out: list[list[str]] = [[] for _ in range(k)]
    for s in sorted(stems, key=lambda s: -FIGURE_COST.get(s, 1.0)):
        i = load.index(min(load))
        out[i].append(s)
        load[i] += FIGURE_COST.get(s, 1.0)
    order = {s: j for j, s in enumerate(stems)}
    return [sorted(g, key=order.__getitem__) for g in out if g]


class FigureWorkerError(RuntimeError):
    """A figure worker failed (its traceback in the message)."""


def write_run(
    out: Path,
    sc: Any,
    results: Mapping[str, EpisodeResult],
    doc: Mapping[str, Any],
    robot: Any,
    *,
    data: bool = True,
    figures: bool = True,
    recording: bool = True,
    video: bool = False,
    fmt: str = "png",
    progress: Progress | None = None,
    workers: int | None = None,
) -> list[str]:
    """Write the outputs of a run into OUT (see the module docstring); what was written, relative
    to OUT (data: metrics.json, timeseries/, episodes/ -- not listed)."""
    out = Path(out)
    progress = progress or QUIET
    written: list[str] = []
    video_dir = None
    if video:
        with progress.phase("video", "videos/") as _:
            video_dir = render_results(dict(results), sc, out / "videos")
        written.append("videos/")
    pool = None
    paths: list[Path] = []
    if figures:
        # matplotlib and the figure context: made here once, inherited by every worker
        from deltaftc.viz import figures as fig_mod
        from deltaftc.viz import report

        stems = fig_mod.figure_stems(dict(results))
        paths = [fig_mod.figure_path(out, s, fmt) for s in stems]
        (out / "figures").mkdir(parents=True, exist_ok=True)
        ctx = fig_mod.make_context(dict(results), dict(doc), sc, robot)
        k = default_workers() if workers is None else workers
        pool = _FigurePool(ctx, out, fmt, groups(stems, k), progress) if k > 1 and len(stems) > 1 else None
        written += ["figures/", "report.md", "report.html"]
    try:
        if data:
            with progress.phase("data", "metrics.json, timeseries/, episodes/"):
                write_data(out, results, doc)
        if figures:
            if pool is None:
                t0 = time.perf_counter()
                for s, p in zip(stems, paths, strict=True):
                    fig_mod.draw_figure(ctx, s, p, fmt)
                progress.done("figures", f"{len(paths)} {fmt} figures", time.perf_counter() - t0)
            with progress.phase("report", "report.md, report.html"):
                report.write_report(dict(doc), sc, out, paths, results=dict(results))
        if recording:
            with progress.phase("recording", "recording.rrd"):
                write_recording(results, sc, out / "recording.rrd", video_dir=video_dir)
            written.append("recording.rrd")
        if pool is not None:
            pool.join()
    finally:
        if pool is not None:
            pool.close()
    return written


class _FigurePool:
    """Forked processes drawing groups of figures; `join` waits for them and raises their error."""

    def __init__(self, ctx: Any, out: Path, fmt: str, work: list[list[str]], progress: Progress) -> None:
        self.n = sum(len(g) for g in work)
        what = f"{self.n} {fmt} figures in {len(work)} processes"
        self._phase = progress.phase("figures", what, total=self.n, unit="figure")
        self.advance = self._phase.__enter__()
        self._open = True
        self.errors: list[tuple[Any, ...]] = []
        self.count = 0
        fork = mp.get_context("fork")
        for stream in (sys.stdout, sys.stderr):  # a worker must not write this process's buffered output again
            stream.flush()
        self.procs, self.threads = [], []
        for group in work:
            recv, send = fork.Pipe(duplex=False)
            p = fork.Process(target=_draw_group, args=(ctx, out, fmt, group, send), daemon=True)
            p.start()
            send.close()
            t = threading.Thread(target=self._listen, args=(recv,), daemon=True)
            t.start()
            self.procs.append(p)
            self.threads.append(t)

    def _listen(self, conn: Any) -> None:
        try:
            while True:
                msg = conn.recv()
                if msg[0] == "figure":
                    self.count += 1
                    self.advance(1)
                elif msg[0] == "error":
                    self.errors.append(msg[1:])
                    return
                elif msg[0] == "end":
                    return
        except EOFError:  # the worker ended without a word: `join` reports its exit code
            return
        finally:
            conn.close()

    def join(self) -> None:
        for p in self.procs:
            p.join()
        for t in self.threads:
            t.join()
        if self.errors:
            kind, message, tb, errno, filename = self.errors[0]
            if errno is not None:
                raise OSError(errno, message, filename)
            raise FigureWorkerError(f"drawing the figures failed: {kind}: {message}\n{tb}")
        bad = [p.exitcode for p in self.procs if p.exitcode != 0]
        if bad or self.count != self.n:
            raise FigureWorkerError(
                f"a figure worker ended with exit code {bad[0] if bad else 0} ({self.count} of {self.n} figures)"
            )
        self._open = False
        self._phase.__exit__(None, None, None)

    def close(self) -> None:
        """End the workers that still run (after an error or a Ctrl-C here)."""
        for p in self.procs:
            if p.is_alive():
                p.terminate()
            p.join()
        if self._open:  # the bar ends without the phase's line
            self._open = False
            self._phase.gen.close()  # type: ignore[attr-defined]


def _draw_group(ctx: Any, out: Path, fmt: str, stems: list[str], conn: Any) -> None:
    """A worker: draw `stems`, saying so after each; an error is sent, not raised."""
    from deltaftc.viz import figures as fig_mod

    try:
        for s in stems:
            fig_mod.draw_figure(ctx, s, fig_mod.figure_path(out, s, fmt), fmt)
            conn.send(("figure", s))
        conn.send(("end",))
    except BaseException as exc:  # noqa: BLE001 - every failure goes back to the run
        errno = getattr(exc, "errno", None) if isinstance(exc, OSError) else None
        message = exc.strerror if errno is not None and exc.strerror else str(exc)
        filename = getattr(exc, "filename", None)
        conn.send(("error", type(exc).__name__, message, traceback.format_exc(), errno, filename))
        conn.close()
        os._exit(1)
    conn.close()
