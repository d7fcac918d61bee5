"""One progress display for a whole run: its phases one after the other (compile, episodes,
data, figures, report, recording, video), on stderr.

    progress = Progress(quiet=False)
    with progress.phase("episodes", total=24000, unit="step") as advance:
        ...; advance(250)
    progress.done("figures", "11 figures")        # a phase that ran elsewhere (another process)

On a terminal a phase with a total is a bar (tqdm) with an ETA from its first update, and every
phase ends with one line "deltaftc: <phase>: <what> (<seconds> s)"; when stderr is not a
terminal only those lines are written (one per phase); `quiet` writes nothing.  Thread-safe: a
phase's ``advance`` and `done` may be called from another thread.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any, TextIO


class Progress:
    """The progress of one run, on `stream` (default stderr)."""

    def __init__(self, quiet: bool = False, stream: TextIO | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty and isatty())
        self.lines: list[str] = []  # every phase line written (or that would have been, when quiet)
        self.times: dict[str, float] = {}  # phase -> seconds
        self._lock = threading.Lock()

    def line(self, text: str) -> None:
        """One line on the stream (not when quiet)."""
        with self._lock:
            self.lines.append(text)
            if self.quiet:
                return
            if self.tty:  # above the bars that are open, which are redrawn below it
                from tqdm import tqdm

                tqdm.write(text, file=self.stream)
                self.stream.flush()
            else:
                print(text, file=self.stream, flush=True)

    def done(self, phase: str, what: str, seconds: float | None = None) -> None:
        """The line that ends a phase: what it did and how long it took."""
        if seconds is not None:
            self.times[phase] = seconds
        tail = f" ({seconds:.2f} s)" if seconds is not None else ""
        self.line(f"deltaftc: {phase}: {what}{tail}")

    @contextlib.contextmanager
    def phase(
        self, phase: str, what: str = "", total: int | None = None, unit: str = "it"
    ) -> Iterator[Callable[[int], None]]:
        """A phase: yields ``advance(n)``; a bar on a terminal where `total` is given; the phase's
        line when the block ends (`what` may be changed through ``advance.what``)."""
        t0 = time.perf_counter()
        bar: Any = None
        if total is not None and self.tty and not self.quiet:
            from tqdm import tqdm

            tqdm.monitor_interval = 0  # no monitor thread: a run forks processes while its bars are open
            # smoothing=0: the ETA is the average rate so far, meaningful from the first update
            bar = tqdm(
                total=total, unit=unit, desc=phase, file=self.stream, smoothing=0.0, mininterval=0.1, leave=False
            )
        state = {"what": what, "n": 0}

        def advance(n: int = 1, desc: str | None = None) -> None:
            with self._lock:
                state["n"] += n
                if bar is not None:
                    if desc is not None:
                        bar.set_description(desc, refresh=False)
                    bar.update(n)

        advance.state = state
        try:
            yield advance
        finally:
            if bar is not None:
                bar.close()
        self.done(phase, state["what"], time.perf_counter() - t0)


QUIET = Progress(quiet=True)  # a display that shows nothing (for library calls)
