"""The campaign's results on disk: one parquet part per finished episode, written atomically
(``DIR/parts/episode-NNNNNN.parquet``, so an interrupted campaign resumes where it was), and the
consolidated ``results.parquet``.  A part carries the campaign's spec digest, its episode index and
a checksum of its rows (parquet metadata); a part that does not verify is never merged.  Nested values (dicts, lists of dicts) are stored as JSON text
and decoded when read back.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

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


PART_DIGEST, PART_EPISODE, PART_CHECKSUM = b"deltaftc.digest", b"deltaftc.episode", b"deltaftc.checksum"


class PartError(Exception):
    """A part file that may not be merged: unreadable, corrupt, or of another episode or campaign."""


def _describe(exc: Exception, limit: int = 160) -> str:
    """An exception as one printable line of at most ``limit`` characters (pyarrow's span lines)."""
    text = " ".join("".join(c if c.isprintable() else " " for c in f"{type(exc).__name__}: {exc}").split())
    return text if len(text) <= limit else text[: limit - 1] + "…"


def rows_checksum(table: pa.Table) -> str:
    """SHA-256 of a table's content (its rows as JSON, in column order; floats exactly)."""
    text = json.dumps(table.to_pylist(), default=json_default)
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class PartScan:
    """The verified parts of a campaign directory: the rows of each good one, and the bad ones."""

    rows: dict[int, list[dict[str, Any]]]  # episode -> its rows (JSON columns decoded)
    bad: dict[Path, str]  # part file -> why it may not be merged


class ResultStore:
    """Part files in DIR/parts (one per episode, atomic rename) of the campaign whose spec digest is
    ``digest``.  Each part carries, in its parquet metadata, that digest, its episode index and the
    checksum of its rows (`rows_checksum`); `scan` merges only the parts whose three agree."""

    def __init__(self, out: str | Path, digest: str):
        self.out = Path(out)
        self.parts = self.out / "parts"
        self.rejected = self.out / "rejected"
        self.digest = digest

    def part_path(self, index: int) -> Path:
        """The part file of episode ``index``."""
        return self.parts / f"episode-{index:06d}.parquet"

    def part_files(self) -> list[Path]:
        """Every part file in DIR/parts, sorted by name."""
        return sorted(self.parts.glob("episode-*.parquet")) if self.parts.is_dir() else []

    def read_part(self, path: Path) -> tuple[int, list[dict[str, Any]]]:
        """The episode index and rows of a part file; raises `PartError` (why) for a part that is
        unreadable, has lost its checksum or does not match it, or belongs to another episode
        (index and file name disagree) or another campaign (digest)."""
        try:
            index = int(path.stem.removeprefix("episode-"))
        except ValueError:
            raise PartError("not a part file name (expected episode-NNNNNN.parquet)") from None
        try:
            table = pq.read_table(path)
        except Exception as exc:  # noqa: BLE001 - whatever pyarrow says, the part is unreadable
            raise PartError(f"unreadable ({_describe(exc)})") from None
        meta = table.schema.metadata or {}
        if PART_DIGEST not in meta or PART_EPISODE not in meta or PART_CHECKSUM not in meta:
            raise PartError(
                "carries no campaign digest, episode index and checksum (written by an older deltaftc, or not by a campaign)"
            )
        digest, episode = meta[PART_DIGEST].decode(errors="replace"), meta[PART_EPISODE].decode(errors="replace")
        if digest != self.digest:
            raise PartError(f"belongs to another campaign (spec digest {digest}, this campaign's is {self.digest})")
        if episode != str(index):
            raise PartError(f"holds episode {episode}, not episode {index} as its name says")
        try:
            if rows_checksum(table) != meta[PART_CHECKSUM].decode(errors="replace"):
                raise PartError("corrupt (its rows do not match their checksum)")
            rows = _decode_json(table, table.to_pylist())
        except PartError:
            raise
        except Exception as exc:  # noqa: BLE001 - undecodable values: corrupt
            raise PartError(f"corrupt ({_describe(exc)})") from None
        return index, rows

    def scan(self, episodes: int) -> PartScan:
        """Verify every part (`read_part`): the rows of the good ones of episodes < ``episodes``, and
        the bad ones; reads only."""
        rows: dict[int, list[dict[str, Any]]] = {}
        bad: dict[Path, str] = {}
        for f in self.part_files():
            try:
                i, r = self.read_part(f)
            except PartError as exc:
                bad[f] = str(exc)
                continue
            if i < episodes:
                rows[i] = r
        return PartScan(rows, bad)

    def reject(self, bad: dict[Path, str], log: TextIO, rerun: bool = True) -> None:
        """Move each bad part to DIR/rejected (never merged; ``rerun``: its episode runs again), one
        line on ``log`` each naming the file and why."""
        self.rejected.mkdir(parents=True, exist_ok=True)
        for f, why in sorted(bad.items()):
            dest = self.rejected / f.name
            k = 0
            while dest.exists():
                k += 1
                dest = self.rejected / f"{f.name}.{k}"
            os.replace(f, dest)
            then = "its episode runs again" if rerun else "not merged"
            print(f"campaign: rejected part {f}: {why}; moved to {dest}, {then}", file=log)

    def write_part(self, index: int, rows: list[dict[str, Any]]) -> None:
        """Write episode ``index``'s rows (through a temporary file and a rename), stamped with the
        campaign's digest, the index and the rows' checksum."""
        self.parts.mkdir(parents=True, exist_ok=True)
        final = self.part_path(index)
        if final.exists():  # a late duplicate (e.g. a task that Dask ran twice): the first one stays
            return
        table = rows_table(rows)
        stamp = {PART_DIGEST: self.digest.encode(), PART_EPISODE: str(index).encode()}
        stamp[PART_CHECKSUM] = rows_checksum(table).encode()
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), **stamp})
        tmp = self.parts / f".{final.name}.tmp-{os.getpid()}"
        pq.write_table(table, tmp)
        os.replace(tmp, final)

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
