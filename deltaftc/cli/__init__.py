"""The `deltaftc` command line.  Each sub-command lives in its own module, which provides
``add_arguments(parser)`` and ``run(args) -> int``; this file only dispatches.

User errors (`DeltaFTCError`) print one clear line and exit 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from deltaftc import __version__
from deltaftc.errors import DeltaFTCError

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "validate": (
        "deltaftc.cli.validate",
        "headless plant-mismatch validation of the MuJoCo plant vs the analytical model",
    ),
    "run": ("deltaftc.cli.run", "run a fault episode (default: the paper's scenario) for each controller"),
    "plan": ("deltaftc.cli.plan", "plan an obstacle-avoiding path (paper §7) and check its feasibility"),
    "render": ("deltaftc.cli.render", "render offscreen MP4 videos of fault episodes"),
    "view": ("deltaftc.cli.view", "open a rerun recording (.rrd) in the viewer"),
    "campaign": ("deltaftc.cli.campaign", "Monte Carlo fault campaigns"),
    "scenarios": ("deltaftc.cli.scenarios", "list the built-in scenarios and campaign specs"),
    "bench": ("deltaftc.cli.bench", "benchmark the closed loop against the bare MuJoCo step"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="deltaftc",
        description="deltaftc: MuJoCo testbed for active fault-tolerant control of a 3[P2(US)] delta robot.",
        epilog="`deltaftc COMMAND --help` for a command's options; README.md for the whole story.",
    )
    parser.add_argument("--version", action="version", version=f"deltaftc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (modname, help_) in COMMANDS.items():
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name != modname:
                raise
            continue  # command not built yet
        p = sub.add_parser(name, help=help_, description=help_)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except DeltaFTCError as exc:
        print(f"deltaftc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"deltaftc {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
