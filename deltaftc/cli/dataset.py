"""`deltaftc dataset`: a campaign spec's episodes as a labelled Parquet dataset (`deltaftc.dataset`).

    deltaftc dataset SPEC --out DIR [--workers N] [--episodes N] [--controllers a,b]
                          [--test-fraction F] [--overwrite] [--quiet]

Layout, columns, labels, split and baseline: docs/dataset.md.
"""

from __future__ import annotations

import argparse
import os

from deltaftc.dataset.export import export_dataset


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", help="campaign spec: a built-in name (deltaftc scenarios) or a TOML file")
    p.add_argument("--out", required=True, help="output folder (new or empty; --overwrite replaces a dataset)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: CPU count)")
    p.add_argument("--episodes", type=int, default=None, help="the spec's first N episodes (default: all)")
    p.add_argument("--controllers", default=None, help="comma-separated controllers (default: the spec's first)")
    p.add_argument("--test-fraction", type=float, default=0.2, help="share of plant draws in the test split (0.2)")
    p.add_argument("--overwrite", action="store_true", help="replace the dataset already in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    workers = args.workers if args.workers is not None else max(1, os.cpu_count() or 1)
    ctl = [c.strip() for c in args.controllers.split(",") if c.strip()] if args.controllers else None
    o = export_dataset(args.spec, args.out, workers=workers, controllers=ctl, episodes=args.episodes,
                       test_fraction=args.test_fraction, overwrite=args.overwrite, quiet=args.quiet)  # fmt: skip
    sp = o.card["splits"]
    print(f"wrote {o.out}: {o.runs} runs ({sp['train']['runs']} train, {sp['test']['runs']} test; "
          f"{o.failed} not ok), {sp['train']['periods'] + sp['test']['periods']} rows, in {o.wall_s:.1f} s")  # fmt: skip
    for c, b in o.card["baseline"].items():
        s = b["scorecard"]
        det = s["detected"]["rate"]
        fa = s["false_alarm_episodes"]["rate"]
        print(f"baseline (built-in detector, test split, {c}): detected {det if det is None else f'{100 * det:.1f} %'}"
              f" of {s['detectable_faults']} detectable faults, false-alarm runs "
              f"{fa if fa is None else f'{100 * fa:.1f} %'}")  # fmt: skip
    print(f"data card: {o.out}/datacard.md; load with deltaftc.dataset.load({str(o.out)!r})")
    return 1 if o.failed else 0
