"""Gains solved for a measured bandwidth: what `deltaftc tune` does.

For each controller family (`hinf`, `smc`, `fl`; their ``ftc_`` forms share the gains) the gain
scale s of controllers/tuning.py (`scaled_knobs`, from the analytic protocol's knobs) is solved
so that the **measured** bandwidth -- the geometric mean over the amplitudes of
`deltaftc.compare.response.bandwidth`, friction-limited amplitudes left out -- equals the target
B (default: the protocol's design value, Table 1's `hinf` linearised, 53.3 rad/s for the default
robot: taken from the paper, not from a run).  The solve is a bracketed secant in log s on log
bandwidth, to 2 %.  Nothing else is tuned, and no episode criterion is looked at.

    from deltaftc.compare.tune import tune
    result = tune(["hinf", "smc", "fl"])          # TuneResult: knobs, bandwidths, compliance, noise gain
    result.write(TUNED_FILE)                      # the new defaults (deltaftc tune --write)
"""

from __future__ import annotations

import datetime
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from deltaftc.compare.response import (
    AMPLITUDES,
    FORCE,
    FORCE_OMEGA,
    Bandwidth,
    Plant,
    bandwidth,
    compliance,
    noise_gain,
)
from deltaftc.controllers import REGISTRY as CONTROLLERS
from deltaftc.controllers.tuning import (
    analytic_knobs,
    family_of,
    knob_params,
    scaled_knobs,
    target_bandwidth,
)
from deltaftc.errors import ConfigError
from deltaftc.scenario.scenario import ControllerSpec

__all__ = ["Operating", "TuneResult", "controller_family", "measure", "spec_at", "tune"]

RTOL = 0.02  # the solve stops when the measured bandwidth is within 2 % of the target
MAX_ITER = 12


def controller_family(name: str) -> str:
    """The tuning family of registry controller ``name``; ConfigError for an unknown name or one of
    no family (a plug-in's, whose gains no scale is defined for)."""
    if name not in CONTROLLERS:
        raise ConfigError(f"unknown controller {name!r} (registry has {sorted(CONTROLLERS)})")
    family = family_of(CONTROLLERS[name].Params())
    if family is None:
        raise ConfigError(f"controller {name!r}: no gain scale is defined for it (tune and compare know hinf, "
                          "smc and fl and their ftc_ forms)")  # fmt: skip
    return family


def spec_at(name: str, knobs: dict[str, float], plant: Plant) -> ControllerSpec:
    """A spec of registry controller ``name`` with its family's gains set from ``knobs``;
    ConfigError for a name of no family."""
    family = controller_family(name)
    Minv = plant.robot.model_terms(plant.q0).Minv
    return ControllerSpec(name, name, knob_params(family, knobs, CONTROLLERS[name].Params(), Minv))


@dataclass
class Operating:
    """A controller's measured operating point: bandwidth per amplitude, compliance, noise gain."""

    bandwidths: list[Bandwidth]
    compliance: float | None  # m/N
    noise_gain: float | None  # N/m

    @property
    def bandwidth(self) -> float | None:
        """Geometric mean of the measured bandwidths over the amplitudes, a friction-limited one left
        out; None when none was measured or one diverged or was above the sweep's range."""
        if any(b.status in ("diverged", "above range") for b in self.bandwidths):
            return None
        v = [b.value for b in self.bandwidths if b.value is not None]
        return math.exp(sum(math.log(x) for x in v) / len(v)) if v else None

    def as_dict(self) -> dict[str, Any]:
        return {
            "bandwidth": self.bandwidth,
            "bandwidths": {f"{1e3 * b.amplitude:g} mm": b.as_dict() for b in self.bandwidths},
            "compliance": self.compliance,
            "noise_gain": self.noise_gain,
        }


def measure(plant: Plant, spec: ControllerSpec, amplitudes: Sequence[float] = AMPLITUDES,
            extras: bool = True) -> Operating:  # fmt: skip
    """The operating point of ``spec`` on the plant (``extras``: with compliance and noise gain)."""
    return Operating(
        [bandwidth(plant, spec, a) for a in amplitudes],
        compliance(plant, spec) if extras else None,
        noise_gain(plant, spec) if extras else None,
    )


