"""The outputs of a run written side by side: this process and forked helpers share the work.

    results = run_all(sc, robot, ref, workers=2, meanwhile=preload)   # the libraries imported meanwhile
    views = write_run(out, sc, results, doc, robot, figures=True, recording=True, video=False,
                      fmt="png", progress=Progress())

What is written is exactly what `deltaftc.viz.outputs` writes one after the other (`write_data`,
`write_figures`, `write_recording`, `render_results`), file for file; only who writes it and when
changes.  The work is a list of items -- each controller's data files (CSV and npz), each figure
-- taken in order of their cost (largest first) by whichever process is free: the helpers, forked
from this process once the episodes are done (they inherit the episodes and the figure context:
nothing is pickled), and this process, once it has written the recording (which stays here, in
the process that holds the rerun stream) and the report.  Each helper reports every item it has
done through a pipe (the progress display counts them).  Where processes cannot be forked (no
``fork`` start method, or not Linux) or ``workers`` is 1, every item is done here, in order.  An
item that fails in a helper fails the run: its error (an OSError or a user-facing error as
itself, so a full disk reads as one) is raised here once this process's own work is done, and a
Ctrl-C ends the helpers with the run.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import threading
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from deltaftc.engine import forked
from deltaftc.engine.progress import QUIET, Progress
from deltaftc.record import EpisodeResult
from deltaftc.viz.outputs import write_episode_files, write_metrics
from deltaftc.viz.recording import write_recording
from deltaftc.viz.video import render_results

# relative CPU cost of an item (measured: a figure of one axes grid of time series = 1; each
# figure's is `deltaftc.viz.figures.Figure.cost`), so that the largest are taken first and the
# processes end together
DATA_COST = 0.6  # one controller's CSV and npz


@dataclass(frozen=True)
class Item:
    """One piece of work: a controller's data files (kind "data") or a figure (kind "figure")."""

    kind: str
    name: str  # controller name, or figure stem
    cost: float


def work_items(results: Mapping[str, EpisodeResult], stems: Sequence[str]) -> list[Item]:
    """The items of a run, largest first (ties: data before figures, each in its own order)."""
    items = [Item("data", n, DATA_COST) for n in results]
    if stems:
        from deltaftc.viz.figures import BY_STEM  # matplotlib: only where figures are drawn

        items += [Item("figure", s, BY_STEM[s].cost) for s in stems]
    return sorted(items, key=lambda it: -it.cost)  # stable: equal costs keep their order


def default_workers() -> int:
    """Processes sharing the items, this one included: one per CPU this process may run on, at
    most 3; 1 where processes cannot be forked (`deltaftc.engine.forked.available`)."""
    return max(1, min(3, forked.cpus())) if forked.available() else 1


def preload(figures: bool = True, recording: bool = True) -> None:
    """Import matplotlib with the figure modules and rerun (what `write_run` will need): for a
    caller with a moment to spare (`deltaftc.study.run_all`'s ``meanwhile``, while the episodes
    run in other processes)."""
    if figures:
        import deltaftc.viz.figures  # noqa: F401
        import deltaftc.viz.report  # noqa: F401
    if recording:
        from deltaftc.viz.recording.columns import rerun_sdk

        rerun_sdk()


class WorkerError(RuntimeError):
    """A helper process failed (its traceback in the message)."""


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
    to OUT (data: metrics.json, timeseries/, episodes/ -- not listed).  ``workers``: processes
    sharing the items, this one included (default `default_workers`)."""
    out = Path(out)
    progress = progress or QUIET
    written: list[str] = []
    video_dir = None
    if video:
        with progress.phase("video", "videos/") as _:
            video_dir = render_results(dict(results), sc, out / "videos")
        written.append("videos/")
    stems: list[str] = []
    ctx = None
    if figures:
        # matplotlib and the figure context: made here once, inherited by every helper
        from deltaftc.viz import figures as fig_mod

        stems = fig_mod.figure_stems(dict(results))
        (out / "figures").mkdir(parents=True, exist_ok=True)
        ctx = fig_mod.make_context(dict(results), dict(doc), sc, robot)
        written += ["figures/", "report.md", "report.html"]
    items = work_items(results if data else {}, stems)

    def do(item: Item) -> None:
        if item.kind == "data":
            write_episode_files(out, item.name, results[item.name])
        else:
            fig_mod.draw_figure(ctx, item.name, fig_mod.figure_path(out, item.name, fmt), fmt)

    k = default_workers() if workers is None else max(1, workers)
    k = min(k, len(items)) if items and forked.available() else 1
    phases = _Phases(progress, items, fmt, k)
    pool = None
    try:
        pool = _Pool(items, do, k - 1, phases) if k > 1 else None
        if data:
            write_metrics(out, doc)
        if recording:
            with progress.phase("recording", "recording.rrd"):
                write_recording(results, sc, out / "recording.rrd", video_dir=video_dir)
            written.append("recording.rrd")
        if figures:
            from deltaftc.viz import report

            with progress.phase("report", "report.md, report.html"):
                paths = [fig_mod.figure_path(out, s, fmt) for s in stems]
                report.write_report(dict(doc), sc, out, paths, results=dict(results))
        if pool is None:
            for item in items:
                do(item)
                phases.advance(item)
        else:
            pool.work_here()
            pool.join()
    finally:
        if pool is not None:
            pool.close()
        phases.close()
    return written


class _Phases:
    """The data and figures phases of the progress display, advanced item by item (from any thread):
    a phase's line is written when its last item is done; after `close`, nothing more."""

    def __init__(self, progress: Progress, items: Sequence[Item], fmt: str, processes: int) -> None:
        self._lock = threading.Lock()
        self.closed = False
        self.left: dict[str, int] = {}
        self.open: dict[str, Any] = {}
        self.advance_fn: dict[str, Callable[[int], None]] = {}
        where = f" in {processes} processes" if processes > 1 else ""
        what = {"data": "metrics.json, timeseries/, episodes/", "figure": f"{{n}} {fmt} figures{where}"}
        for kind, phase, unit in (("data", "data", "file"), ("figure", "figures", "figure")):
            n = sum(1 for it in items if it.kind == kind)
            if n:
                cm = progress.phase(phase, what[kind].format(n=n), total=n, unit=unit)
                self.advance_fn[kind] = cm.__enter__()
                self.open[kind], self.left[kind] = cm, n

    def advance(self, item: Item) -> None:
        with self._lock:
            if self.closed:
                return
            self.advance_fn[item.kind](1)
            self.left[item.kind] -= 1
            if self.left[item.kind] == 0:
                cm = self.open.pop(item.kind, None)
                if cm is not None:
                    cm.__exit__(None, None, None)

    def close(self) -> None:
        """End the phases still open (after an error or a Ctrl-C) without their lines."""
        with self._lock:
            self.closed = True
            for cm in self.open.values():
                cm.gen.close()
            self.open.clear()


