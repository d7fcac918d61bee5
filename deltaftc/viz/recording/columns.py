"""Writing columns into a rerun recording: the simulation-time index and a small writer for
scalar series, constant lines and vertical markers (one ``send_columns`` call per entity)."""

from __future__ import annotations

from typing import Any

import numpy as np

TIMELINE = "sim_time"


def rerun_sdk() -> Any:
    """The rerun SDK (imported on first use: a heavy dependency that only recordings need)."""
    import rerun

    return rerun


def time_column(times: Any) -> Any:
    """The simulation-time index for ``times`` (s), rounded to whole nanoseconds (rerun truncates
    float seconds, which would put k * 1 ms at k ms - 1 ns for some k)."""
    ns = np.round(np.asarray(times, float) * 1e9).astype(np.int64)
    return rerun_sdk().TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))


class ColumnWriter:
    """Columns of one episode's steps into a RecordingStream: series, constant lines, markers."""

    def __init__(self, rec: Any, t: np.ndarray):
        self.rr = rerun_sdk()
        self.rec = rec
        self.t = np.asarray(t, float)
        self.index = self.at(self.t)

    def at(self, times: Any) -> list[Any]:
        return [time_column(times)]

    def series(self, path: str, values: np.ndarray, names: list[str], colors: list, widths: float | list = 1.5) -> None:
        rr = self.rr
        v = np.asarray(values, float)
        if v.ndim == 1:
            v = v[:, None]
        self.rec.send_columns(path, indexes=self.index, columns=rr.Scalars.columns(scalars=v))
        w = widths if isinstance(widths, list) else [widths] * v.shape[1]
        self.rec.log(path, rr.SeriesLines(names=names, colors=colors, widths=w), static=True)

    def constant(self, path: str, values: list[float], t0: float, t1: float, names: list[str], colors: list) -> None:
        """Horizontal lines (thresholds, limits): two rows, at the start and at the end."""
        rr = self.rr
        v = np.tile(np.asarray(values, float), (2, 1))
        self.rec.send_columns(path, indexes=self.at([t0, t1]), columns=rr.Scalars.columns(scalars=v))
        self.rec.log(path, rr.SeriesLines(names=names, colors=colors, widths=[1.0] * len(values)), static=True)

    def marker(self, path: str, t: float, lo: float, hi: float, name: str, color: tuple) -> None:
        """A vertical line at time t from lo to hi (two rows at the same time)."""
        rr = self.rr
        self.rec.send_columns(
            path, indexes=self.at([t, t + 1e-9]), columns=rr.Scalars.columns(scalars=np.array([[lo], [hi]], float))
        )
        self.rec.log(
            path,
            rr.SeriesLines(names=[name], colors=[color], widths=[1.5], aggregation_policy="Off"),
            static=True,
        )


def span(*arrays: np.ndarray, pad: float = 0.05) -> tuple[float, float]:
    vals = np.concatenate([np.ravel(a) for a in arrays])
    vals = vals[np.isfinite(vals)]
    if not len(vals):
        return -1.0, 1.0
    lo, hi = float(vals.min()), float(vals.max())
    d = max(hi - lo, 1e-9) * pad
    return lo - d, hi + d


def channel_names(prefix: str) -> list[str]:
    return [f"{prefix}{i + 1}" for i in range(3)]
