"""`deltaftc envelope`: the fault-tolerance envelope of each controller (`deltaftc.campaign.envelope`).

    deltaftc envelope [SCENARIO] [--fault bias|loe|expression[,...]] [--channel N] [--controllers a,b]
                      [--onsets 1.0,1.5,2.0] [--nu NU] [--spec CAMPAIGN.toml] [--scan N] [--steps N]
                      [--no-growth] [--workers N] [--batch N] [--seed N] [--duration S] [--out DIR] [--quiet]

Everything is validated before anything runs (bad input: exit 2, one line naming the option), and
--out before the first episode.  The search prints its plan (cells, the most episodes it runs,
rounds), one line per round with an estimate of the time left, and the wall time; it writes
envelope.json (the numbers), envelope.md (`envelope_markdown`: the tables) and envelope.png (the
figure, `deltaftc.campaign.envelope_plot`) through a staging folder (`deltaftc.viz.outdir`): all
three with a manifest.json, or on failure DIR as it was.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from deltaftc import __version__
from deltaftc.campaign.envelope import (
    DEFAULT_SCAN,
    DEFAULT_STEPS,
    default_out,
    plan_envelope,
    run_envelope,
)
from deltaftc.campaign.envelope_report import criterion_text, envelope_markdown
from deltaftc.campaign.spec import json_default
from deltaftc.errors import ConfigError
from deltaftc.viz.outdir import check_out, command_about, staged_output


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default=None, help="scenario name or TOML (default: the paper's)")
    p.add_argument(
        "--fault",
        default=None,
        help="fault families, comma-separated: bias, loe (loss of effectiveness), expression (the scenario's "
        "expression fault scaled); default: all three",
    )
    p.add_argument(
        "--channel",
        type=int,
        default=None,
        help="only this actuator channel (1..3); for expression: that component alone (default: bias and loe "
        "on every channel, expression on all channels together)",
    )
    p.add_argument("--controllers", default=None, help="comma-separated controller names (default: the scenario's)")
    p.add_argument("--onsets", default=None, help="fault onsets T_f in s, comma-separated (default: 1.0,1.5,2.0)")
    p.add_argument(
        "--nu", default=None, help='growth rate of the faults in 1/s or "inf" (default: the scenario fault\'s)'
    )
    p.add_argument(
        "--spec",
        default=None,
        help="take the success criterion from this campaign spec's [success] (default: the paper's)",
    )
    p.add_argument(
        "--scan", type=int, default=DEFAULT_SCAN, help=f"scanned magnitudes per cell (default {DEFAULT_SCAN})"
    )
    p.add_argument(
        "--steps", type=int, default=DEFAULT_STEPS, help=f"bisection steps per cell (default {DEFAULT_STEPS})"
    )
    p.add_argument(
        "--no-growth", action="store_true", help="skip the growth-rate search of an incipient scenario fault"
    )
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: CPU count)")
    p.add_argument("--batch", type=int, default=1, metavar="N", help="episodes per task, on threads (default 1)")
    p.add_argument("--seed", type=int, default=None, help="noise seed of every episode (default: the scenario's)")
    p.add_argument("--duration", type=float, default=None, help="episode duration in s (default: the scenario's)")
    p.add_argument("--out", default=None, help="output directory (default: out/envelope-<scenario>)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    plan = plan_envelope(
        args.scenario,
        controllers=args.controllers,
        faults=args.fault,
        channel=args.channel,
        onsets=args.onsets,
        nu=args.nu,
        spec=args.spec,
        seed=args.seed,
        duration=args.duration,
        scan=args.scan,
        steps=args.steps,
        growth=not args.no_growth,
    )
    workers = args.workers if args.workers is not None else max(1, os.cpu_count() or 1)
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if args.batch < 1:
        raise ConfigError(f"--batch must be >= 1, got {args.batch}")
    out = Path(args.out) if args.out else default_out(plan)
    check_out(out)
    crit = criterion_text(plan.success)
    print(
        f"envelope of {plan.scenario.name!r} ({plan.scenario.source}): {len(plan.controllers)} controllers x "
        f"{', '.join(plan.families)} x onsets {', '.join(f'{t:g}' for t in plan.onsets)} s = {len(plan.cells)} cells; "
        f"at most {plan.max_episodes} episodes of {plan.duration:g} s in {plan.rounds} rounds on {workers} worker(s); "
        f"success: {crit}"
    )
    log = None if args.quiet else (lambda s: print(s, flush=True))
    with staged_output(out, "envelope", command_about(args, __version__)) as stage:
        doc = run_envelope(plan, workers=workers, batch=args.batch, log=log)
        (stage.path / "envelope.json").write_text(json.dumps(doc, indent=1, default=json_default) + "\n")
        md = envelope_markdown(doc)
        (stage.path / "envelope.md").write_text(md + "\n![envelope](envelope.png)\n")
        from deltaftc.campaign.envelope_plot import plot_envelope

        plot_envelope(doc, stage.path / "envelope.png")
    print(md)
    e = doc["episodes"]
    print(
        f"wrote {out}/envelope.json, envelope.md, envelope.png: {e['run']} episodes in {doc['wall_time_s']:.1f} s "
        f"(total {time.perf_counter() - t0:.1f} s)",
        file=sys.stdout,
    )
    return 0