@dataclass
class TuneResult:
    """What `tune` found: per family the knobs, the scale from the analytic protocol, and the
    operating point measured at them."""

    target: float  # rad/s
    amplitudes: tuple[float, ...]
    knobs: dict[str, dict[str, float]] = field(default_factory=dict)
    scales: dict[str, float] = field(default_factory=dict)
    measured: dict[str, Operating] = field(default_factory=dict)
    iterations: dict[str, list[tuple[float, float | None]]] = field(default_factory=dict)
    status: dict[str, str] = field(default_factory=dict)  # "ok" or why the family kept its scale

    def as_dict(self) -> dict[str, Any]:
        return {
            "target_bandwidth": self.target,
            "amplitudes": list(self.amplitudes),
            "knobs": self.knobs,
            "scale_from_analytic": self.scales,
            "status": self.status,
            "measured": {k: v.as_dict() for k, v in self.measured.items()},
            "iterations": {k: [list(x) for x in v] for k, v in self.iterations.items()},
        }

    def ratios(self) -> dict[str, float | None]:
        """Per amplitude: the largest over the smallest measured bandwidth of the families."""
        out: dict[str, float | None] = {}
        for i, a in enumerate(self.amplitudes):
            v = [op.bandwidths[i].value for op in self.measured.values() if op.bandwidths[i].value is not None]
            out[f"{1e3 * a:g} mm"] = max(v) / min(v) if len(v) >= 2 else None
        return out

    def toml(self) -> str:
        """The tuned.toml text: the knobs (what controllers/tuning.py reads) and, as comments and a
        [measured] table, what they were measured to give."""
        lines = [
            "# The default gains of hinf, smc and fl (and their ftc_ forms): written by `deltaftc tune --write`",
            f"# ({datetime.date.today().isoformat()}); read by controllers/tuning.py.",
            "# Each family's gain scale was solved so that its closed-loop bandwidth, MEASURED on the MuJoCo",
            "# plant by reference sine sweeps (deltaftc/compare/response.py), has the geometric mean",
            f"# {self.target:.1f} rad/s over the amplitudes {', '.join(f'{1e3 * a:g} mm' for a in self.amplitudes)}.",
            "# Do not edit by hand: run `deltaftc tune --write` again.",
            "",
            f"target_bandwidth = {self.target!r}  # rad/s",
            f"amplitudes = {list(self.amplitudes)!r}  # m",
            "",
        ]
        for fam, knobs in self.knobs.items():
            lines.append(f"[knobs.{fam}]  # scale {self.scales[fam]:.4f} of the analytic protocol; {self.status[fam]}")
            lines += [f"{k} = {v!r}" for k, v in knobs.items()]
            lines.append("")
        for fam, op in self.measured.items():
            lines.append(f"[measured.{fam}]")
            for b in op.bandwidths:
                key = f"bandwidth_{1e3 * b.amplitude:g}mm"
                lines.append(f"{key} = {b.value!r}" if b.value is not None else f'{key} = "{b.status}"')
            if op.compliance is not None:
                lines.append(f"compliance = {op.compliance!r}  # m/N, {FORCE:g} N at {FORCE_OMEGA:g} rad/s on slider 1")
            if op.noise_gain is not None:
                lines.append(f"noise_gain = {op.noise_gain!r}  # N of command per m of encoder noise, at rest")
            lines.append("")
        return "\n".join(lines)

    def write(self, path: Path) -> None:
        """Write `toml` to ``path``; ConfigError when a family did not reach the target (its status)."""
        bad = {k: v for k, v in self.status.items() if v != "ok"}
        if bad:
            raise ConfigError(f"--write: not writing {path.name}: " + "; ".join(f"{k}: {v}" for k, v in bad.items()))
        tmp = path.with_suffix(".toml.tmp")
        tmp.write_text(self.toml())
        tmp.replace(path)


