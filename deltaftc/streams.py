"""The standard streams of a process that forks and ends itself (`deltaftc.engine.forked`,
`deltaftc.viz.views`, the console command `deltaftc.cli.entry`); the standard library only, so
that the command line can use it without importing the engine."""

from __future__ import annotations

import sys


def flush_standard_streams() -> bool:
    """Flush standard output and error where they exist (before a fork, so that a child does not
    write this process's buffered output again, and before exiting); False where one could not be
    written (closed, or a pipe whose reader is gone)."""
    ok = True
    for stream in (sys.stdout, sys.stderr):
        if stream is None:
            continue
        try:
            stream.flush()
        except (OSError, ValueError):
            ok = False
    return ok
