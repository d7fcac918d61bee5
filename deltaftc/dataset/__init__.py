"""Labelled datasets for learning-based diagnosis (docs/dataset.md).

    deltaftc dataset SPEC --out DIR [--workers N]      # `deltaftc.dataset.export.export_dataset`
    ds = deltaftc.dataset.load(DIR)                    # `deltaftc.dataset.reader.load`
    ds.frame("train"), ds.runs, ds.card["baseline"]

Modules: `frame` (one run's labelled rows), `card` (the split by plant draw, the data card and its
baseline row), `export` (the campaign's episodes on its workers, written as Parquet), `reader`.
"""

from __future__ import annotations

from typing import Any


def load(path: Any) -> Any:
    """The dataset in `path` (`deltaftc.dataset.reader.Dataset`: card, runs, data)."""
    from deltaftc.dataset.reader import load as _load

    return _load(path)