def tune(
    controllers: Sequence[str] = ("hinf", "smc", "fl"),
    target: float | None = None,
    amplitudes: Sequence[float] = AMPLITUDES,
    plant: Plant | None = None,
    log: Callable[[str], None] = lambda s: None,
) -> TuneResult:
    """Solve each family's gain scale for the measured bandwidth ``target`` (rad/s; default the
    protocol's design value) -- module docstring.  A family that does not reach it within `RTOL`
    keeps the best scale found, with a status saying why (``TuneResult.status``; `write` refuses
    then)."""
    plant = plant or Plant()
    Minv = plant.robot.model_terms(plant.q0).Minv
    if target is None:
        target = target_bandwidth(Minv)
    if not (isinstance(target, int | float) and math.isfinite(target) and target > 0):
        raise ConfigError(f"--bandwidth: expected a number of rad/s > 0, got {target!r}")
    families = list(dict.fromkeys(controller_family(c) for c in controllers))
    out = TuneResult(float(target), tuple(float(a) for a in amplitudes))
    for fam in families:
        name = fam  # the family's bare controller (hinf, smc, fl)
        base = analytic_knobs(fam, Minv)
        hist: list[tuple[float, float | None]] = []

        def bw(s: float, fam: str = fam, base: dict = base, name: str = name, hist: list = hist) -> float | None:
            op = measure(plant, spec_at(name, scaled_knobs(fam, base, s), plant), amplitudes, extras=False)
            hist.append((s, op.bandwidth))
            log(f"  {fam}: scale {s:.4f} -> {'-' if op.bandwidth is None else f'{op.bandwidth:.1f}'} rad/s")
            return op.bandwidth

        s, status = _solve(bw, float(target))
        out.iterations[fam] = hist
        out.status[fam] = status
        out.scales[fam] = s
        out.knobs[fam] = scaled_knobs(fam, base, s)
        out.measured[fam] = measure(plant, spec_at(name, out.knobs[fam], plant), amplitudes)
    return out


def _solve(bw: Callable[[float], float | None], target: float) -> tuple[float, str]:
    """The scale s with bw(s) = target to RTOL: a secant in (log s, log bw), kept inside the bracket;
    a scale whose loop diverges (bw None) is stepped back towards the last good one."""
    s0, b0 = 1.0, bw(1.0)
    if b0 is None:
        return 1.0, "not measured at the analytic gains (a loop diverged or left the sweep's range)"
    if abs(math.log(b0 / target)) < math.log1p(RTOL):
        return s0, "ok"
    pts = [(math.log(s0), math.log(b0 / target))]  # (log s, log bw - log target) of the good scales
    s1 = s0 * target / b0  # bandwidth ~ proportional to the scale
    for _ in range(MAX_ITER):
        b1 = bw(s1)
        if b1 is None:  # diverged: halfway (in log s) back to the nearest good scale
            near = min(pts, key=lambda p: abs(p[0] - math.log(s1)))
            s1 = math.exp(0.5 * (near[0] + math.log(s1)))
            continue
        f1 = math.log(b1 / target)
        if abs(f1) < math.log1p(RTOL):
            return s1, "ok"
        pts.append((math.log(s1), f1))
        neg = [p for p in pts if p[1] < 0]
        pos = [p for p in pts if p[1] > 0]
        lo = max(neg, key=lambda p: p[1]) if neg else None
        hi = min(pos, key=lambda p: p[1]) if pos else None
        if lo and hi:
            x = lo[0] - lo[1] * (hi[0] - lo[0]) / (hi[1] - lo[1])
            if not min(lo[0], hi[0]) < x < max(lo[0], hi[0]):
                x = 0.5 * (lo[0] + hi[0])
        else:
            (xa, fa), (xb, fb) = pts[-2], pts[-1]
            slope = (fb - fa) / (xb - xa) if xb != xa else 1.0
            slope = slope if slope > 0.2 else 1.0
            x = xb - fb / slope
            x = max(min(x, xb + 1.0), xb - 1.0)  # at most e x per step
        s1 = math.exp(x)
    best = min(pts, key=lambda p: abs(p[1]))
    return math.exp(
        best[0]
    ), f"not within {100 * RTOL:g} % after {MAX_ITER} steps (best {100 * math.expm1(abs(best[1])):.1f} % off)"
