"""`deltaftc validate`: headless plant-mismatch validation of the MuJoCo plant against the analytical
model; writes validation.json and validation.png and prints a table.

OUT is checked (its staging folder made) before the validation runs and written through it
(`deltaftc.viz.outdir`, without a manifest: OUT holds just these files, and MuJoCo's
MUJOCO_LOG.TXT where it warned): both files or, on any failure, OUT as it was."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from deltaftc.sim.validate import IDEAL_TARGETS, PLANTS, validate
from deltaftc.viz.figures.validation import validation_png
from deltaftc.viz.outdir import staged_output
from deltaftc.viz.outputs import MUJOCO_LOG, mujoco_log


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plant", choices=(*PLANTS, "all"), default="all", help="plant variant(s) to validate")
    p.add_argument("--out", type=Path, default=Path("out/validate"), help="output directory (default out/validate)")
    p.add_argument("--samples", type=_count, default=300, help="workspace samples (default 300)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--duration", type=_duration, default=3.0, help="length of the stepped trajectory, s (default 3)")
    p.add_argument(
        "--params",
        type=Path,
        default=None,
        help="parameter file (default: the shipped models/delta3p2us/params.toml); the MJCF is "
        "generated from it into a temporary directory",
    )


def _count(s: str) -> int:
    try:
        n = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {s!r}") from None
    if not 2 <= n <= 100_000:
        raise argparse.ArgumentTypeError(f"must be between 2 and 100000, got {n}")
    return n


def _duration(s: str) -> float:
    try:
        x = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {s!r}") from None
    if not 0 < x <= 600:
        raise argparse.ArgumentTypeError(f"must be in (0, 600] s, got {s}")
    return x


def table(results: dict) -> str:
    rows = [
        ("kinematics max error [m]", lambda r: r["kinematics_max_error_m"]),
        ("accel rel. error median", lambda r: r["accel_rel_error"]["median"]),
        ("accel rel. error p95", lambda r: r["accel_rel_error"]["p95"]),
        ("accel rel. error max", lambda r: r["accel_rel_error"]["max"]),
        ("uncertainty bound [m/s^2]", lambda r: r["uncertainty_bound"]),
        ("gravity hold max |qdd| [m/s^2]", lambda r: r["gravity_hold_max_qdd"]),
        ("constraint violation max [m]", lambda r: r["constraint_violation_max_m"]),
        ("platform tilt max [rad]", lambda r: r["tilt_max_rad"]),
        ("MuJoCo warnings", lambda r: r["mujoco_warnings"]),
    ]
    names = list(results)
    w = max(len(r[0]) for r in rows)
    lines = [f"{'':{w}}" + "".join(f"  {v:>12}" for v in names)]
    for lab, get in rows:
        cells = []
        for v in names:
            x = get(results[v])
            cells.append(f"  {x:>12d}" if isinstance(x, int) else f"  {x:>12.3e}")
        lines.append(f"{lab:{w}}" + "".join(cells))
    if "ideal" in results:
        t = IDEAL_TARGETS
        verdict = "PASS" if results["ideal"]["passed"] else "FAIL"
        lines.append(
            f"ideal targets: kinematics <= {t['kinematics_max_error_m']:g} m, accel median <= "
            f"{t['accel_rel_error_median']:g}, p95 <= {t['accel_rel_error_p95']:g}: {verdict}"
        )
    return "\n".join(lines)


def _clean(x: object) -> object:
    """JSON-safe: non-finite floats become null."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def run(args: argparse.Namespace) -> int:
    plants = PLANTS if args.plant == "all" else (args.plant,)
    with staged_output(args.out, "validate", manifest=False) as stage:
        with mujoco_log(stage.path / MUJOCO_LOG):
            results, rel, s = validate(plants, args.samples, args.seed, args.duration, args.params)
        doc = json.dumps(_clean(results), indent=2, allow_nan=False) + "\n"
        (stage.path / "validation.json").write_text(doc)
        (stage.path / "validation.png").write_bytes(validation_png(s, rel, results))
    print(table(results))
    print(f"wrote {args.out / 'validation.json'} and {args.out / 'validation.png'}")
    if "ideal" in results and not results["ideal"]["passed"]:
        return 1
    return 0
