"""Reading a dataset back: `load` returns its data card, its runs and its rows as pyarrow / pandas objects."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow.dataset as pads

from deltaftc.campaign.store import read_results
from deltaftc.errors import ConfigError


@dataclass
class Dataset:
    """A dataset written by `deltaftc dataset` (docs/dataset.md).

    ``card``: the data card (dict); ``runs``: one row per run (pandas DataFrame; JSON columns
    decoded); ``data``: the rows as a `pyarrow.dataset.Dataset` partitioned by split and run (filter
    before reading: ``ds.data.to_table(filter=pyarrow.dataset.field("split") == "test")``).
    """

    path: Path
    card: dict[str, Any]
    runs: Any
    data: pads.Dataset

    def table(self, split: str | None = None, columns: list[str] | None = None) -> Any:
        """The rows (of one split) as a pyarrow Table."""
        flt = None if split is None else pads.field("split") == split
        return self.data.to_table(columns=columns, filter=flt)

    def frame(self, split: str | None = None, columns: list[str] | None = None) -> Any:
        """The rows (of one split) as a pandas DataFrame, sorted by run and time."""
        df = self.table(split, columns).to_pandas()
        keys = [k for k in ("run", "t") if k in df.columns]
        return df.sort_values(keys, kind="stable").reset_index(drop=True) if keys else df

    @property
    def train(self) -> Any:
        return self.frame("train")

    @property
    def test(self) -> Any:
        return self.frame("test")


def load(path: str | Path) -> Dataset:
    """The dataset in `path` (a folder written by `deltaftc dataset`); ConfigError when it is not one."""
    import pandas as pd

    p = Path(path)
    card_path = p / "datacard.json"
    if not card_path.exists():
        raise ConfigError(f"{p}: not a deltaftc dataset (no datacard.json)")
    card = json.loads(card_path.read_text())
    runs = pd.DataFrame(read_results(p / "runs.parquet"))
    data = pads.dataset(p / "data", format="parquet", partitioning="hive") if (p / "data").exists() else None
    if data is None:
        raise ConfigError(f"{p}: the dataset has no data folder (every run failed?)")
    return Dataset(p, card, runs, data)
