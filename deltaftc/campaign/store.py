"""The campaign's results on disk: one parquet part per finished episode, written atomically
(``DIR/parts/episode-NNNNNN.parquet``, so an interrupted campaign resumes where it was), and the
consolidated ``results.parquet``.  Nested values (dicts, lists of dicts) are stored as JSON text
and decoded when read back.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from deltaftc.campaign.spec import json_default
from deltaftc.errors import ConfigError

_INT_COLS = {"episode", "attempts", "seed", "fault_channel", "false_alarms", "sensor_fault_channel", "fault_count"}
_LIST_COLS = {"faulty_channels", "isolated_channels"}
_STR_COLS = {
    "campaign",
    "controller",
    "status",
    "reason",
    "plant",
    "fault_type",
    "worker",
    "sensor_fault_sensor",
    "sensor_fault_type",
    "fault_class",
}
_BOOL_COLS = {"success"}
NONDETERMINISTIC = ("wall_time_s", "worker", "attempts")  # columns that vary between identical runs


def _cell_kind(v: Any) -> str | None:
    """The storage kind of one value (None for a missing one)."""
    if v is None:
        return None
    if isinstance(v, (bool, np.bool_)):
        return "bool"
    if isinstance(v, (int, np.integer)):
        return "int"
    if isinstance(v, (float, np.floating)):
        return "float"
    if isinstance(v, str):
        return "str"
    if isinstance(v, (list, tuple)) and all(
        isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_)) for x in v
    ):
        return "numlist"
    return "json"


def _column_kind(key: str, values: list[Any]) -> str:
    """The storage kind of one column; nested values (dicts, lists of dicts) are stored as JSON text."""
    if key in _INT_COLS:
        return "int"
    if key in _LIST_COLS:
        return "intlist"
    if key in _STR_COLS:
        return "str"
    if key in _BOOL_COLS:
        return "bool"
    kinds = {_cell_kind(v) for v in values} - {None}
    if not kinds:
        return "float"
    if len(kinds) == 1:
        return kinds.pop()
    if kinds <= {"int", "float"}:
        return "float"
    return "json"


def rows_table(rows: list[dict[str, Any]]) -> pa.Table:
    """A pyarrow table of result rows (columns in first-seen order; JSON columns named in the metadata)."""
    keys: list[str] = []
    for r in rows:
        for k in r:
            if k not in keys:
                keys.append(k)
    types = {
        "int": pa.int64(),
        "float": pa.float64(),
        "str": pa.string(),
        "bool": pa.bool_(),
        "intlist": pa.list_(pa.int64()),
        "numlist": pa.list_(pa.float64()),
        "json": pa.string(),
    }
    conv: dict[str, Callable[[Any], Any]] = {
        "int": int,
        "float": float,
        "str": str,
        "bool": bool,
        "intlist": lambda v: [int(x) for x in v],
        "numlist": lambda v: [float(x) for x in v],
        "json": lambda v: json.dumps(v, default=json_default),
    }
    arrays, fields, json_cols = [], [], []
    for k in keys:
        vals = [r.get(k) for r in rows]
        kind = _column_kind(k, vals)
        if kind == "json":
            json_cols.append(k)
        f = conv[kind]
        arrays.append(pa.array([None if v is None else f(v) for v in vals], type=types[kind]))
        fields.append(pa.field(k, types[kind]))
    meta = {b"deltaftc.json_columns": json.dumps(json_cols).encode()}
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))


class ResultStore:
    """Part files in DIR/parts (one per episode, atomic rename) and the consolidated table."""

    def __init__(self, out: str | Path):
        self.out = Path(out)
        self.parts = self.out / "parts"

    def part_path(self, index: int) -> Path:
        """The part file of episode ``index``."""
        return self.parts / f"episode-{index:06d}.parquet"

    def done(self) -> set[int]:
        """The episodes whose part is complete (a torn part is deleted: its episode runs again)."""
        out = set()
        if not self.parts.is_dir():
            return out
        for p in self.parts.glob("episode-*.parquet"):
            try:
                i = int(p.stem.split("-")[1])
                pq.read_metadata(p)
            except Exception:  # noqa: BLE001 - a torn part: run the episode again
                p.unlink(missing_ok=True)
                continue
            out.add(i)
        return out

    def write_part(self, index: int, rows: list[dict[str, Any]]) -> None:
        """Write episode ``index``'s rows (through a temporary file and a rename)."""
        self.parts.mkdir(parents=True, exist_ok=True)
        final = self.part_path(index)
        if final.exists():  # a late duplicate (e.g. a task that Dask ran twice): the first one stays
            return
        tmp = self.parts / f".{final.name}.tmp-{os.getpid()}"
        pq.write_table(rows_table(rows), tmp)
        os.replace(tmp, final)

    def read_rows(self, episodes: int | None = None) -> list[dict[str, Any]]:
        """Rows of every part (of episodes < `episodes`), JSON columns decoded."""
        files = sorted(self.parts.glob("episode-*.parquet"))
        if episodes is not None:
            files = [f for f in files if int(f.stem.split("-")[1]) < episodes]
        rows: list[dict[str, Any]] = []
        for f in files:
            t = pq.read_table(f)
            rows += _decode_json(t, t.to_pylist())
        return rows

    def clean_tmp(self) -> None:
        """Delete the temporary files of parts that an interrupted run did not finish."""
        if self.parts.is_dir():
            for p in self.parts.glob(".episode-*.tmp-*"):
                p.unlink(missing_ok=True)


def read_results(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a results.parquet (or of a campaign directory) as dicts."""
    path = Path(path)
    if path.is_dir():
        path = path / "results.parquet"
    if not path.exists():
        raise ConfigError(f"{path}: no campaign results here")
    table = pq.read_table(path)
    return _decode_json(table, table.to_pylist())


def _decode_json(table: pa.Table, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    meta = table.schema.metadata or {}
    cols = json.loads(meta.get(b"deltaftc.json_columns", b"[]"))
    for r in rows:
        for k in cols:
            if isinstance(r.get(k), str):
                r[k] = json.loads(r[k])
    return rows


def comparable(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows without the columns that legitimately differ between identical runs (timings, pids)."""
    return [{k: v for k, v in r.items() if k not in NONDETERMINISTIC} for r in rows]
