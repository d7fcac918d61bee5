"""`deltaftc bench`: what a control period of the closed loop costs next to the bare MuJoCo step.

    deltaftc bench [--json FILE] [--quick]

All in one run, on the realistic plant and the paper scenario (ftc_hinf):

* closed loop over bare step: a plain `run_episode` (sensing, FK, model, observer, detector,
  diagnosis, controller, faults, in-memory logging) in its default engine (compiled,
  `deltaftc.engine.kernel`) against the bare plant replaying the episode's recorded inputs (per
  control period: write ctrl and the applied force, then the MuJoCo sub-steps; nothing else)
  from Python through the mujoco bindings; beside it the same episode in the Python engine and
  the bare plant driven from compiled code (physics alone); interleaved, same process;
* each stage's share in the Python engine, from a profiling run (perf_counter around each
  stage's call), and MuJoCo's share of the compiled loop;
* rerun recording overhead, (episode + write_recording) / episode;
* render + overlay + H.264 encode frames per second at 640x480;
* campaign throughput with 1 and 2 local workers;
* batch mode (deltaftc.engine.batch, B = 64 compiled episodes on one thread per core) against
  one-at-a-time episodes in the default (compiled) and the Python engine, wall-clock throughput,
  and its time per episode for campaign-like workloads of 16, 64 and 256 short episodes;
* the main job (`deltaftc.bench.main_job`): `deltaftc run paper` with six controllers in fresh
  processes, median wall of 5 (2 with --quick) after a warm-up run, its phases, and its ratio to
  the physics floor of its episodes (a `mujoco.rollout` replay of their inputs, in the same run),
  the episodes' closed loop against the same floor; then with the scenario's own controllers.

Timings on a shared machine are noisy: per-period costs are CPU time of this process
(`time.process_time`, which does not count the time other jobs hold the cores), wall time is
reported beside it, ratios are taken within one repetition (the two sides interleaved) and
their median is reported, and the load average is recorded before and after.  Recording,
rendering and campaign numbers come from the modules that own them (imported lazily; "n/a"
when a module or its dependency is missing).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from deltaftc.bench.suite import format_table, json_default, run_bench
from deltaftc.errors import ConfigError
from deltaftc.viz.outdir import write_atomic


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `deltaftc bench`."""
    p.add_argument("--json", default=None, metavar="FILE", help="also write the results as JSON to FILE")
    p.add_argument("--quick", action="store_true", help="shorter episodes and fewer repetitions (about a minute)")


def run(args: argparse.Namespace) -> int:
    """Run the bench, print its table and write the JSON when asked (its folder checked writable
    before the minute of measuring, the file written atomically)."""
    path = Path(args.json) if args.json else None
    if path is not None:
        _check_writable(path)
    res = run_bench(quick=bool(args.quick), log=lambda s: print(s, file=sys.stderr, flush=True))
    print(format_table(res))
    if path is not None:
        write_atomic(path, json.dumps(res, indent=2, default=json_default) + "\n")
        print(f"wrote {path}")
    return 0


def _check_writable(path: Path) -> None:
    """ConfigError (exit 2) unless a file can be written at `path` (its folder is created)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, prefix=f".{path.name}.probe-"):
            pass
    except OSError as exc:
        raise ConfigError(f"--json {path}: cannot write there ({exc.strerror})") from None
    if path.is_dir():
        raise ConfigError(f"--json {path}: is a folder, not a file")
