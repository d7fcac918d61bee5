"""`deltaftc compare`: effort-performance fronts of the controllers (`deltaftc.compare.fronts`).

    deltaftc compare [SCENARIO|CAMPAIGN] [--controllers a,b] [--scales 0.5,1,2 | lo:hi:n]
                     [--episodes N] [--workers N] [--out DIR] [--quiet]

SCENARIO: one episode per controller and scale; CAMPAIGN (a spec): its first N episodes (default
60), the same draws for every controller and scale.  Writes compare.json, compare.md and
fronts.png into DIR (default out/compare-NAME) and prints the verdicts.  Bad input (an unknown
controller, a scale <= 0, a range that crosses 0, --episodes on a scenario): one line, exit 2,
before anything runs; a point whose episodes diverge is reported with its statuses.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from deltaftc import __version__
from deltaftc.compare.fronts import MAX_EPISODES, parse_scales, run_fronts
from deltaftc.compare.report import fronts_markdown, fronts_png
from deltaftc.errors import ConfigError
from deltaftc.viz.outdir import check_out, command_about, staged_output

DEFAULT_CAMPAIGN_EPISODES = 60


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("source", nargs="?", default="paper", help="scenario or campaign spec (default: paper)")
    p.add_argument("--controllers", default=None, help="comma-separated controllers (default: the source's)")
    p.add_argument("--scales", default=None, help="gain scales: 0.5,1,2 or lo:hi:n (default 0.5,0.71,1,1.41,2)")
    p.add_argument("--episodes", type=_int, default=None,
                   help=f"campaign episodes (default {DEFAULT_CAMPAIGN_EPISODES}; a campaign spec only)")  # fmt: skip
    p.add_argument("--workers", type=_int, default=None, help="worker processes (default: min(2, cores))")
    p.add_argument("--out", type=Path, default=None, help="output folder (default out/compare-NAME)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def _int(s: str) -> int:
    try:
        n = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {s!r}") from None
    if not 1 <= n <= MAX_EPISODES:
        raise argparse.ArgumentTypeError(f"must be between 1 and {MAX_EPISODES}, got {n}")
    return n


def run(args: argparse.Namespace) -> int:
    scales = parse_scales(args.scales)
    names = None
    if args.controllers is not None:
        names = [n.strip() for n in args.controllers.split(",")]
        if not args.controllers.strip() or any(not n for n in names):
            raise ConfigError(f"--controllers: expected a comma-separated list of names, got {args.controllers!r}")
    workers = args.workers or min(2, os.cpu_count() or 1)
    out = args.out or Path("out") / f"compare-{Path(str(args.source)).stem}"
    check_out(out)
    from deltaftc.config import read_toml
    from deltaftc.resources import scenario_path

    is_campaign = "campaign" in read_toml(scenario_path(args.source), "scenario or campaign spec")
    episodes = args.episodes if args.episodes is not None or not is_campaign else DEFAULT_CAMPAIGN_EPISODES
    log = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    wall = time.perf_counter()
    doc = run_fronts(args.source, names, scales, episodes, workers, log)
    doc["wall_s"] = time.perf_counter() - wall
    lines = fronts_markdown(doc)
    with staged_output(out, "compare", command_about(args, __version__)) as stage:
        (stage.path / "compare.json").write_text(json.dumps(doc, indent=2) + "\n")
        (stage.path / "compare.md").write_text("\n".join(lines) + "\n")
        fronts_png(doc, stage.path / "fronts.png")
    if doc.get("note"):
        print(doc["note"])
    for v in doc["verdicts"]:
        extra = "" if v["verdict"] != "crossing" else " at TV " + ", ".join(f"{x:.0f} N" for x in v["crossing_tv"])
        print(f"{v['proposed']} vs {v['rival']} ({v['role']}): {v['verdict']}{extra}")
    print(f"wrote {out}/: compare.json, compare.md, fronts.png ({doc['wall_s']:.0f} s)")
    return 0
