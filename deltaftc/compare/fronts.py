"""Effort-performance fronts: every controller over a range of gain scales -- `deltaftc compare`.

One tuning is one point; a verdict drawn from one point says as much about the tuning as about
the law.  Here each controller with a gain scale (controllers/tuning.py `scaled_params`: its
closed-loop poles moved by s; hinf, smc, fl and their ftc_ forms, Table 1's gains included) runs
the scenario -- or the first N episodes of a campaign, the same draws for every controller and
scale -- at each scale s (default 0.5 to 2: bandwidths about half to twice the matched one).
Each point of a controller's front carries:

* the **measured bandwidth** at that scale (`deltaftc.compare.response`, the loop's gains without
  accommodation: an ftc_ form's fault-free loop is its base law) and its **noise gain**;
* over the episodes: the median and a distribution-free 95 % interval of ITAE, ITASE, IASE (held to
  the horizon where an episode stopped: `deltaftc.analysis.metrics`), the control total variation
  (N), the peak force (N), the saturated share, the power above the bandwidth (N^2), and the
  status counts.

**Front verdicts** (`front_verdict`), proposed against each rival of the claims' roles, on the
plane (control TV, ITAE) of the medians, both axes logarithmic and each front joined
piecewise-linearly through its points sorted by TV: *dominates* (lower ITAE at every TV of the
common range), *dominated* (higher everywhere), *crossing* (with the TVs where the fronts cross),
*equal*, or *no common range* (the TV ranges do not overlap); compared at every breakpoint of
either front in the common range, exact for the piecewise-linear fronts.  A point where fewer than half the episodes
finished ``ok`` is left off the front (it is listed, with its statuses).  Over a campaign the
paired win rate at equal scale (the same draws; bandwidths matched at every scale since each
front is the matched tuning scaled) is given beside, with its Wilson interval.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from deltaftc.analysis.claims import win_rate
from deltaftc.analysis.metrics import episode_metrics
from deltaftc.compare.response import AMPLITUDES, Plant, noise_gain
from deltaftc.compare.tune import measure
from deltaftc.controllers import REGISTRY as CONTROLLERS
from deltaftc.controllers.tuning import family_of, protocol_params, scaled_params
from deltaftc.errors import ConfigError
from deltaftc.scenario.scenario import ControllerSpec, Scenario

__all__ = ["SCALES", "Source", "front_verdict", "parse_scales", "run_fronts"]

SCALES = (0.5, 0.71, 1.0, 1.41, 2.0)
QUANTITIES = ("ITAE", "ITASE", "IASE", "control_tv", "peak_force", "saturated_fraction", "control_hf_power")
RAN = ("ok", "diverged", "unrecoverable")
MAX_EPISODES = 10_000


def parse_scales(text: str | None) -> tuple[float, ...]:
    """``--scales``: comma-separated factors, or ``lo:hi:n`` (n log-spaced factors, n >= 2); each
    finite, > 0 and <= 10 (ConfigError naming the option otherwise)."""
    if text is None:
        return SCALES
    t = text.strip()
    try:
        if ":" in t:
            parts = t.split(":")
            if len(parts) != 3:
                raise ValueError
            lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
            if not (lo > 0 and hi > 0):
                raise ConfigError(f"--scales {text}: a gain range must lie above 0 (a scale <= 0 is no loop)")
            if n < 2 or n > 25 or not lo < hi:
                raise ConfigError(f"--scales {text}: need lo < hi and 2 <= n <= 25")
            vals = tuple(float(x) for x in np.geomspace(lo, hi, n))
        else:
            vals = tuple(float(x) for x in t.split(","))
    except ValueError:
        raise ConfigError(f"--scales: expected factors like 0.5,1,2 or a range lo:hi:n, got {text!r}") from None
    for v in vals:
        if not (math.isfinite(v) and 0 < v <= 10):
            raise ConfigError(f"--scales: every gain scale must be > 0 and <= 10, got {v:g}")
    return tuple(sorted(set(vals)))


@dataclass
class Source:
    """What is compared: a scenario (one episode) or a campaign's first ``episodes`` draws."""

    kind: str  # "scenario" or "campaign"
    name: str
    path: str
    scenarios: list[Scenario]
    controllers: tuple[str, ...]
    roles: Any

    @classmethod
    def load(cls, source: str, episodes: int | None, robot: Any) -> Source:
        from deltaftc.config import read_toml
        from deltaftc.resources import scenario_path
        from deltaftc.scenario.scenario import load_scenario, parse_scenario

        path = scenario_path(source)
        data = read_toml(path, "scenario or campaign spec")
        if "campaign" in data:
            from deltaftc.campaign.draws import draw_episode
            from deltaftc.campaign.spec import load_campaign

            spec = load_campaign(path)
            n = spec.episodes if episodes is None else episodes
            if not 1 <= n <= MAX_EPISODES:
                raise ConfigError(f"--episodes: must be between 1 and {MAX_EPISODES}, got {n}")
            scs = []
            for i in range(n):
                d = draw_episode(spec, i)
                sc = parse_scenario(d["scenario"], f"{path} (episode {i})", robot)
                scs.append(sc.with_controllers(list(spec.controllers)))
            return cls("campaign", spec.name, str(path), scs, tuple(spec.controllers), spec.roles)
        if episodes is not None:
            raise ConfigError(f"--episodes: {source} is a scenario (one episode); --episodes is for a campaign spec")
        sc = load_scenario(path, robot)
        return cls("scenario", sc.name, str(path), [sc], tuple(c.name for c in sc.controllers), sc.roles)