class _Pool:
    """Forked helpers taking items from a shared counter; `work_here` takes items in this process
    too; `join` waits for the helpers and raises their error; `close` ends them."""

    def __init__(self, items: Sequence[Item], do: Callable[[Item], None], helpers: int, phases: _Phases) -> None:
        self.items, self.do, self.phases = items, do, phases
        fork = mp.get_context("fork")
        self.counter = fork.Value("i", 0)
        self.errors: list[tuple[Any, ...]] = []
        self.done = 0
        self._lock = threading.Lock()
        self.threads: list[threading.Thread] = []
        # every helper forked before any thread of the pool starts
        self.procs, pipes = forked.fork_processes(_helper, [(items, do, self.counter)] * helpers)
        for recv in pipes:
            t = threading.Thread(target=self._listen, args=(recv,), daemon=True)
            t.start()
            self.threads.append(t)

    def _finished(self, i: int) -> None:
        with self._lock:
            self.done += 1
        self.phases.advance(self.items[i])

    def work_here(self) -> None:
        """Take items in this process until none is left (or a helper failed)."""
        while not self.errors:
            i = _take(self.counter, len(self.items))
            if i is None:
                return
            self.do(self.items[i])
            self._finished(i)

    def _listen(self, conn: Any) -> None:
        try:
            while True:
                msg = conn.recv()
                if msg[0] == "done":
                    self._finished(msg[1])
                elif msg[0] == "error":
                    self.errors.append(msg)
                    return
                elif msg[0] == "end":
                    return
        except EOFError:  # the helper ended without a word: `join` reports its exit code
            return
        except Exception as exc:  # noqa: BLE001 - a message cut short (the helper was killed mid-send)
            self.errors.append(("error", type(exc).__name__, str(exc), traceback.format_exc(), None))
        finally:
            conn.close()

    def join(self) -> None:
        for p in self.procs:
            p.join()
        for t in self.threads:
            t.join()
        if self.errors:
            forked.raise_error(self.errors[0], WorkerError, "writing the outputs failed")
        bad = [p.exitcode for p in self.procs if p.exitcode != 0]
        if bad or self.done != len(self.items):
            raise WorkerError(
                f"a helper process ended with exit code {bad[0] if bad else 0} ({self.done} of {len(self.items)} items)"
            )

    def close(self) -> None:
        """End the helpers that still run (after an error or a Ctrl-C here) and their listeners."""
        for p in self.procs:
            if p.is_alive():
                p.terminate()
            p.join()
        for t in self.threads:
            t.join(timeout=1.0)


def _take(counter: Any, n: int) -> int | None:
    """The next item's index from the shared counter, None when every item is taken."""
    with counter.get_lock():
        i = counter.value
        if i >= n:
            return None
        counter.value = i + 1
    return i


def _helper(items: Sequence[Item], do: Callable[[Item], None], counter: Any, conn: Any) -> None:
    """A helper process: take items until none is left, saying so after each; an error is sent, not raised."""
    try:
        while (i := _take(counter, len(items))) is not None:
            do(items[i])
            conn.send(("done", i))
        conn.send(("end",))
    except BaseException as exc:  # noqa: BLE001 - every failure goes back to the run
        with contextlib.suppress(Exception):
            conn.send(forked.error_message(exc))
            conn.close()
        os._exit(1)
    conn.close()
