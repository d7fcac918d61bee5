"""`deltaftc tune`: measure each controller's closed-loop bandwidth on the MuJoCo plant and solve
its gains for a target bandwidth (`deltaftc.compare.tune`).

    deltaftc tune [--controllers hinf,smc,fl] [--bandwidth B] [--amplitudes 1,3] [--write] [--out DIR]
    deltaftc tune --measure [--scenario SCENARIO] [--controllers a,b] [--out DIR]

Without ``--measure`` it solves each family's gain scale for the measured bandwidth B (default:
the protocol's design value) and prints the knobs and what they measure; ``--write`` makes them
the defaults (controllers/tuned.toml).  With ``--measure`` it only measures: the default gains,
or the controllers as SCENARIO declares them.  Every number is also in DIR/tune.json and
DIR/tune.md (default out/tune).  Bad input: one line, exit 2, before anything runs.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from deltaftc import __version__
from deltaftc.compare.response import AMPLITUDES, FORCE, FORCE_OMEGA, Plant
from deltaftc.compare.tune import controller_family, measure, tune
from deltaftc.controllers import REGISTRY as CONTROLLERS
from deltaftc.controllers.tuning import TUNED_FILE
from deltaftc.errors import ConfigError
from deltaftc.scenario.scenario import ControllerSpec
from deltaftc.viz.outdir import check_out, command_about, staged_output


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--controllers",
        default=None,
        help="comma-separated controllers (default hinf,smc,fl; their ftc_ forms share the gains)",
    )
    p.add_argument("--bandwidth", default=None, help="target bandwidth in rad/s (default: the protocol's design value)")
    p.add_argument("--amplitudes", default=None, help="reference-sine amplitudes in mm, comma-separated (default 1,3)")
    p.add_argument("--measure", action="store_true", help="only measure (the defaults, or SCENARIO's controllers)")
    p.add_argument(
        "--scenario", default=None, help="with --measure: measure the controllers as this scenario declares them"
    )
    p.add_argument("--write", action="store_true", help=f"make the solved gains the defaults ({TUNED_FILE.name})")
    p.add_argument("--out", type=Path, default=Path("out/tune"), help="output folder (default out/tune)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")  # fmt: skip


def _names(text: str | None, default: tuple[str, ...]) -> list[str]:
    if text is None:
        return list(default)
    names = [n.strip() for n in text.split(",")]
    if not text.strip() or any(not n for n in names):
        raise ConfigError(f"--controllers: expected a comma-separated list of names, got {text!r}")
    return names


def _positive(text: str | None, what: str, hi: float) -> float | None:
    if text is None:
        return None
    try:
        x = float(text)
    except ValueError:
        raise ConfigError(f"{what}: expected a number, got {text!r}") from None
    if not (math.isfinite(x) and 0 < x <= hi):
        raise ConfigError(f"{what}: must be > 0 and <= {hi:g}, got {text}")
    return x


def amplitudes_of(text: str | None) -> tuple[float, ...]:
    """``--amplitudes`` in m (given in mm)."""
    if text is None:
        return AMPLITUDES
    parts = [s.strip() for s in text.split(",")]
    if not parts or any(not s for s in parts):
        raise ConfigError(f"--amplitudes: expected mm values separated by commas, got {text!r}")
    return tuple(1e-3 * float(_positive(s, "--amplitudes", 20.0) or 0.0) for s in parts)


def run(args: argparse.Namespace) -> int:
    target = _positive(args.bandwidth, "--bandwidth", 1000.0)
    amps = amplitudes_of(args.amplitudes)
    if args.scenario is not None and not args.measure:
        raise ConfigError("--scenario: only with --measure (tune solves the registry controllers' default gains)")
    if args.measure and (args.write or target is not None):
        raise ConfigError("--measure measures only: it takes no --write or --bandwidth")
    check_out(args.out)
    log = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    wall = time.perf_counter()
    if args.measure:
        doc = _measure(args, amps, log)
    else:
        names = _names(args.controllers, ("hinf", "smc", "fl"))
        for n in names:
            controller_family(n)  # ConfigError before anything runs
        log(f"deltaftc tune: solving the gain scales of {', '.join(names)} for the measured bandwidth "
            f"({'the design value' if target is None else f'{target:g} rad/s'}) at "
            f"{', '.join(f'{1e3 * a:g} mm' for a in amps)}")  # fmt: skip
        result = tune(names, target, amps, log=log)
        doc = {"mode": "tune", **result.as_dict(), "ratio_largest_to_smallest": result.ratios()}
        if args.write:
            result.write(TUNED_FILE)
            log(f"wrote {TUNED_FILE}")
    doc["wall_s"] = time.perf_counter() - wall
    lines = markdown(doc)
    print("\n".join(lines))
    with staged_output(args.out, "tune", command_about(args, __version__)) as stage:
        (stage.path / "tune.json").write_text(json.dumps(doc, indent=2) + "\n")
        (stage.path / "tune.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}/: tune.json, tune.md")
    return 0


def _measure(args: argparse.Namespace, amps: tuple[float, ...], log) -> dict:
    plant = Plant()
    if args.scenario is not None:
        from deltaftc.scenario.scenario import load_scenario

        sc = load_scenario(args.scenario, plant.robot)
        names = _names(args.controllers, tuple(c.name for c in sc.controllers))
        sc = sc.with_controllers(names)
        specs = list(sc.controllers)
    else:  # each controller with its own defaults, resolved as a run resolves them
        names = _names(args.controllers, ("hinf", "smc", "fl"))
        for n in names:
            if n not in CONTROLLERS:
                raise ConfigError(f"--controllers: unknown controller {n!r} (registry has {sorted(CONTROLLERS)})")
        specs = [ControllerSpec(n, n, CONTROLLERS[n].Params()) for n in names]
    out: dict = {"mode": "measure", "amplitudes": list(amps), "scenario": args.scenario, "measured": {}}
    for spec in specs:
        log(f"  measuring {spec.name} ...")
        out["measured"][spec.name] = measure(plant, spec, amps).as_dict()
    vals = {f"{1e3 * a:g} mm": [m["bandwidths"][f"{1e3 * a:g} mm"]["value"] for m in out["measured"].values()]
            for a in amps}  # fmt: skip
    out["ratio_largest_to_smallest"] = {
        k: (max(v) / min(v) if len([x for x in v if x]) >= 2 and all(v) else None) for k, v in vals.items()
    }
    return out


def markdown(doc: dict) -> list[str]:
    """tune.md: one row per controller (family) with its measured operating point."""
    amps = [f"{1e3 * a:g} mm" for a in doc["amplitudes"]]
    head = "| controller | " + " | ".join(f"bandwidth at {a} [rad/s]" for a in amps)
    head += f" | compliance at {FORCE_OMEGA:g} rad/s [mm/N] | noise gain [N/mm] |"
    knobs = doc.get("knobs")
    if knobs:
        head += " scale | knobs |"
    out = []
    if doc["mode"] == "tune":
        out += [f"Target: the measured bandwidth {doc['target_bandwidth']:.1f} rad/s (geometric mean over "
                f"{', '.join(amps)}).", ""]  # fmt: skip
    out += [head, "|" + "---|" * (head.count("|") - 1)]
    for name, m in doc["measured"].items():
        cells = [name]
        for a in amps:
            b = m["bandwidths"][a]
            cells.append(f"{b['value']:.1f}" if b["value"] is not None else b["status"])
        cells.append("-" if m["compliance"] is None else f"{1e3 * m['compliance']:.3f}")
        cells.append("-" if m["noise_gain"] is None else f"{1e-3 * m['noise_gain']:.1f}")
        if knobs:
            cells.append(f"{doc['scale_from_analytic'][name]:.3f}")
            cells.append(", ".join(f"{k} = {v:.4g}" for k, v in knobs[name].items()) + f" ({doc['status'][name]})")
        out.append("| " + " | ".join(cells) + " |")
    ratios = doc.get("ratio_largest_to_smallest") or {}
    out += ["", "Largest over smallest bandwidth: " + ", ".join(
        f"{k} {'-' if v is None else f'{v:.2f}'}" for k, v in ratios.items())]  # fmt: skip
    out.append(f"Compliance: slider-1 error per newton of a {FORCE:g} N sine force on slider 1; noise gain: RMS "
               "command fluctuation at rest per unit of encoder-noise standard deviation.")  # fmt: skip
    return out