def _scaled_spec(spec: ControllerSpec, scale: float, Minv: np.ndarray) -> ControllerSpec:
    return ControllerSpec(spec.name, spec.type, scaled_params(protocol_params(spec.params, Minv), scale))


def _bare_spec(spec: ControllerSpec) -> ControllerSpec:
    """The loop without accommodation: an ftc_X's gains on X (the registry's base law of the family)."""
    base = spec.type.removeprefix("ftc_")
    if base == spec.type or base not in CONTROLLERS:
        return spec
    fields = dataclasses.fields(CONTROLLERS[base].Params)
    return ControllerSpec(
        base, base, CONTROLLERS[base].Params(**{f.name: getattr(spec.params, f.name) for f in fields})
    )


# -- the episodes (run in worker processes) --------------------------------------------------
_JOB: dict[str, Any] = {}


def _episode(task: tuple[int, str, float]) -> dict[str, Any]:
    from deltaftc.engine.episode import run_episode

    i, name, scale = task
    sc, robot, Minv = _JOB["scenarios"][i], _JOB["robot"], _JOB["Minv"]
    spec = next(c for c in sc.controllers if c.name == name)
    row: dict[str, Any] = {"episode": i, "controller": name, "scale": scale}
    try:
        r = run_episode(sc, _scaled_spec(spec, scale, Minv), robot=robot)
        m = episode_metrics(r)
        row.update({k: m.get(k) for k in ("status", "ITAE", "ITASE", "IASE", "control_tv", "saturated_fraction",
                                          "control_hf_power", "criteria_held")})  # fmt: skip
        tau = r["tau_sat"]
        row["peak_force"] = float(np.max(np.abs(tau))) if len(tau) else None
    except Exception as exc:  # noqa: BLE001 - one point's failure is that point's status
        row.update(status="error", reason=f"{type(exc).__name__}: {exc}")
    return row


def _measure_task(spec: ControllerSpec) -> dict[str, Any]:
    plant = _JOB["plant"]
    return {**measure(plant, spec, AMPLITUDES, extras=False).as_dict(), "noise_gain": noise_gain(plant, spec)}


def _pool_imap(fn: Callable[[Any], Any], items: list[Any], workers: int, chunksize: int = 1) -> Iterator[Any]:
    """fn over items in order: in this process, or on ``workers`` forked processes (which inherit `_JOB`)."""
    if workers <= 1 or len(items) < 2:
        yield from map(fn, items)
        return
    with multiprocessing.get_context("fork").Pool(min(workers, len(items))) as pool:
        yield from pool.imap(fn, items, chunksize=chunksize)


