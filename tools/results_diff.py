"""Before/after check of a change: the shipped scenarios' results, run by two checkouts, compared.

    python tools/results_diff.py run OUT                 # every built-in episode scenario -> OUT/<name>/
    python tools/results_diff.py diff OLD NEW            # exit 1 and name every difference

`run` calls ``python -m deltaftc run NAME`` (results only: no figures, recording or progress)
with the interpreter that runs it, so a checkout's own venv runs that checkout
(``/tmp/old/.venv/bin/python tools/results_diff.py run /tmp/before``).  `diff` compares what a
run's results are, not where or how fast it ran: metrics.json without its ``source`` path, every
CSV byte for byte, every array of the episodes' .npz files value for value (NaN equal to NaN) and
their metadata without ``wall_time`` -- read as stored, not through `EpisodeResult.load`, so an
older layout still compares.  The other files of a full run (manifest, figures, report,
recording) are views of these and are not compared.  A dependency upgrade is checked the same way: one checkout, two venvs.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from deltaftc.cli.scenarios import describe
from deltaftc.resources import builtin_scenarios

IGNORED = {"source", "wall_time"}  # where the scenario file was, how long the episode took
RUN_FLAGS = ("--no-figures", "--no-recording", "--quiet")  # the results only


def episode_scenarios() -> list[str]:
    """The built-in scenarios that `deltaftc run` runs (not the campaign specs or trajectories)."""
    return [name for name, path in builtin_scenarios().items() if describe(path)[0] == "scenario"]


def run(out: Path) -> int:
    """Run every built-in episode scenario into OUT/<name>; the first failure's exit code, else 0."""
    rc = 0
    for name in episode_scenarios():
        cmd = [sys.executable, "-m", "deltaftc", "run", name, "--out", str(out / name), *RUN_FLAGS]
        done = subprocess.run(cmd, stdout=subprocess.DEVNULL, check=False)
        print(f"{name}: exit {done.returncode}")
        rc = rc or done.returncode
    return rc


def _strip(doc: Any) -> Any:
    if isinstance(doc, dict):
        return {k: _strip(v) for k, v in doc.items() if k not in IGNORED}
    if isinstance(doc, list):
        return [_strip(v) for v in doc]
    return doc


def _json_diffs(a: Any, b: Any, where: str) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{where}/{k}: only in {'old' if k in a else 'new'}" for k in sorted(set(a) ^ set(b))]
        for k in sorted(set(a) & set(b)):
            out += _json_diffs(a[k], b[k], f"{where}/{k}")
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in _json_diffs(x, y, f"{where}[{i}]")]
    return [] if a == b else [f"{where}: {a!r} -> {b!r}"]


def _npz_diffs(a: Path, b: Path, where: str) -> list[str]:
    with np.load(a, allow_pickle=False) as x, np.load(b, allow_pickle=False) as y:
        out = [f"{where}:{k}: only in {'old' if k in x.files else 'new'}" for k in sorted(set(x.files) ^ set(y.files))]
        for k in sorted(set(x.files) & set(y.files)):
            u, v = x[k], y[k]
            if k == "meta":
                out += _json_diffs(_strip(json.loads(str(u))), _strip(json.loads(str(v))), f"{where}:meta")
            elif u.shape != v.shape or not np.array_equal(u, v, equal_nan=u.dtype.kind in "fc"):
                out.append(f"{where}:{k}: arrays differ")
        return out


def _is_result(rel: Path) -> bool:
    """metrics.json, the CSVs and the episodes' .npz: what a run found.  The manifest, figures,
    report and recording are views of them that also hold paths and recording times."""
    return rel.name == "metrics.json" or rel.suffix in (".csv", ".npz")


def diff(old: Path, new: Path) -> list[str]:
    """Every difference between two run roots' results (empty: the same results)."""
    out = []
    for scenario in sorted(
        {p.name for p in old.iterdir() if p.is_dir()} | {p.name for p in new.iterdir() if p.is_dir()}
    ):
        a, b = old / scenario, new / scenario
        files = {p.relative_to(a) for p in a.rglob("*") if p.is_file()} | {
            p.relative_to(b) for p in b.rglob("*") if p.is_file()
        }
        for rel in sorted(r for r in files if _is_result(r)):
            where = f"{scenario}/{rel}"
            if not (a / rel).exists() or not (b / rel).exists():
                out.append(f"{where}: only in {'new' if not (a / rel).exists() else 'old'}")
            elif rel.suffix == ".npz":
                out += _npz_diffs(a / rel, b / rel, where)
            elif rel.name == "metrics.json":
                old_doc, new_doc = (json.loads((d / rel).read_text()) for d in (a, b))
                out += _json_diffs(_strip(old_doc), _strip(new_doc), where)
            elif (a / rel).read_bytes() != (b / rel).read_bytes():
                out.append(f"{where}: bytes differ")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("run", help="run the built-in episode scenarios").add_argument("out", type=Path)
    d = sub.add_parser("diff", help="compare two run roots")
    d.add_argument("old", type=Path)
    d.add_argument("new", type=Path)
    args = ap.parse_args(argv)
    if args.command == "run":
        return run(args.out)
    for root in (args.old, args.new):
        if not root.is_dir():
            ap.error(f"{root}: not a folder of runs (tools/results_diff.py run OUT writes one)")
    found = diff(args.old, args.new)
    for line in found:
        print(line)
    print(f"{len(found)} difference(s)" if found else "the same results")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
