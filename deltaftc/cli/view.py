"""`deltaftc view FILE`: open a rerun recording in the viewer (or say how, without a display)."""

from __future__ import annotations

import argparse
from pathlib import Path

from deltaftc.viz.recording.viewer import open_recording


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="a recording written by `deltaftc run` (DIR/recording.rrd)")
    p.add_argument("--no-spawn", action="store_true", help="only print how to open the file, even with a display")


def run(args: argparse.Namespace) -> int:
    return open_recording(Path(args.file), spawn=not args.no_spawn)
