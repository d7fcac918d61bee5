"""`deltaftc scenarios`: the built-in scenarios and campaign specs, by name, with their descriptions."""

from __future__ import annotations

import argparse

from deltaftc.config import read_toml
from deltaftc.resources import builtin_scenarios


def describe(path) -> tuple[str, str]:
    """(kind, one-line description) of a built-in TOML file."""
    data = read_toml(path, "scenario file")
    if "campaign" in data:
        c = data["campaign"]
        return "campaign", f"{c.get('episodes', '?')} episodes over scenario {c.get('scenario', 'paper.toml')!s}"
    if "scenario" in data:
        return "scenario", " ".join(str(data["scenario"].get("description", "")).split())
    return "trajectory", "a [trajectory] table for `deltaftc plan`"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--paths", action="store_true", help="also print where each file is installed")


def run(args: argparse.Namespace) -> int:
    rows = [(name, *describe(path), path) for name, path in builtin_scenarios().items()]
    width = max(len(r[0]) for r in rows)
    for name, kind, text, path in rows:
        print(f"{name:<{width}}  {kind:<10} {text}" + (f"\n{'':<{width}}  {path}" if args.paths else ""))
    print("\nrun one: deltaftc run NAME   (or a path to your own TOML file; format: scenarios/README.md)")
    return 0