def _run_all(tasks: list[tuple[int, str, float]], workers: int, log: Callable[[str], None]) -> list[dict[str, Any]]:
    out = []
    for j, row in enumerate(_pool_imap(_episode, tasks, workers, max(1, len(tasks) // (8 * workers)))):
        out.append(row)
        if (j + 1) % max(1, len(tasks) // 10) == 0:
            log(f"  episodes: {j + 1} / {len(tasks)}")
    return out


# -- the summary ------------------------------------------------------------------------------
def _median_ci(x: list[float]) -> tuple[float | None, list[float] | None]:
    """Median and its distribution-free 95 % interval (order statistics, scipy's binomial quantiles)."""
    if not x:
        return None, None
    v = np.sort(np.asarray(x, float))
    n = len(v)
    if n < 6:
        return float(np.median(v)), None
    from scipy.stats import binom

    lo = int(binom.ppf(0.025, n, 0.5))
    hi = int(binom.isf(0.025, n, 0.5))
    return float(np.median(v)), [float(v[max(lo - 1, 0)]), float(v[min(hi, n - 1)])]


def _point(rows: list[dict[str, Any]]) -> dict[str, Any]:
    status = {s: sum(r["status"] == s for r in rows) for s in ("ok", "diverged", "unrecoverable", "error")}
    ran = [r for r in rows if r["status"] in RAN]
    out: dict[str, Any] = {"episodes": len(rows), "status": status,
                           "on_front": status["ok"] >= 0.5 * len(rows) and bool(ran)}  # fmt: skip
    for q in QUANTITIES:
        med, ci = _median_ci([float(r[q]) for r in ran if r.get(q) is not None and math.isfinite(r[q])])
        out[q] = {"median": med, "ci95": ci}
    return out


def front_verdict(a: list[tuple[float, float]], b: list[tuple[float, float]]) -> dict[str, Any]:
    """Front a against front b, each a list of (TV, ITAE) points (module docstring)."""
    a = sorted(p for p in a if p[0] > 0 and p[1] > 0)
    b = sorted(p for p in b if p[0] > 0 and p[1] > 0)
    if len(a) < 1 or len(b) < 1:
        return {"verdict": "undecided", "why": "a front has no finished point"}
    lo, hi = max(a[0][0], b[0][0]), min(a[-1][0], b[-1][0])
    if lo > hi:
        return {"verdict": "no common range", "tv_a": [a[0][0], a[-1][0]], "tv_b": [b[0][0], b[-1][0]]}
    # every breakpoint of either front inside the common range (exact for piecewise-linear fronts)
    xs = sorted({lo, hi, *(q[0] for q in a + b if lo <= q[0] <= hi)})
    grid = np.array(xs)

    def f(p: list[tuple[float, float]]) -> np.ndarray:
        x, y = np.log([q[0] for q in p]), np.log([q[1] for q in p])
        return np.interp(np.log(grid), x, y)

    d = f(a) - f(b)
    tol = 1e-9  # log ITAE: equal within rounding
    sign = np.where(d < -tol, -1, np.where(d > tol, 1, 0))
    if np.all(sign == 0):
        v: dict[str, Any] = {"verdict": "equal"}
    elif np.all(sign < 0):
        v = {"verdict": "dominates"}
    elif np.all(sign > 0):
        v = {"verdict": "dominated"}
    elif np.all(sign <= 0) or np.all(sign >= 0):  # touching, not crossing
        v = {"verdict": "dominates where they differ" if np.all(sign <= 0) else "dominated where they differ"}
    else:
        crossings = []
        nz = np.flatnonzero(sign != 0)
        for i0, i1 in zip(nz[:-1], nz[1:], strict=True):
            if sign[i0] != sign[i1]:  # the log-linear zero of d between the two breakpoints
                x0, x1 = math.log(grid[i0]), math.log(grid[i1])
                crossings.append(float(math.exp(x0 + (x1 - x0) * d[i0] / (d[i0] - d[i1]))))
        v = {"verdict": "crossing", "crossing_tv": crossings}
    v.update(common_tv=[float(lo), float(hi)], itae_ratio_range=[float(np.exp(d.min())), float(np.exp(d.max()))])
    return v


def run_fronts(
    source: str,
    controllers: Sequence[str] | None = None,
    scales: Sequence[float] = SCALES,
    episodes: int | None = None,
    workers: int = 1,
    log: Callable[[str], None] = lambda s: None,
) -> dict[str, Any]:
    """The fronts of ``source`` (a scenario or a campaign spec; module docstring) as a JSON-ready dict."""
    plant = Plant()
    src = Source.load(source, episodes, plant.robot)
    names = list(dict.fromkeys(src.controllers if controllers is None else controllers))
    if controllers is not None:  # the source's own, its declared [controller.X] tables, or registry ones
        src.scenarios = [sc.with_controllers(names) for sc in src.scenarios]
    known = {c.name: c for c in src.scenarios[0].controllers}
    skipped = {n: "no gain scale is defined for it" for n in names if family_of(known[n].params) is None}
    names = [n for n in names if n not in skipped]
    if not names:
        raise ConfigError(f"{src.name}: none of the controllers has a gain scale (hinf, smc, fl and ftc_ forms)")
    roles = src.roles
    Minv = plant.robot.model_terms(plant.q0).Minv
    scales = tuple(float(s) for s in scales)
    log(f"deltaftc compare: {src.kind} {src.name}, {len(src.scenarios)} episode(s) x {len(names)} controllers x "
        f"{len(scales)} gain scales ({', '.join(f'{s:g}' for s in scales)})")  # fmt: skip
    # the operating point of every (base law, gains) at every scale: measured once, on the workers
    log("  measuring the bandwidth at each scale ...")
    keyed: dict[str, ControllerSpec] = {}
    which: dict[tuple[str, float], str] = {}
    for n in names:
        for s in scales:
            spec = _scaled_spec(_bare_spec(known[n]), s, Minv)
            key = f"{spec.type} {spec.params!r}"
            keyed.setdefault(key, spec)
            which[(n, s)] = key
    _JOB.update(plant=plant)
    measured = dict(zip(keyed, _pool_imap(_measure_task, list(keyed.values()), workers), strict=True))
    _JOB.update(scenarios=src.scenarios, robot=plant.robot, Minv=Minv)
    tasks = [(i, n, s) for i in range(len(src.scenarios)) for n in names for s in scales]
    log(f"  running {len(tasks)} episodes on {workers} worker(s) ...")
    rows = _run_all(tasks, workers, log)
    _JOB.clear()
    fronts: dict[str, list[dict[str, Any]]] = {}
    for n in names:
        fronts[n] = []
        for s in scales:
            pt = _point([r for r in rows if r["controller"] == n and r["scale"] == s])
            op = measured[which[(n, s)]]
            pt.update(scale=s, bandwidth=op["bandwidth"],
                      bandwidths={k: v["value"] for k, v in op["bandwidths"].items()},
                      noise_gain=op["noise_gain"])  # fmt: skip
            fronts[n].append(pt)
    verdicts = []
    pairs = [(roles.proposed, o, "ftc rival") for o in roles.ftc_rivals] + [
        (roles.proposed, o, "baseline") for o in roles.baselines
    ]
    for a, b, what in pairs:
        if a not in fronts or b not in fronts:
            continue

        def pts(n: str) -> list[tuple[float, float]]:
            return [(p["control_tv"]["median"], p["ITAE"]["median"]) for p in fronts[n] if p["on_front"]
                    and p["control_tv"]["median"] is not None and p["ITAE"]["median"] is not None]  # fmt: skip

        v = {"proposed": a, "rival": b, "role": what, **front_verdict(pts(a), pts(b))}
        if src.kind == "campaign":
            v["paired_itae_win_rate_by_scale"] = {}
            for s in scales:
                rs = [r for r in rows if r["scale"] == s]
                w = win_rate(rs, a, b, "ITAE", RAN)
                v["paired_itae_win_rate_by_scale"][f"{s:g}"] = {"rate": w["rate"], "ci95": w["ci95"], "n": w["n"]}
        verdicts.append(v)
    missing = roles.proposed not in fronts
    return {
        "note": f"no verdicts: the proposed controller {roles.proposed!r} is not among those compared"
        if missing
        else None,
        "source": {"kind": src.kind, "name": src.name, "path": src.path, "episodes": len(src.scenarios)},
        "scales": list(scales),
        "controllers": names,
        "skipped": skipped,
        "roles": {"proposed": roles.proposed, "ftc_rivals": list(roles.ftc_rivals), "baselines": list(roles.baselines)},
        "fronts": fronts,
        "verdicts": verdicts,
        "definitions": {
            "bandwidth": "rad/s, geometric mean of the measured -3 dB bandwidths at 1 mm and 3 mm reference sines "
            "(deltaftc/compare/response.py), of the loop's gains without accommodation",
            "criteria": "median over the episodes that ran; an episode that stopped early is held at its last error "
            "to the horizon; 95 % distribution-free interval of the median",
            "front": "points with at least half the episodes ok, on (control_tv, ITAE), log-log, piecewise linear",
            "noise_gain": "N of command fluctuation at rest per m of encoder-noise standard deviation",
        },
        "workers": workers,
        "cpu_count": os.cpu_count(),
    }
