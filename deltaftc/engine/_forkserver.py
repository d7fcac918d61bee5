"""Imported by the campaign's forkserver (`campaign._mp_context`) before it forks workers: loads
the compiled episode loop once, so that every worker starts with it instead of loading it."""

from __future__ import annotations

import contextlib

from deltaftc.errors import DeltaFTCError

with contextlib.suppress(DeltaFTCError, ImportError, OSError):  # only start-up time is at stake
    from deltaftc.engine.episode import warm
    from deltaftc.engine.kernel import available

    if available() is None:
        warm()
