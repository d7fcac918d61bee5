"""Timers and the machine description of a bench run.

Per-period costs are CPU time of this process (`time.process_time`, which does not count the
time other jobs hold the cores); wall time is measured beside it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import importlib
import os
import platform
import statistics
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import mujoco
import numpy as np


@dataclasses.dataclass
class Timer:
    """CPU and wall seconds of a timed block."""

    cpu: float = 0.0
    wall: float = 0.0


@contextlib.contextmanager
def timed() -> Iterator[Timer]:
    """Time the block: ``with timed() as t: ...`` then ``t.cpu``, ``t.wall``."""
    t = Timer()
    c0, w0 = time.process_time(), time.perf_counter()
    try:
        yield t
    finally:
        t.cpu, t.wall = time.process_time() - c0, time.perf_counter() - w0


def loadavg() -> list[float] | None:
    """The 1, 5 and 15 minute load averages (None where the OS has none)."""
    return [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None


def machine_info() -> dict[str, Any]:
    """Platform, CPU, Python and library versions, date."""
    cpu = platform.processor() or ""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "cpus_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "mujoco": mujoco.__version__,
        "numba": _version("numba"),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    return info


def _version(mod: str) -> str | None:
    try:
        return importlib.import_module(mod).__version__
    except Exception:  # noqa: BLE001
        return None


def median(xs: list[float]) -> float:
    """The median as a float."""
    return float(statistics.median(xs))
