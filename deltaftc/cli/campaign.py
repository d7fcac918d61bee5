"""`deltaftc campaign`: Monte Carlo fault campaigns over a scenario (`deltaftc.campaign`).

    deltaftc campaign SPEC [--out DIR] [--workers N] [--scheduler tcp://HOST:PORT | local] [--resume]
                           [--episodes N] [--batch N] [--episode-timeout S] [--overwrite] [--no-figures]
                           [--quiet]

The spec format and the outputs are documented in `scenarios/README.md`, "Campaign specs".
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path

from deltaftc.campaign import load_campaign, run_campaign
from deltaftc.campaign.store import ResultStore
from deltaftc.campaign.summary import summary_table
from deltaftc.errors import ConfigError


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `deltaftc campaign`."""
    p.add_argument(
        "spec", help="campaign spec: a built-in name (deltaftc scenarios) or a TOML file (format: scenarios/README.md)"
    )
    p.add_argument("--out", default=None, help="output directory (default: out/campaign-<name>)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: CPU count)")
    p.add_argument(
        "--scheduler",
        default=None,
        help="run on Dask distributed: a scheduler address tcp://HOST:PORT, or 'local' for a LocalCluster of --workers",
    )
    p.add_argument(
        "--resume", action="store_true", help="finish an interrupted campaign in --out: run only missing episodes"
    )
    p.add_argument("--overwrite", action="store_true", help="discard the results already in --out and start again")
    p.add_argument(
        "--episodes", type=int, default=None, help="override the spec's episode count (the first N episodes)"
    )
    p.add_argument(
        "--batch",
        type=int,
        default=1,
        metavar="N",
        help="run up to N episodes at a time per worker on threads (batch mode, deltaftc.engine.batch; same results; default 1)",
    )
    p.add_argument(
        "--episode-timeout",
        type=float,
        default=None,
        metavar="S",
        help="wall-clock seconds an episode may run before its worker is killed and the episode retried "
        "(default: the spec's [campaign] episode_timeout, else max(60, 50 x duration x controllers))",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--envelope",
        default=None,
        metavar="FILE",
        help="an envelope.json of `deltaftc envelope` to include in the summary (the controllers' envelope)",
    )


def run(args: argparse.Namespace) -> int:
    """Run the campaign of ``args.spec``; print the summary table and where the results are."""
    spec = load_campaign(args.spec)
    if args.episodes is not None:
        spec = spec.with_episodes(args.episodes)
    if args.episode_timeout is not None:
        spec = spec.with_episode_timeout(args.episode_timeout)
    workers = args.workers if args.workers is not None else max(1, os.cpu_count() or 1)
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if args.batch < 1:
        raise ConfigError(f"--batch must be >= 1, got {args.batch}")
    out = Path(args.out) if args.out else Path("out") / f"campaign-{spec.name}"
    engine = f"Dask ({args.scheduler})" if args.scheduler else f"{workers} local worker process(es)"
    print(
        f"campaign {spec.name!r} ({spec.source}): {spec.episodes} episodes x "
        f"{len(spec.controllers)} controllers, {engine}"
    )

    def _term(signum, frame):  # a job scheduler's SIGTERM: stop as cleanly as on Ctrl-C
        raise KeyboardInterrupt

    main_thread = threading.current_thread() is threading.main_thread()
    prev = signal.signal(signal.SIGTERM, _term) if main_thread else None
    try:
        o = run_campaign(
            spec,
            out,
            workers=workers,
            scheduler=args.scheduler,
            resume=args.resume,
            overwrite=args.overwrite,
            quiet=args.quiet,
            figures=not args.no_figures,
            batch=args.batch,
            envelope=args.envelope,
        )
    except KeyboardInterrupt:
        n = len(ResultStore(out, spec.digest).part_files())
        print(
            f"interrupted: {n} of {spec.episodes} episodes are in {out}/parts; finish with: "
            f"deltaftc campaign {args.spec} --out {out} --resume",
            file=sys.stderr,
        )
        raise
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, prev)
    if o.skipped:
        print(f"resumed: {o.skipped} episodes were already done, ran {o.ran}")
    if o.summary is not None:
        print(summary_table(o.summary))
    figs = ", ".join(str(p) for p in o.figures)
    print(
        f"wrote {out}/results.parquet, summary.json, summary.md"
        + (f", {figs}" if figs else "")
        + f" in {o.wall_s:.1f} s"
    )
    return 0
