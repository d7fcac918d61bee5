"""`deltaftc campaign`: Monte Carlo fault campaigns over a scenario.

    deltaftc campaign SPEC [--out DIR] [--workers N] [--scheduler tcp://HOST:PORT | local] [--resume]
                           [--episodes N] [--batch N] [--overwrite] [--no-figures] [--quiet]

A campaign spec (TOML, format in `scenarios/README.md`, "Campaign specs") names a scenario and the
distributions to draw each episode from: fault type, channel, onset, magnitude, growth rate
nu, noise seed, plant variant and plant-parameter perturbations (masses, payload, friction).
Episode i's draws come from ``numpy.random.default_rng([campaign_seed, i, crc32(quantity)])``
only, so the results do not depend on the number of workers, on the engine (local processes
or Dask) or on the order episodes finish in.

Every episode runs each of the campaign's controllers on the same drawn plant, fault and
noise (paired comparison).  Outputs in DIR:

    campaign.json                 the spec as resolved, its digest (checked by --resume)
    parts/episode-NNNNNN.parquet  one part per finished episode, written atomically
    results.parquet               all rows (one per episode x controller), at the end
    summary.json, summary.md      per controller: success rate, criteria quantiles, detection, ...
    figures/*.png                 box plots of the criteria, CDF of the detection delay

Reliability: a worker process that dies mid-episode costs that episode a retry (after
`max_attempts` deaths it is recorded as ``crashed``); an episode that raises is recorded as
``error`` and one whose plant diverges as ``diverged``, with the reason; the campaign goes
on.  ``--resume`` runs only the episodes that have no part file yet.

Every episode runs in the compiled engine where it can (`deltaftc.engine.kernel`; same numbers as the
Python engine).  Batch mode (``--batch N``): each worker takes up to N episodes at a time and
runs them on a pool of threads (`deltaftc.engine.batch`, cores / workers threads); the results are
those of the one-at-a-time run (only ``wall_time_s`` differs).  A worker death costs the whole
batch a retry.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import hashlib
import json
import math
import os
import signal
import socket
import sys
import tempfile
import time
import zlib
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from deltaftc.config import read_toml
from deltaftc.errors import ConfigError
from deltaftc.resources import SCENARIO_DIR as SPEC_DIR
from deltaftc.sim.faults import FAULT_TYPES
from deltaftc.sim.mjcf import VARIANTS

HOOK_ENV = "DELTAFTC_CAMPAIGN_TEST_HOOK"  # tests only: JSON, see _apply_hook
STATUSES = ("ok", "diverged", "error", "crashed")
CRITERIA = ("ITAE", "ITASE", "IASE")

# Plant parameters a campaign may perturb (models/delta3p2us/params.toml keys) -> (section, lower bound, strict)
PARAM_KEYS: dict[str, tuple[str, float, bool]] = {
    "m_a": ("mass", 0.0, True),
    "m_II": ("mass", 0.0, True),
    "m_e": ("mass", 0.0, True),
    "payload": ("realistic", 0.0, False),
    "slider_damping": ("realistic", 0.0, False),
    "slider_frictionloss": ("realistic", 0.0, False),
    "slider_armature": ("realistic", 0.0, False),
    "hinge_damping": ("realistic", 0.0, False),
}
# Numeric metrics of deltaftc.analysis.metrics.episode_metrics that [success] may bound.
SUCCESS_METRICS = (
    "ITAE",
    "ITASE",
    "IASE",
    "ITAE_task",
    "ITASE_task",
    "IASE_task",
    "rms_error_before_fault",
    "rms_error_after_fault",
    "rms_task_error_before_fault",
    "rms_task_error_after_fault",
    "max_error",
    "max_task_error",
    "control_effort",
    "control_tv",
    "saturated_fraction",
    "velocity_rmse",
    "fault_estimate_rmse",
    "detection_delay",
    "false_alarms",
    "max_constraint_violation",
    "max_tilt",
)


# ----------------------------------------------------------------------------------------
# distributions
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Dist:
    """A distribution of one drawn quantity.

    kind: ``const`` (args = (value,)), ``choice`` (args = values, weights), ``uniform``,
    ``loguniform`` (args = (lo, hi)), ``normal`` (args = (mean, std), clip = (lo, hi)),
    ``int`` (args = (lo, hi), inclusive).
    """

    kind: str
    args: tuple[Any, ...]
    weights: tuple[float, ...] | None = None
    clip: tuple[float, float] | None = None

    def sample(self, rng: np.random.Generator) -> Any:
        k, a = self.kind, self.args
        if k == "const":
            return a[0]
        if k == "choice":
            i = int(rng.choice(len(a), p=None if self.weights is None else np.asarray(self.weights)))
            return a[i]
        if k == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if k == "loguniform":
            return float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        if k == "normal":
            x = float(rng.normal(a[0], a[1]))
            return float(np.clip(x, *self.clip)) if self.clip else x
        if k == "int":
            return int(rng.integers(a[0], a[1], endpoint=True))
        raise AssertionError(k)

    def support(self) -> list[Any]:
        """Values that bound what `sample` can return (all values for const/choice)."""
        if self.kind in ("const", "choice"):
            return list(self.args)
        if self.kind == "normal":
            return list(self.clip) if self.clip else []
        return list(self.args)

    def upper(self) -> float:
        vals = [v for v in self.support() if isinstance(v, (int, float))]
        return max(vals) if vals else math.inf

    def to_json(self) -> Any:
        if self.kind == "const":
            return self.args[0]
        d: dict[str, Any] = {self.kind: list(self.args)}
        if self.weights is not None:
            d["weights"] = list(self.weights)
        if self.clip is not None:
            d["clip"] = list(self.clip)
        return d


DIST_FORMS = (
    "a constant, a list (uniform choice), {choice = [...], weights = [...]}, {uniform = [lo, hi]}, "
    "{loguniform = [lo, hi]}, {normal = [mean, std], clip = [lo, hi]} or {int = [lo, hi]}"
)


def _isnum(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(float(x))


class _Checker:
    """What one drawn quantity may take: `check(value) -> error text or None`, plus its kind."""

    def __init__(self, expect: str, check: Callable[[Any], bool], numeric: bool = True, integer: bool = False):
        self.expect, self.ok, self.numeric, self.integer = expect, check, numeric, integer


def _num_range(lo: float, hi: float, unit: str = "", lo_strict: bool = False) -> _Checker:
    lb = "(" if lo_strict else "["
    return _Checker(
        f"a number in {lb}{lo:g}, {hi:g}]{' ' + unit if unit else ''}",
        lambda v: _isnum(v) and (v > lo if lo_strict else v >= lo) and v <= hi,
    )


def _parse_dist(where: str, v: Any, chk: _Checker) -> Dist:
    def bad(msg: str) -> ConfigError:
        return ConfigError(f"{where} {msg}")

    def check_values(vals: Iterable[Any]) -> None:
        for x in vals:
            if not chk.ok(x):
                raise bad(f"must draw {chk.expect}, but can give {x!r}")

    if isinstance(v, dict):
        forms = [k for k in ("choice", "uniform", "loguniform", "normal", "int") if k in v]
        extra = set(v) - {"choice", "uniform", "loguniform", "normal", "int", "weights", "clip"}
        if len(forms) != 1 or extra:
            raise bad(f"must be {DIST_FORMS}; got {v!r}")
        kind = forms[0]
        a = v[kind]
        if "weights" in v and kind != "choice":
            raise bad(f"'weights' only goes with 'choice', got {v!r}")
        if "clip" in v and kind != "normal":
            raise bad(f"'clip' only goes with 'normal', got {v!r}")
        if kind == "choice":
            if not (isinstance(a, list) and a):
                raise bad(f"choice must be a non-empty list, got {a!r}")
            check_values(a)
            w = v.get("weights")
            weights = None
            if w is not None:
                if not (
                    isinstance(w, list) and len(w) == len(a) and all(_isnum(x) and x >= 0 for x in w) and sum(w) > 0
                ):
                    raise bad(f"weights must be {len(a)} numbers >= 0 (not all 0), got {w!r}")
                weights = tuple(float(x) / float(sum(w)) for x in w)
            return Dist("choice", tuple(a), weights)
        if not chk.numeric:
            raise bad(f"must draw {chk.expect}: use a constant, a list or {{choice = [...]}}, got {v!r}")
        if not (isinstance(a, list) and len(a) == 2 and all(_isnum(x) for x in a)):
            raise bad(f"{kind} must be a list of 2 numbers, got {a!r}")
        lo, hi = float(a[0]), float(a[1])
        if kind == "normal":
            if hi <= 0:
                raise bad(f"normal = [mean, std] needs std > 0, got {a!r}")
            c = v.get("clip")
            if c is None:
                raise bad(f"normal needs clip = [lo, hi] (values {chk.expect}), got {v!r}")
            if not (isinstance(c, list) and len(c) == 2 and all(_isnum(x) for x in c) and c[0] <= c[1]):
                raise bad(f"clip must be [lo, hi] with lo <= hi, got {c!r}")
            check_values([float(c[0]), float(c[1])])
            return Dist("normal", (lo, hi), clip=(float(c[0]), float(c[1])))
        if lo > hi:
            raise bad(f"{kind} = [lo, hi] needs lo <= hi, got {a!r}")
        if kind == "loguniform" and lo <= 0:
            raise bad(f"loguniform = [lo, hi] needs lo > 0, got {a!r}")
        if kind == "int":
            if not all(float(x).is_integer() for x in a):
                raise bad(f"int = [lo, hi] needs integers, got {a!r}")
            check_values([int(lo), int(hi)])
            return Dist("int", (int(lo), int(hi)))
        if chk.integer:
            raise bad(f"must draw {chk.expect}: use a list, {{choice = [...]}} or {{int = [lo, hi]}}, got {v!r}")
        check_values([lo, hi])
        return Dist(kind, (lo, hi))
    if isinstance(v, list):
        if not v:
            raise bad(f"must be {DIST_FORMS}; got an empty list")
        check_values(v)
        return Dist("choice", tuple(v))
    check_values([v])
    return Dist("const", (v,))


# ----------------------------------------------------------------------------------------
# the spec
# ----------------------------------------------------------------------------------------
class _Tab:
    """A TOML table with its file and dotted path for error messages; flags unknown keys."""

    def __init__(self, source: str, path: str, data: Any):
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: [{path}] must be a table, got {data!r}")
        self.source, self.path, self.data, self.used = source, path, data, set()

    def where(self, key: str) -> str:
        return f"{self.source}: key '{self.path}.{key}'" if self.path else f"{self.source}: key '{key}'"

    def get(self, key: str, default: Any = None) -> Any:
        self.used.add(key)
        return self.data.get(key, default)

    def sub(self, key: str) -> _Tab:
        self.used.add(key)
        return _Tab(self.source, f"{self.path}.{key}" if self.path else key, self.data.get(key))

    def finish(self, allowed: Iterable[str] = ()) -> None:
        allowed = set(allowed) | self.used
        for k in self.data:
            if k not in allowed:
                raise ConfigError(f"{self.where(k)} is unknown (expected one of {sorted(allowed)})")


@dataclass(frozen=True)
class CampaignSpec:
    source: str
    name: str
    scenario_path: str
    scenario_raw: dict[str, Any]
    episodes: int
    seed: int
    controllers: tuple[str, ...]
    duration: float
    max_attempts: int
    success: dict[str, float]
    plant: Dist
    noise_seed: Dist
    noise_std: Dist | None
    fault: dict[str, Dist] | None  # None: the scenario's own faults
    fault_template: dict[str, Any] | None  # the scenario's expression fault (for type "expression")
    params: dict[str, tuple[str, Dist]]  # name -> ("abs" | "scale", dist)
    nominal_params: dict[str, float] = field(default_factory=dict)
    # the scenario's trajectory as resolved once (a planned one becomes its sampled points, so an
    # episode does not re-plan: the episode loop only uses the times and points)
    trajectory: dict[str, Any] | None = None

    def with_episodes(self, n: int) -> CampaignSpec:
        if n < 1:
            raise ConfigError(f"--episodes must be >= 1, got {n}")
        return dataclasses.replace(self, episodes=int(n))

    def with_controllers(self, names: list[str]) -> CampaignSpec:
        return dataclasses.replace(self, controllers=tuple(names))

    def with_duration(self, duration: float) -> CampaignSpec:
        return dataclasses.replace(self, duration=float(duration))

    def digest_doc(self) -> dict[str, Any]:
        """Everything that decides an episode's outcome (not the count, bounds or retries)."""
        return {
            "scenario": self.scenario_raw,
            "seed": self.seed,
            "controllers": list(self.controllers),
            "duration": self.duration,
            "plant": self.plant.to_json(),
            "noise_seed": self.noise_seed.to_json(),
            "noise_std": None if self.noise_std is None else self.noise_std.to_json(),
            "fault": None if self.fault is None else {k: d.to_json() for k, d in self.fault.items()},
            "params": {k: [m, d.to_json()] for k, (m, d) in self.params.items()},
        }

    @property
    def digest(self) -> str:
        text = json.dumps(self.digest_doc(), sort_keys=True, default=_json_default)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def doc(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "source": self.source,
            "scenario": self.scenario_path,
            "episodes": self.episodes,
            "max_attempts": self.max_attempts,
            "success": self.success,
            "digest": self.digest,
            **self.digest_doc(),
        }


def _json_default(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return str(o)
    if isinstance(o, (np.integer, np.floating)):
        return o.item()
    raise TypeError(f"not JSON serialisable: {o!r}")


def load_campaign(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign spec; errors name the file, the key and what was expected."""
    path = Path(path)
    data = read_toml(path, "campaign spec")
    return parse_campaign(data, str(path), base_dir=path.resolve().parent)


def parse_campaign(
    data: dict[str, Any], source: str = "<campaign>", base_dir: str | Path | None = None
) -> CampaignSpec:
    from deltaftc.model.robot import load_params
    from deltaftc.resources import PARAMS_FILE
    from deltaftc.scenario.scenario import DEFAULT_SCENARIO, load_scenario

    base = Path(base_dir) if base_dir is not None else Path.cwd()
    top = _Tab(source, "", data)
    c = top.sub("campaign")
    if "campaign" not in data:
        raise ConfigError(f"{source}: missing table [campaign] (expected name, episodes, seed, ...)")
    name = c.get("name")
    if not (isinstance(name, str) and name and all(ch.isalnum() or ch in "-_." for ch in name)):
        raise ConfigError(
            f"{c.where('name')} must be a non-empty name of letters, digits, '-', '_' or '.', got {name!r}"
        )
    scen = c.get("scenario")
    if scen is None:
        spath = DEFAULT_SCENARIO
    elif isinstance(scen, str) and scen:
        spath = Path(scen) if Path(scen).is_absolute() else base / scen
        if not spath.exists() and (SPEC_DIR / scen).exists():
            spath = SPEC_DIR / scen
    else:
        raise ConfigError(
            f"{c.where('scenario')} must be a path to a scenario TOML (relative to the spec), got {scen!r}"
        )
    try:
        sc = load_scenario(spath)
    except ConfigError as exc:
        raise ConfigError(f"{c.where('scenario')}: {exc}") from None
    episodes = c.get("episodes")
    if not (isinstance(episodes, int) and not isinstance(episodes, bool) and 1 <= episodes <= 10_000_000):
        raise ConfigError(f"{c.where('episodes')} must be an integer >= 1, got {episodes!r}")
    seed = c.get("seed", 0)
    if not (isinstance(seed, int) and not isinstance(seed, bool) and 0 <= seed < 2**63):
        raise ConfigError(f"{c.where('seed')} must be an integer >= 0, got {seed!r}")
    ctrls = c.get("controllers", [s.name for s in sc.controllers])
    if not (isinstance(ctrls, list) and ctrls and all(isinstance(x, str) for x in ctrls)) or len(set(ctrls)) != len(
        ctrls
    ):
        raise ConfigError(
            f"{c.where('controllers')} must be a non-empty list of distinct controller names, got {ctrls!r}"
        )
    try:
        sc.with_controllers(ctrls)
    except ConfigError as exc:
        raise ConfigError(f"{c.where('controllers')}: {str(exc).removeprefix('--controllers: ')}") from None
    duration = c.get("duration", sc.duration)
    if not (_isnum(duration) and sc.dt_control <= duration <= sc.duration):
        raise ConfigError(
            f"{c.where('duration')} must be a number of seconds in [{sc.dt_control:g}, {sc.duration:g}] "
            f"(the scenario's duration), got {duration!r}"
        )
    max_attempts = c.get("max_attempts", 3)
    if not (isinstance(max_attempts, int) and not isinstance(max_attempts, bool) and 1 <= max_attempts <= 100):
        raise ConfigError(f"{c.where('max_attempts')} must be an integer in [1, 100], got {max_attempts!r}")
    c.finish()

    st = top.sub("success")
    success: dict[str, float] = {}
    for k, v in st.data.items():
        st.used.add(k)
        if k not in SUCCESS_METRICS:
            raise ConfigError(f"{st.where(k)} is not a metric (expected one of {list(SUCCESS_METRICS)})")
        if not (_isnum(v) and v >= 0):
            raise ConfigError(f"{st.where(k)} must be an upper bound >= 0 in the metric's unit, got {v!r}")
        success[k] = float(v)
    if not success:
        success = {"rms_error_after_fault": 0.002}

    dr = top.sub("draw")
    plant = _parse_dist(
        dr.where("plant"),
        dr.get("plant", sc.plant),
        _Checker(f"one of {list(VARIANTS)}", lambda v: v in VARIANTS, numeric=False),
    )
    noise_seed = _parse_dist(
        dr.where("noise_seed"),
        dr.get("noise_seed", {"int": [0, 2**32 - 1]}),
        _Checker(
            "an integer seed in [0, 2^32-1]",
            lambda v: isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2**32,
            integer=True,
        ),
    )
    noise_std = None
    if "encoder_noise_std" in dr.data:
        noise_std = _parse_dist(dr.where("encoder_noise_std"), dr.get("encoder_noise_std"), _num_range(0.0, 0.01, "m"))

    # plant parameters
    pt = dr.sub("params")
    nominal_p = load_params(PARAMS_FILE)
    nominal = {
        k: float(getattr(nominal_p if sec == "mass" else nominal_p.realistic, k))
        for k, (sec, _, _) in PARAM_KEYS.items()
    }
    params: dict[str, tuple[str, Dist]] = {}
    for k, v in pt.data.items():
        pt.used.add(k)
        base_key, mode = (k[: -len("_scale")], "scale") if k.endswith("_scale") else (k, "abs")
        if base_key not in PARAM_KEYS:
            raise ConfigError(
                f"{pt.where(k)} is unknown (expected one of {sorted(PARAM_KEYS)}, each as an absolute value or as "
                f"'<name>_scale', a factor on the nominal value of models/delta3p2us/params.toml)"
            )
        if base_key in params:
            raise ConfigError(f"{pt.where(k)}: '{base_key}' is given both absolute and as '{base_key}_scale'")
        _, lo, strict = PARAM_KEYS[base_key]
        if mode == "scale":
            chk = _num_range(0.0, 100.0, "(factor)", lo_strict=strict)
        else:
            chk = _num_range(
                lo, 1e3, "kg" if PARAM_KEYS[base_key][0] == "mass" or base_key == "payload" else "", lo_strict=strict
            )
        params[base_key] = (mode, _parse_dist(pt.where(k), v, chk))

    # faults
    ft = dr.sub("fault")
    template = next(
        (copy.deepcopy(f) for f in sc.raw.get("faults", {}).get("actuator", []) if f.get("type") == "expression"), None
    )
    first = (sc.raw.get("faults", {}).get("actuator") or [None])[0]
    fault: dict[str, Dist] | None = None
    if "fault" in dr.data:
        fault = {}
        types_chk = _Checker(f"one of {list(FAULT_TYPES)}", lambda v: v in FAULT_TYPES, numeric=False)
        if "type" not in ft.data:
            raise ConfigError(f"{ft.where('type')} is missing (expected {DIST_FORMS} of {list(FAULT_TYPES)})")
        fault["type"] = _parse_dist(ft.where("type"), ft.get("type"), types_chk)
        types = set(fault["type"].support())
        if "expression" in types and template is None:
            raise ConfigError(
                f"{ft.where('type')} can draw 'expression', but the scenario {spath} has no [[faults.actuator]] "
                f"of type 'expression' to scale"
            )
        for key, default in (
            ("onset", first.get("onset") if first else None),
            ("nu", first.get("nu", "inf") if first else None),
        ):
            v = ft.get(key, default)
            if v is None:
                raise ConfigError(f"{ft.where(key)} is missing and the scenario has no fault to take it from")
            if key == "onset":
                chk = _Checker(
                    f"an onset in [0, {duration:g}) s (the episode duration)", lambda x: _isnum(x) and 0 <= x < duration
                )
            else:
                chk = _Checker(
                    'a growth rate > 0 in 1/s or "inf" (abrupt)', lambda x: x == "inf" or (_isnum(x) and x > 0)
                )
            fault[key] = _parse_dist(ft.where(key), v, chk)
        fault["channel"] = _parse_dist(
            ft.where("channel"),
            ft.get("channel", [1, 2, 3]),
            _Checker("a channel 1, 2 or 3", lambda x: x in (1, 2, 3) and not isinstance(x, bool), integer=True),
        )
        magnitude = {
            "expression": ("scale", _num_range(-100.0, 100.0, "(factor on the scenario's expression)"), 1.0),
            "bias": ("bias", _num_range(-1e4, 1e4, "N"), None),
            "loss_of_effectiveness": ("k", _num_range(0.0, 1.0), None),
            "stuck": ("stuck", _num_range(-1e4, 1e4, "N"), None),
        }
        for ftype, (key, chk, default) in magnitude.items():
            if ftype in types:
                v = ft.get(key, default)
                if v is None:
                    raise ConfigError(f"{ft.where(key)} is missing: fault type '{ftype}' needs it ({chk.expect})")
                fault[key] = _parse_dist(ft.where(key), v, chk)
            elif key in ft.data:
                raise ConfigError(
                    f"{ft.where(key)} is given but fault type '{ftype}' is never drawn ({ft.where('type')})"
                )
        ft.finish()
    elif sc.faults.onset is not None and sc.faults.onset >= duration:
        raise ConfigError(
            f"{c.where('duration')}={duration:g} s ends before the scenario's fault onset {sc.faults.onset:g} s"
        )
    dr.finish()
    top.finish()

    return CampaignSpec(
        source=source,
        name=name,
        scenario_path=str(spath),
        scenario_raw=copy.deepcopy(sc.raw),
        episodes=int(episodes),
        seed=int(seed),
        controllers=tuple(ctrls),
        duration=float(duration),
        max_attempts=int(max_attempts),
        success=success,
        plant=plant,
        noise_seed=noise_seed,
        noise_std=noise_std,
        fault=fault,
        fault_template=template,
        params=params,
        nominal_params=nominal,
        trajectory=None
        if sc.raw.get("trajectory", {}).get("mode", "points") == "points"
        else {"mode": "points", "times": sc.traj_times.tolist(), "points": sc.traj_points.tolist()},
    )


# ----------------------------------------------------------------------------------------
# drawing episodes
# ----------------------------------------------------------------------------------------
def _rng(seed: int, index: int, quantity: str) -> np.random.Generator:
    """One independent stream per (campaign seed, episode, quantity): adding a draw moves no other."""
    return np.random.default_rng([seed, index, zlib.crc32(quantity.encode())])


def _draw(spec: CampaignSpec, index: int, quantity: str, dist: Dist) -> Any:
    return dist.sample(_rng(spec.seed, index, quantity))


def _fmt(x: float) -> str:
    return repr(float(x))


def draw_episode(spec: CampaignSpec, index: int) -> dict[str, Any]:
    """Episode `index`'s drawn parameters (flat, as in the results) and its scenario dict.

    Returns ``{"columns": {...}, "scenario": dict, "params": {...}}``.
    """
    raw = copy.deepcopy(spec.scenario_raw)
    if spec.trajectory is not None:
        raw["trajectory"] = copy.deepcopy(spec.trajectory)
    cols: dict[str, Any] = {}
    variant = _draw(spec, index, "plant", spec.plant)
    seed = int(_draw(spec, index, "noise_seed", spec.noise_seed))
    raw["scenario"]["plant"] = variant
    raw["scenario"]["seed"] = seed
    cols["plant"] = variant
    cols["seed"] = seed
    if spec.noise_std is not None:
        std = float(_draw(spec, index, "encoder_noise_std", spec.noise_std))
        raw.setdefault("sensors", {})["encoder_noise_std"] = std
    cols["encoder_noise_std"] = float(raw.get("sensors", {}).get("encoder_noise_std", 1e-5))

    if spec.fault is not None:
        F = spec.fault
        ftype = _draw(spec, index, "fault.type", F["type"])
        onset = float(_draw(spec, index, "fault.onset", F["onset"]))
        nu = _draw(spec, index, "fault.nu", F["nu"])
        nu = "inf" if nu == "inf" else float(nu)
        fd: dict[str, Any] = {"type": ftype, "onset": onset, "nu": nu}
        channel: int | None = None
        if ftype == "expression":
            assert spec.fault_template is not None
            mag = float(_draw(spec, index, "fault.scale", F["scale"]))
            tmpl = spec.fault_template
            fd["label"] = f"{tmpl.get('label', 'expression')} x{mag:.3g}"
            fd["expr"] = [e if e.strip() in ("", "0", "0.0") else f"({_fmt(mag)})*({e})" for e in tmpl["expr"]]
        else:
            channel = int(_draw(spec, index, "fault.channel", F["channel"]))
            fd["channel"] = channel
            key = {"bias": "bias", "loss_of_effectiveness": "k", "stuck": "stuck"}[ftype]
            mag = float(_draw(spec, index, f"fault.{key}", F[key]))
            fd["k" if ftype == "loss_of_effectiveness" else "value"] = mag
            fd["label"] = ftype
        raw.setdefault("faults", {})["actuator"] = [fd]
        cols.update(
            fault_type=ftype,
            fault_channel=channel,
            fault_onset=onset,
            fault_nu=math.inf if nu == "inf" else nu,
            fault_magnitude=mag,
        )
    else:
        fl = raw.get("faults", {}).get("actuator", [])
        f0 = fl[0] if fl else {}
        nu = f0.get("nu", "inf") if f0 else None
        cols.update(
            fault_type=f0.get("type"),
            fault_channel=f0.get("channel"),
            fault_onset=f0.get("onset"),
            fault_nu=None if nu is None else (math.inf if nu == "inf" else float(nu)),
            fault_magnitude=f0.get("value", f0.get("k", 1.0 if f0.get("type") == "expression" else None)),
        )

    params: dict[str, float] = {}
    for name, (mode, dist) in spec.params.items():
        x = float(_draw(spec, index, f"params.{name}", dist))
        params[name] = x * spec.nominal_params[name] if mode == "scale" else x
    for name in spec.params:
        cols[f"param_{name}"] = params[name]
    return {"columns": cols, "scenario": raw, "params": params}


def episode_payloads(
    spec: CampaignSpec, indices: Iterable[int], hook: dict[str, Any] | None = None
) -> list[dict[str, Any]]:
    """The self-contained work items (plain, picklable dicts), validated here, before any work starts."""
    from deltaftc.model.robot import DeltaRobot
    from deltaftc.scenario.scenario import parse_scenario

    robot = DeltaRobot.default()
    out = []
    for i in indices:
        d = draw_episode(spec, i)
        src = f"{spec.scenario_path} (campaign {spec.source}, episode {i})"
        # The trajectory is the same in every episode and was checked with the spec: validate the
        # drawn parts against its end points only (a 176-point workspace check per episode is slow).
        check = dict(d["scenario"])
        tr = check.get("trajectory", {})
        if tr.get("mode", "points") == "points" and len(tr.get("times", [])) > 2:
            check["trajectory"] = {
                **tr,
                "times": [tr["times"][0], tr["times"][-1]],
                "points": [tr["points"][0], tr["points"][-1]],
            }
        try:
            parse_scenario(check, src, robot)
        except ConfigError as exc:
            raise ConfigError(f"{spec.source}: episode {i}: the drawn parameters are rejected: {exc}") from None
        out.append(
            {
                "index": int(i),
                "campaign": spec.name,
                "source": src,
                "scenario": d["scenario"],
                "controllers": list(spec.controllers),
                "duration": spec.duration,
                "params": d["params"],
                "columns": d["columns"],
                "hook": hook,
            }
        )
    return out


# ----------------------------------------------------------------------------------------
# the worker side: one episode (all controllers)
# ----------------------------------------------------------------------------------------
_CACHE: dict[str, Any] = {}


def _robot():
    from deltaftc.model.robot import DeltaRobot

    if "robot" not in _CACHE:
        _CACHE["robot"] = DeltaRobot.default()
    return _CACHE["robot"]


def _model(variant: str, params: dict[str, float]):
    """The MuJoCo model of `variant` with perturbed parameters (cached per process)."""
    from deltaftc.resources import MODEL_DIR
    from deltaftc.sim import mjcf
    from deltaftc.sim.plant import load_model

    key = json.dumps([variant, sorted(params.items())])
    models = _CACHE.setdefault("models", {})
    if key in models:
        return models[key]
    if len(models) > 8:
        models.clear()
    if not params:
        model = load_model(variant)
    else:
        robot = _robot()
        P = robot.params
        mass = {k: v for k, v in params.items() if PARAM_KEYS[k][0] == "mass"}
        real = {k: v for k, v in params.items() if PARAM_KEYS[k][0] == "realistic"}
        P = dataclasses.replace(P, **mass, realistic=dataclasses.replace(P.realistic, **real))
        from deltaftc.model.robot import DeltaRobot

        probot = DeltaRobot(P)
        xml = mjcf.build_robot_xml(probot, variant, meshdir=str(MODEL_DIR / "assets"))
        with tempfile.TemporaryDirectory(prefix="deltaftc-campaign-") as tmp:
            d = Path(tmp)
            (d / f"delta_{variant}.xml").write_text(xml)
            (d / f"scene_{variant}.xml").write_text(mjcf.build_scene_xml(probot, variant))
            model = load_model(variant, d)  # applies mjcf.INVWEIGHT_SCALE like the shipped plant
    models[key] = model
    return model


def _reference(sc, robot):
    from deltaftc.scenario.trajectory import Trajectory

    n = int(round(sc.duration / sc.dt_control))
    key = json.dumps([sc.traj_times.tolist(), sc.traj_points.tolist(), n, sc.dt_control])
    refs = _CACHE.setdefault("refs", {})
    if key not in refs:
        if len(refs) > 8:
            refs.clear()
        refs[key] = Trajectory(sc.traj_times, sc.traj_points).reference(robot, np.arange(n) * sc.dt_control)
    return refs[key]


def _apply_hook(p: dict[str, Any]) -> None:
    """Test hooks (only from the DELTAFTC_CAMPAIGN_TEST_HOOK env var of the driver)."""
    h = p.get("hook")
    if not h:
        return
    i = p["index"]
    if h.get("sleep"):
        time.sleep(float(h["sleep"]))
    die = i in h.get("crash_always", [])
    if i in h.get("crash_once", []):
        marker = Path(h["marker_dir"]) / f"crashed-{i}"
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            os.close(fd)
            die = True
        except FileExistsError:
            pass
    if die:
        if h.get("how", "exit") == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        os._exit(3)


def _setup_episode(p: dict[str, Any], robot: Any) -> tuple[Any, Any, Any]:
    """A payload's scenario (its controllers and duration), reference and MjModel; may raise."""
    from deltaftc.scenario.scenario import parse_scenario

    sc = parse_scenario(p["scenario"], p["source"], robot)
    sc = dataclasses.replace(sc.with_controllers(p["controllers"]), duration=float(p["duration"]))
    return sc, _reference(sc, robot), _model(sc.plant, p["params"])


def _setup_failed(p: dict[str, Any], exc: Exception) -> list[dict[str, Any]]:
    reason = f"episode set-up failed: {type(exc).__name__}: {exc}"
    return [_fail_row(c, "error", reason) for c in p["controllers"]]


def _episode_row(sc: Any, cspec: Any, robot: Any, ref: Any, model: Any) -> dict[str, Any]:
    """Run one controller through one episode and return its results row; never raises."""
    import warnings

    from deltaftc.engine.episode import run_episode
    from deltaftc.sim.plant import Plant

    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # overflow in a diverging loop is a result
            r = run_episode(sc, cspec, seed=sc.seed, robot=robot, reference=ref, plant=Plant(sc.plant, model=model))
            return _result_row(cspec.name, r)
    except Exception as exc:  # noqa: BLE001
        row = _fail_row(cspec.name, "error", f"{type(exc).__name__}: {exc}")
        row["wall_time_s"] = time.perf_counter() - t0
        return row


def run_payload(p: dict[str, Any]) -> dict[str, Any]:
    """Run one episode (every controller of the campaign); never raises."""
    _apply_hook(p)
    worker = f"{socket.gethostname()}:{os.getpid()}"
    try:
        robot = _robot()
        sc, ref, model = _setup_episode(p, robot)
    except Exception as exc:  # noqa: BLE001 - recorded, the campaign goes on
        return {"index": p["index"], "worker": worker, "rows": _setup_failed(p, exc)}
    rows = [_episode_row(sc, cspec, robot, ref, model) for cspec in sc.controllers]
    return {"index": p["index"], "worker": worker, "rows": rows}


def _result_row(controller: str, r: Any) -> dict[str, Any]:
    """One results row of an EpisodeResult: its metrics, faulty channels and wall time."""
    from deltaftc.analysis.metrics import episode_metrics

    return {
        "controller": controller,
        **episode_metrics(r),
        "faulty_channels": list(r.faulty_channels),
        "wall_time_s": r.wall_time,
    }


def _fail_row(controller: str, status: str, reason: str) -> dict[str, Any]:
    return {"controller": controller, "status": status, "reason": reason}


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """A worker's unit of work: one payload (`run_payload`) or a batch of them (`run_payload_batch`)."""
    if "batch" in task:
        return run_payload_batch(task)
    return run_payload(task)


def batch_tasks(payloads: list[dict[str, Any]], batch: int, workers: int) -> list[dict[str, Any]]:
    """Group consecutive payloads into batch tasks of at most `batch` episodes (fewer when that
    keeps every worker busy); batch <= 1 returns the payloads unchanged."""
    if batch <= 1 or not payloads:
        return payloads
    from deltaftc.engine.batch import default_threads

    size = max(1, min(batch, math.ceil(len(payloads) / max(1, workers))))
    threads = max(1, default_threads() // max(1, workers))  # the workers share the cores
    return [
        {"index": payloads[i]["index"], "batch": payloads[i : i + size], "threads": threads}
        for i in range(0, len(payloads), size)
    ]


def run_payload_batch(task: dict[str, Any]) -> dict[str, Any]:
    """Run a batch task: its episodes run together per controller by `deltaftc.engine.batch.run_batch`,
    which returns what `run_payload` would, bit for bit (only ``wall_time_s`` differs: the batch's
    wall time divided by its size).  Episodes whose set-up fails get their error rows; a group
    that batch mode cannot run (`BatchUnsupportedError`) or that raises runs one episode at a
    time, as `run_payload` does.  Never raises."""
    import warnings

    from deltaftc.engine.batch import run_batch
    from deltaftc.sim.plant import Plant

    payloads = task["batch"]
    for p in payloads:
        _apply_hook(p)
    worker = f"{socket.gethostname()}:{os.getpid()}"
    rows: dict[int, list[dict[str, Any]]] = {}
    ready: list[tuple[dict[str, Any], Any, Any, Any]] = []  # (payload, scenario, reference, model)
    robot = None
    for p in payloads:
        try:
            robot = _robot()
            ready.append((p, *_setup_episode(p, robot)))
            rows[p["index"]] = []
        except Exception as exc:  # noqa: BLE001 - recorded, the campaign goes on
            rows[p["index"]] = _setup_failed(p, exc)
    # groups that batch mode runs together: same reference, same controllers
    groups: dict[Any, list[tuple[dict[str, Any], Any, Any, Any]]] = {}
    for item in ready:
        _, sc, ref, _ = item
        groups.setdefault((id(ref), tuple(c.name for c in sc.controllers)), []).append(item)

    for items in groups.values():
        sc0 = items[0][1]
        for j, cspec in enumerate(sc0.controllers):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # overflow in a diverging loop is a result
                try:
                    res = run_batch(
                        sc0,
                        cspec,
                        [sc.seed for _, sc, _, _ in items],
                        scenarios=[sc for _, sc, _, _ in items],
                        plants=[Plant(sc.plant, model=model) for _, sc, _, model in items],
                        robot=robot,
                        reference=items[0][2],
                        threads=task.get("threads"),
                    )
                except Exception:  # noqa: BLE001 - BatchUnsupportedError or a failure: one at a time
                    res = None
                for b, (p, sc, ref, model) in enumerate(items):
                    cs = sc.controllers[j]
                    if res is None:
                        row = _episode_row(sc, cs, robot, ref, model)
                    else:
                        r = res[b]
                        try:
                            row = _result_row(cs.name, r)
                        except Exception as exc:  # noqa: BLE001
                            row = _fail_row(cs.name, "error", f"{type(exc).__name__}: {exc}")
                            row["wall_time_s"] = r.wall_time
                    rows[p["index"]].append(row)
    return {
        "index": task["index"],
        "worker": worker,
        "results": [{"index": p["index"], "worker": worker, "rows": rows[p["index"]]} for p in payloads],
    }


def batch_unsupported_reason(payloads: list[dict[str, Any]]) -> str | None:
    """Why batch mode cannot run the campaign's (first) episode, or None."""
    from deltaftc.engine.batch import BatchUnsupportedError, check_supported
    from deltaftc.scenario.scenario import parse_scenario

    if not payloads:
        return None
    p = payloads[0]
    try:
        sc = parse_scenario(p["scenario"], p["source"], _robot()).with_controllers(p["controllers"])
        for cspec in sc.controllers:
            check_supported(sc, cspec)
    except BatchUnsupportedError as exc:
        return str(exc)
    except Exception:  # noqa: BLE001 - the episode itself will report its error
        return None
    return None


# ----------------------------------------------------------------------------------------
# engines
# ----------------------------------------------------------------------------------------
def _worker_main(conn) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's to handle
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        out = run_task(task)
        try:
            conn.send(out)
        except OSError:
            return


def _mp_context():
    import multiprocessing as mp

    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        try:
            ctx.set_forkserver_preload(
                [
                    "deltaftc.campaign.campaign",
                    "deltaftc.engine.episode",
                    "deltaftc.analysis.metrics",
                    "deltaftc.engine._forkserver",
                ]
            )
        except Exception:  # noqa: BLE001 - preloading only saves start-up time
            pass
        return ctx
    return mp.get_context("spawn")


class _Worker:
    def __init__(self, ctx):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child,), daemon=True, name="deltaftc-campaign-worker")
        self.proc.start()
        child.close()
        self.task: dict[str, Any] | None = None

    def stop(self, kill: bool = False) -> None:
        if self.proc.is_alive():
            if kill:
                self.proc.kill()
            else:
                try:
                    self.conn.send(None)
                except OSError:
                    pass
        self.proc.join(timeout=10 if not kill else 5)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


def run_local(
    payloads: list[dict[str, Any]],
    workers: int,
    max_attempts: int,
    on_result: Callable[[dict[str, Any], dict[str, Any], int], None],
    on_crash: Callable[[dict[str, Any], str, int], None],
) -> None:
    """Worker processes (forkserver or spawn), one episode in flight per worker, so a dead worker
    is charged to exactly the episode it was running; it is replaced and the episode re-queued."""
    from multiprocessing.connection import wait

    if not payloads:
        return
    ctx = _mp_context()
    queue = deque(payloads)
    attempts: dict[int, int] = {}
    pool = [_Worker(ctx) for _ in range(max(1, min(workers, len(payloads))))]
    interrupted = False
    try:
        while queue or any(w.task is not None for w in pool):
            for w in pool:
                if w.task is None and queue:
                    w.task = queue.popleft()
                    attempts[w.task["index"]] = attempts.get(w.task["index"], 0) + 1
                    try:
                        w.conn.send(w.task)
                    except OSError:
                        pass  # the worker is dead: its sentinel says so below
            busy = [w for w in pool if w.task is not None]
            ready = wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=5.0)
            for w in busy:
                if w.conn not in ready and w.proc.sentinel not in ready:
                    continue
                task = w.task
                assert task is not None
                msg, eof = None, False
                try:
                    if w.conn.poll():
                        msg = w.conn.recv()
                except (EOFError, OSError):
                    eof = True
                if msg is not None:
                    w.task = None
                    on_result(task, msg, attempts[task["index"]])
                    continue
                if not eof and w.proc.sentinel not in ready:
                    continue
                w.proc.join(timeout=10)
                code = w.proc.exitcode
                w.task = None
                w.stop(kill=True)
                pool[pool.index(w)] = _Worker(ctx)
                n = attempts[task["index"]]
                if n >= max_attempts:
                    on_crash(
                        task, f"worker process died {n} times while running this episode (last exit code {code})", n
                    )
                else:
                    queue.appendleft(task)
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        for w in pool:
            w.stop(kill=interrupted or w.task is not None)


def run_dask(
    payloads: list[dict[str, Any]],
    scheduler: str | None,
    client: Any,
    workers: int,
    max_attempts: int,
    key_prefix: str,
    on_result: Callable[[dict[str, Any], dict[str, Any], int], None],
    on_crash: Callable[[dict[str, Any], str, int], None],
) -> None:
    """Dask distributed: `scheduler` is a scheduler address (tcp://HOST:PORT) or "local" (a
    LocalCluster of `workers` processes); or pass a connected `client`.  The scheduler re-runs a
    task whose worker died; after its allowed failures (KilledWorker) the episode is ``crashed``."""
    try:
        import distributed
        from distributed import as_completed
    except ImportError:
        raise ConfigError("--scheduler: Dask distributed is not installed (pip install 'dask[distributed]')") from None
    try:
        from distributed.scheduler import KilledWorker
    except ImportError:  # pragma: no cover
        from distributed import KilledWorker  # type: ignore[no-redef]

    if not payloads:
        return
    own_client = own_cluster = None
    if client is None:
        try:
            if scheduler == "local":
                own_cluster = distributed.LocalCluster(
                    n_workers=max(1, workers), threads_per_worker=1, processes=True, dashboard_address=None
                )
                own_client = client = distributed.Client(own_cluster)
            else:
                own_client = client = distributed.Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"--scheduler {scheduler}: cannot connect to the Dask scheduler ({exc})") from None
    attempts: dict[int, int] = {}
    futures: dict[str, tuple[Any, dict[str, Any]]] = {}
    ac = as_completed()

    def submit(p: dict[str, Any]) -> None:
        i = p["index"]
        attempts[i] = attempts.get(i, 0) + 1
        f = client.submit(run_task, p, key=f"{key_prefix}-ep{i}-try{attempts[i]}", pure=False, retries=0)
        futures[f.key] = (f, p)
        ac.add(f)

    try:
        for p in payloads:
            submit(p)
        for f in ac:
            _, p = futures.pop(f.key)
            try:
                msg = f.result()
            except KilledWorker as exc:
                on_crash(p, f"dask: the workers running this episode died ({exc})", attempts[p["index"]])
                continue
            except Exception as exc:  # noqa: BLE001 - lost connection, worker-side import error, ...
                if attempts[p["index"]] >= max_attempts:
                    on_crash(p, f"dask: {type(exc).__name__}: {exc}", attempts[p["index"]])
                else:
                    submit(p)
                continue
            finally:
                f.release()
            on_result(p, msg, attempts[p["index"]])
    finally:
        if futures:
            try:
                client.cancel([f for f, _ in futures.values()])
            except Exception:  # noqa: BLE001 - the client may be gone already
                pass
        if own_client is not None:
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()


# ----------------------------------------------------------------------------------------
# results store
# ----------------------------------------------------------------------------------------
_INT_COLS = {"episode", "attempts", "seed", "fault_channel", "false_alarms"}
_LIST_COLS = {"faulty_channels", "isolated_channels"}
_STR_COLS = {"campaign", "controller", "status", "reason", "plant", "fault_type", "worker"}
_BOOL_COLS = {"success"}
NONDETERMINISTIC = ("wall_time_s", "worker", "attempts")  # columns that vary between identical runs


def _cell_kind(v: Any) -> str | None:
    if v is None:
        return None
    if isinstance(v, (bool, np.bool_)):
        return "bool"
    if isinstance(v, (int, np.integer)):
        return "int"
    if isinstance(v, (float, np.floating)):
        return "float"
    if isinstance(v, str):
        return "str"
    if isinstance(v, (list, tuple)) and all(
        isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_)) for x in v
    ):
        return "numlist"
    return "json"


def _column_kind(key: str, values: list[Any]) -> str:
    """The storage kind of one column; nested values (dicts, lists of dicts) are stored as JSON text."""
    if key in _INT_COLS:
        return "int"
    if key in _LIST_COLS:
        return "intlist"
    if key in _STR_COLS:
        return "str"
    if key in _BOOL_COLS:
        return "bool"
    kinds = {_cell_kind(v) for v in values} - {None}
    if not kinds:
        return "float"
    if len(kinds) == 1:
        return kinds.pop()
    if kinds <= {"int", "float"}:
        return "float"
    return "json"


def rows_table(rows: list[dict[str, Any]]):
    """A pyarrow table of result rows (columns in first-seen order; JSON columns named in the metadata)."""
    import pyarrow as pa

    keys: list[str] = []
    for r in rows:
        for k in r:
            if k not in keys:
                keys.append(k)
    types = {
        "int": pa.int64(),
        "float": pa.float64(),
        "str": pa.string(),
        "bool": pa.bool_(),
        "intlist": pa.list_(pa.int64()),
        "numlist": pa.list_(pa.float64()),
        "json": pa.string(),
    }
    conv: dict[str, Callable[[Any], Any]] = {
        "int": int,
        "float": float,
        "str": str,
        "bool": bool,
        "intlist": lambda v: [int(x) for x in v],
        "numlist": lambda v: [float(x) for x in v],
        "json": lambda v: json.dumps(v, default=_json_default),
    }
    arrays, fields, json_cols = [], [], []
    for k in keys:
        vals = [r.get(k) for r in rows]
        kind = _column_kind(k, vals)
        if kind == "json":
            json_cols.append(k)
        f = conv[kind]
        arrays.append(pa.array([None if v is None else f(v) for v in vals], type=types[kind]))
        fields.append(pa.field(k, types[kind]))
    meta = {b"deltaftc.json_columns": json.dumps(json_cols).encode()}
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))


class ResultStore:
    """Part files in DIR/parts (one per episode, atomic rename) and the consolidated table."""

    def __init__(self, out: Path):
        self.out = Path(out)
        self.parts = self.out / "parts"

    def part_path(self, index: int) -> Path:
        return self.parts / f"episode-{index:06d}.parquet"

    def done(self) -> set[int]:
        import pyarrow.parquet as pq

        out = set()
        if not self.parts.is_dir():
            return out
        for p in self.parts.glob("episode-*.parquet"):
            try:
                i = int(p.stem.split("-")[1])
                pq.read_metadata(p)
            except Exception:  # noqa: BLE001 - a torn part: run the episode again
                p.unlink(missing_ok=True)
                continue
            out.add(i)
        return out

    def write_part(self, index: int, rows: list[dict[str, Any]]) -> None:
        import pyarrow.parquet as pq

        self.parts.mkdir(parents=True, exist_ok=True)
        final = self.part_path(index)
        if final.exists():  # a late duplicate (e.g. a task that Dask ran twice): the first one stays
            return
        tmp = self.parts / f".{final.name}.tmp-{os.getpid()}"
        pq.write_table(rows_table(rows), tmp)
        os.replace(tmp, final)

    def read_rows(self, episodes: int | None = None) -> list[dict[str, Any]]:
        """Rows of every part (of episodes < `episodes`), JSON columns decoded."""
        import pyarrow.parquet as pq

        files = sorted(self.parts.glob("episode-*.parquet"))
        if episodes is not None:
            files = [f for f in files if int(f.stem.split("-")[1]) < episodes]
        rows: list[dict[str, Any]] = []
        for f in files:
            t = pq.read_table(f)
            rows += _decode_json(t, t.to_pylist())
        return rows

    def clean_tmp(self) -> None:
        if self.parts.is_dir():
            for p in self.parts.glob(".episode-*.tmp-*"):
                p.unlink(missing_ok=True)


def read_results(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a results.parquet (or of a campaign directory) as dicts."""
    import pyarrow.parquet as pq

    path = Path(path)
    if path.is_dir():
        path = path / "results.parquet"
    if not path.exists():
        raise ConfigError(f"{path}: no campaign results here")
    table = pq.read_table(path)
    return _decode_json(table, table.to_pylist())


def _decode_json(table, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    meta = table.schema.metadata or {}
    cols = json.loads(meta.get(b"deltaftc.json_columns", b"[]"))
    for r in rows:
        for k in cols:
            if isinstance(r.get(k), str):
                r[k] = json.loads(r[k])
    return rows


# ----------------------------------------------------------------------------------------
# summary and figures
# ----------------------------------------------------------------------------------------
def _success(row: dict[str, Any], bounds: dict[str, float]) -> bool:
    if row.get("status") != "ok":
        return False
    for k, b in bounds.items():
        v = row.get(k)
        if v is None or not (float(v) <= b):
            return False
    return True


def _q(vals: list[float], q: float) -> float | None:
    return float(np.percentile(vals, q)) if vals else None


def _stats(vals: list[float]) -> dict[str, Any]:
    return {
        "n": len(vals),
        "median": _q(vals, 50),
        "p95": _q(vals, 95),
        "mean": float(np.mean(vals)) if vals else None,
        "min": float(np.min(vals)) if vals else None,
        "max": float(np.max(vals)) if vals else None,
    }


def _rate(num: int, den: int) -> float | None:
    return num / den if den else None


def _group_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rows)
    status = {s: sum(r["status"] == s for r in rows) for s in STATUSES}
    ok = [r for r in rows if r["status"] == "ok"]
    ran = [r for r in rows if r["status"] in ("ok", "diverged")]
    faulty = [r for r in ran if r.get("fault_onset") is not None]
    detected = [r for r in faulty if r.get("detection_delay") is not None]
    iso_exact = sum(set(r.get("isolated_channels") or []) == set(r.get("faulty_channels") or []) for r in detected)
    iso_cont = sum(set(r.get("faulty_channels") or []) <= set(r.get("isolated_channels") or []) for r in detected)
    d: dict[str, Any] = {
        "episodes": n,
        **status,
        "success": sum(bool(r.get("success")) for r in rows),
        "success_rate": _rate(sum(bool(r.get("success")) for r in rows), n),
    }
    for k in (*CRITERIA, "rms_error_after_fault"):
        d[k] = _stats([float(r[k]) for r in ok if r.get(k) is not None])
    d["detection_rate"] = _rate(len(detected), len(faulty))
    d["false_alarm_rate"] = _rate(sum((r.get("false_alarms") or 0) > 0 for r in ran), len(ran))
    d["isolation_exact"] = _rate(iso_exact, len(detected))
    d["isolation_contains"] = _rate(iso_cont, len(detected))
    d["detection_delay"] = _stats([float(r["detection_delay"]) for r in detected])
    return d


def summarize(rows: list[dict[str, Any]], spec: CampaignSpec) -> dict[str, Any]:
    ctrls = [c for c in spec.controllers if any(r["controller"] == c for r in rows)]
    by_c = {c: [r for r in rows if r["controller"] == c] for c in ctrls}
    types = sorted({r.get("fault_type") for r in rows if r.get("fault_type") is not None})
    return {
        "campaign": spec.name,
        "source": spec.source,
        "scenario": spec.scenario_path,
        "digest": spec.digest,
        "episodes": len({r["episode"] for r in rows}),
        "duration_s": spec.duration,
        "success_bounds": spec.success,
        "definitions": {
            "success": "status ok and every [success] metric <= its bound",
            "criteria": "ITAE/ITASE/IASE/rms quantiles over episodes with status ok",
            "detection_rate": "detected (first true alarm after onset) / episodes that ran (ok or diverged)",
            "false_alarm_rate": "episodes with an alarm before the onset / episodes that ran",
            "isolation_exact": "isolated channels == faulty channels, over detected episodes",
            "isolation_contains": "faulty channels within the isolated ones, over detected episodes",
            "detection_delay": "s, over detected episodes",
        },
        "controllers": {c: _group_summary(rs) for c, rs in by_c.items()},
        "by_fault_type": {
            c: {t: _group_summary([r for r in rs if r.get("fault_type") == t]) for t in types} for c, rs in by_c.items()
        },
    }


def _f(v: Any, fmt: str) -> str:
    if v is None:
        return "-"
    if fmt == "%":
        return f"{100 * v:.0f}%"
    if fmt == "mm":
        return f"{v * 1e3:.2f}"
    if fmt == "ms":
        return f"{v * 1e3:.0f}"
    return format(v, fmt)


def summary_table(doc: dict[str, Any]) -> str:
    """Markdown table: one row per controller."""
    head = [
        "controller",
        "eps",
        "success",
        "ITAE med",
        "ITAE p95",
        "ITASE med",
        "ITASE p95",
        "IASE med",
        "IASE p95",
        "RMS post med [mm]",
        "RMS post p95 [mm]",
        "detect",
        "false al.",
        "iso exact",
        "iso contains",
        "delay med [ms]",
        "delay p95 [ms]",
        "diverged",
        "error",
        "crashed",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for c, s in doc["controllers"].items():
        cells = [
            c,
            str(s["episodes"]),
            _f(s["success_rate"], "%"),
            _f(s["ITAE"]["median"], ".3e"),
            _f(s["ITAE"]["p95"], ".3e"),
            _f(s["ITASE"]["median"], ".3e"),
            _f(s["ITASE"]["p95"], ".3e"),
            _f(s["IASE"]["median"], ".3e"),
            _f(s["IASE"]["p95"], ".3e"),
            _f(s["rms_error_after_fault"]["median"], "mm"),
            _f(s["rms_error_after_fault"]["p95"], "mm"),
            _f(s["detection_rate"], "%"),
            _f(s["false_alarm_rate"], "%"),
            _f(s["isolation_exact"], "%"),
            _f(s["isolation_contains"], "%"),
            _f(s["detection_delay"]["median"], "ms"),
            _f(s["detection_delay"]["p95"], "ms"),
            str(s["diverged"]),
            str(s["error"]),
            str(s["crashed"]),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summary_markdown(doc: dict[str, Any], figures: list[Path] | None = None) -> str:
    b = ", ".join(f"{k} <= {v:g}" for k, v in doc["success_bounds"].items())
    out = [
        f"# Campaign `{doc['campaign']}`",
        "",
        f"{doc['episodes']} episodes of {doc['duration_s']:g} s from `{doc['scenario']}` (spec `{doc['source']}`, "
        f"digest `{doc['digest']}`).  Success: status ok and {b}.",
        "",
        summary_table(doc),
        "",
        "Criteria quantiles over episodes with status ok; detection over episodes that ran (ok or diverged); "
        "isolation over detected episodes.",
    ]
    bt = doc.get("by_fault_type") or {}
    types = sorted({t for d in bt.values() for t in d})
    if types:
        out += ["", "## Success rate by fault type", ""]
        out.append("| controller | " + " | ".join(types) + " |")
        out.append("|---|" + "|".join("---" for _ in types) + "|")
        for c, d in bt.items():
            cells = [f"{_f(d[t]['success_rate'], '%')} ({d[t]['episodes']})" if t in d else "-" for t in types]
            out.append(f"| {c} | " + " | ".join(cells) + " |")
    if figures:
        out += ["", "## Figures", ""]
        out += [f"![{p.stem}](figures/{p.name})" for p in figures]
    return "\n".join(out) + "\n"


def write_figures(rows: list[dict[str, Any]], doc: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    ctrls = list(doc["controllers"])
    paths = []

    fig, axes = plt.subplots(1, 4, figsize=(16, 4.2))
    for ax, (key, unit) in zip(
        axes, (("ITAE", "m s²"), ("ITASE", "m² s²"), ("IASE", "m² s"), ("rms_error_after_fault", "m")), strict=True
    ):
        data = [
            [float(r[key]) for r in rows if r["controller"] == c and r["status"] == "ok" and r.get(key) is not None]
            for c in ctrls
        ]
        labels = [f"{c}\n(n={len(d)})" for c, d in zip(ctrls, data, strict=True)]
        keep = [i for i, d in enumerate(data) if d]
        if keep:
            ax.boxplot([data[i] for i in keep], tick_labels=[labels[i] for i in keep], whis=(5, 95), showfliers=True)
            if all(min(data[i]) > 0 for i in keep):
                ax.set_yscale("log")
        if key == "rms_error_after_fault" and "rms_error_after_fault" in doc["success_bounds"]:
            ax.axhline(doc["success_bounds"][key], color="tab:red", ls="--", lw=1, label="success bound")
            ax.legend(loc="best", fontsize=8)
        ax.set_title(f"{key} [{unit}]" if key != "rms_error_after_fault" else f"RMS error after fault [{unit}]")
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(f"Campaign {doc['campaign']}: criteria per controller (episodes with status ok; whiskers 5-95 %)")
    fig.tight_layout()
    p = fig_dir / "criteria_box.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)

    fig, ax = plt.subplots(figsize=(7, 4.5))
    styles = ["-", "--", "-.", ":"]
    for j, c in enumerate(ctrls):
        rs = [
            r
            for r in rows
            if r["controller"] == c and r["status"] in ("ok", "diverged") and r.get("fault_onset") is not None
        ]
        d = np.sort([1e3 * float(r["detection_delay"]) for r in rs if r.get("detection_delay") is not None])
        if len(rs) and len(d):
            y = np.arange(1, len(d) + 1) / len(rs)
            ax.step(
                np.concatenate([[0.0], d]),
                np.concatenate([[0.0], y]),
                where="post",
                ls=styles[j % len(styles)],
                lw=max(1.0, 2.6 - 0.5 * j),  # the detector is shared: identical curves stay visible
                label=f"{c} ({100 * len(d) / len(rs):.0f}% detected)",
            )
    ax.set_xlabel("detection delay [ms]")
    ax.set_ylabel("fraction of episodes (undetected never reach 1)")
    ax.set_ylim(0, 1.02)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower right", fontsize=9)
    else:
        ax.text(0.5, 0.5, "no detection", ha="center", va="center", transform=ax.transAxes)
    ax.set_title(f"Campaign {doc['campaign']}: CDF of the detection delay")
    fig.tight_layout()
    p = fig_dir / "detection_delay_cdf.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)

    bt = doc.get("by_fault_type") or {}
    types = sorted({t for d in bt.values() for t in d})
    if types:
        fig, ax = plt.subplots(figsize=(8, 4.2))
        w = 0.8 / max(1, len(ctrls))
        x = np.arange(len(types))
        for j, c in enumerate(ctrls):
            vals = [100 * (bt[c][t]["success_rate"] or 0.0) if t in bt[c] else 0.0 for t in types]
            ax.bar(x + (j - (len(ctrls) - 1) / 2) * w, vals, w, label=c)
        ax.set_xticks(x, [f"{t}\n(n={bt[ctrls[0]][t]['episodes'] if t in bt[ctrls[0]] else 0})" for t in types])
        ax.set_ylabel("success rate [%]")
        ax.set_ylim(0, 105)
        ax.legend(fontsize=9)
        ax.grid(True, axis="y", alpha=0.3)
        ax.set_title(f"Campaign {doc['campaign']}: success rate by fault type")
        fig.tight_layout()
        p = fig_dir / "success_by_fault_type.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


# ----------------------------------------------------------------------------------------
# the campaign
# ----------------------------------------------------------------------------------------
@dataclass
class CampaignOutcome:
    out: Path
    spec: CampaignSpec
    ran: int  # episodes run in this call
    skipped: int  # episodes already in DIR (resume)
    summary: dict[str, Any] | None
    results_path: Path | None
    figures: list[Path] = field(default_factory=list)
    wall_s: float = 0.0


def _hook_from_env() -> dict[str, Any] | None:
    text = os.environ.get(HOOK_ENV)
    if not text:
        return None
    try:
        h = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{HOOK_ENV}: malformed JSON ({exc})") from None
    return h if isinstance(h, dict) else None


def _prepare_dir(out: Path, spec: CampaignSpec, resume: bool, overwrite: bool) -> ResultStore:
    store = ResultStore(out)
    meta = out / "campaign.json"
    have = store.done() if store.parts.is_dir() else set()
    if resume:
        if meta.exists():
            try:
                old = json.loads(meta.read_text())
            except json.JSONDecodeError:
                old = {}
            if old.get("digest") != spec.digest:
                raise ConfigError(
                    f"--resume: {out} holds campaign {old.get('name')!r} with digest {old.get('digest')} but "
                    f"{spec.source} now gives digest {spec.digest} (spec or scenario changed); "
                    "use the same spec, another --out, or --overwrite"
                )
    elif have:  # (a campaign.json without parts is a run that stopped before its first episode)
        if not overwrite:
            raise ConfigError(
                f"--out {out} already holds a campaign ({len(have)} episodes written); "
                "pass --resume to finish it, --overwrite to start again, or choose another --out"
            )
        for p in store.parts.glob("*.parquet") if store.parts.is_dir() else []:
            p.unlink()
        for name in ("results.parquet", "summary.json", "summary.md", "campaign.json"):
            (out / name).unlink(missing_ok=True)
    try:
        store.parts.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create directory ({exc.strerror})") from None
    store.clean_tmp()
    meta.write_text(json.dumps(spec.doc(), indent=2, default=_json_default) + "\n")
    return store


def finalize(
    out: Path, spec: CampaignSpec, figures: bool = True
) -> tuple[dict[str, Any] | None, Path | None, list[Path]]:
    """Consolidate the parts into results.parquet (with `success`), write summary.json/.md and figures."""
    import pyarrow.parquet as pq

    store = ResultStore(out)
    rows = store.read_rows(spec.episodes)
    if not rows:
        return None, None, []
    order = {c: i for i, c in enumerate(spec.controllers)}
    rows.sort(key=lambda r: (r["episode"], order.get(r["controller"], 99)))
    for r in rows:
        r["success"] = _success(r, spec.success)
    tbl = rows_table(rows)
    res = out / "results.parquet"
    tmp = out / ".results.parquet.tmp"
    pq.write_table(tbl, tmp)
    os.replace(tmp, res)
    doc = summarize(rows, spec)
    figs = write_figures(rows, doc, out) if figures else []
    (out / "summary.json").write_text(json.dumps(doc, indent=2, default=_json_default) + "\n")
    (out / "summary.md").write_text(summary_markdown(doc, figs))
    return doc, res, figs


def run_campaign(
    spec: CampaignSpec | str | Path,
    out: str | Path,
    workers: int = 1,
    scheduler: str | None = None,
    client: Any = None,
    resume: bool = False,
    overwrite: bool = False,
    quiet: bool = True,
    figures: bool = True,
    batch: int = 1,
) -> CampaignOutcome:
    """Run (or finish, with `resume`) a campaign into `out`; see the module docstring.

    batch: > 1 steps up to that many episodes together in each worker (`deltaftc.engine.batch`), with
    results equal to the one-at-a-time run (but ``wall_time_s``); a campaign whose scenario batch
    mode does not support runs one episode at a time (a note on stderr says why)."""
    from tqdm import tqdm

    if not isinstance(spec, CampaignSpec):
        spec = load_campaign(spec)
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if batch < 1:
        raise ConfigError(f"--batch must be >= 1, got {batch}")
    out = Path(out)
    hook = _hook_from_env()
    wall0 = time.perf_counter()
    store = _prepare_dir(out, spec, resume, overwrite)
    done = {i for i in store.done() if i < spec.episodes}
    todo = [i for i in range(spec.episodes) if i not in done]
    payloads = episode_payloads(spec, todo, hook)  # every drawn episode is validated before any runs
    if batch > 1:
        why = batch_unsupported_reason(payloads)
        if why is not None:
            print(
                f"campaign {spec.name}: batch mode not available ({why}); running one episode at a time",
                file=sys.stderr,
            )
            batch = 1
    tasks = batch_tasks(payloads, batch, workers)

    tty = sys.stderr.isatty()
    failed = 0
    bar = tqdm(
        total=spec.episodes,
        initial=len(done),
        unit="ep",
        desc=f"campaign {spec.name}",
        disable=quiet,
        file=sys.stderr,
        mininterval=0.2 if tty else 10.0,
        dynamic_ncols=True,
    )
    bar.set_postfix(failed=0)
    seen: set[int] = set()

    def record(p: dict[str, Any], rows: list[dict[str, Any]], worker: str | None, attempts: int) -> None:
        nonlocal failed
        i = p["index"]
        if i in seen:
            return
        seen.add(i)
        full = [
            {"campaign": spec.name, "episode": i, "attempts": attempts, **p["columns"], **r, "worker": worker}
            for r in rows
        ]
        store.write_part(i, full)
        if any(r["status"] != "ok" for r in rows):
            failed += 1
        bar.update(1)
        bar.set_postfix(failed=failed)

    def on_result(p: dict[str, Any], msg: dict[str, Any], attempts: int) -> None:
        if "batch" in p:
            for q, m in zip(p["batch"], msg["results"], strict=True):
                record(q, m["rows"], m.get("worker"), attempts)
            return
        record(p, msg["rows"], msg.get("worker"), attempts)

    def on_crash(p: dict[str, Any], reason: str, attempts: int) -> None:
        for q in p.get("batch", [p]):
            record(q, [_fail_row(c, "crashed", reason) for c in q["controllers"]], None, attempts)

    try:
        if scheduler is not None or client is not None:
            run_dask(
                tasks, scheduler, client, workers, spec.max_attempts, f"deltaftc-{spec.digest}", on_result, on_crash
            )
        else:
            run_local(tasks, workers, spec.max_attempts, on_result, on_crash)
    finally:
        bar.close()
    doc, res, figs = finalize(out, spec, figures)
    return CampaignOutcome(out, spec, len(todo), len(done), doc, res, figs, time.perf_counter() - wall0)


def measure_speedup(
    spec_path_or_obj: CampaignSpec | str | Path,
    n_episodes: int = 4,
    workers: tuple[int, ...] = (1, 2),
    repeats: int = 1,
) -> dict[str, Any]:
    """Time the same first `n_episodes` episodes with 1 and 2 local workers.

    Each timing is the wall clock of a whole `run_campaign` call (worker start-up, episodes,
    parquet and summary; no figures); the forkserver is warmed first so that no run pays for its
    start.  With `repeats` > 1 the runs alternate (1, 2, 2, 1, ...) and the fastest of each is
    kept, which damps a load that changes during the measurement.  Returns the timings (all of
    them in ``runs``), ``speedup`` = t(1 worker) / t(2 workers), whether every run gave identical
    results, and the load average before and after: on a shared machine the numbers are noisy.
    """
    spec = spec_path_or_obj if isinstance(spec_path_or_obj, CampaignSpec) else load_campaign(spec_path_or_obj)
    spec = spec.with_episodes(n_episodes)
    _warm_forkserver()
    res: dict[str, Any] = {
        "n_episodes": n_episodes,
        "controllers": list(spec.controllers),
        "duration_s": spec.duration,
        "cpu_count": os.cpu_count(),
        "load_avg_before": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "runs": [],
    }
    order: list[int] = []
    for k in range(max(1, repeats)):
        order += list(workers) if k % 2 == 0 else list(reversed(workers))
    tables = []
    with tempfile.TemporaryDirectory(prefix="deltaftc-speedup-") as tmp:
        for j, w in enumerate(order):
            t0 = time.perf_counter()
            o = run_campaign(spec, Path(tmp) / f"run{j}-w{w}", workers=w, quiet=True, figures=False)
            wall = time.perf_counter() - t0
            rows = read_results(o.out)
            res["runs"].append(
                {
                    "workers": w,
                    "wall_s": wall,
                    "episode_wall_sum_s": float(sum(r.get("wall_time_s") or 0.0 for r in rows)),
                }
            )
            tables.append(comparable(rows))
    for w in workers:
        res[f"workers_{w}_s"] = min(r["wall_s"] for r in res["runs"] if r["workers"] == w)
    res["load_avg_after"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    if 1 in workers and 2 in workers:
        res["speedup"] = res["workers_1_s"] / res["workers_2_s"]
    res["identical"] = all(t == tables[0] for t in tables)
    return res


def _warm_forkserver() -> None:
    w = _Worker(_mp_context())
    w.stop()


def comparable(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows without the columns that legitimately differ between identical runs (timings, pids)."""
    return [{k: v for k, v in r.items() if k not in NONDETERMINISTIC} for r in rows]


# ----------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", help="campaign spec TOML (format: scenarios/README.md, 'Campaign specs')")
    p.add_argument("--out", default=None, help="output directory (default: out/campaign-<name>)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: CPU count)")
    p.add_argument(
        "--scheduler",
        default=None,
        help="run on Dask distributed: a scheduler address tcp://HOST:PORT, or 'local' for a LocalCluster of --workers",
    )
    p.add_argument(
        "--resume", action="store_true", help="finish an interrupted campaign in --out: run only missing episodes"
    )
    p.add_argument("--overwrite", action="store_true", help="discard the results already in --out and start again")
    p.add_argument(
        "--episodes", type=int, default=None, help="override the spec's episode count (the first N episodes)"
    )
    p.add_argument(
        "--batch",
        type=int,
        default=1,
        metavar="N",
        help="run up to N episodes at a time per worker on threads (batch mode, deltaftc.engine.batch; same results; default 1)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    spec = load_campaign(args.spec)
    if args.episodes is not None:
        spec = spec.with_episodes(args.episodes)
    workers = args.workers if args.workers is not None else max(1, os.cpu_count() or 1)
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if args.batch < 1:
        raise ConfigError(f"--batch must be >= 1, got {args.batch}")
    out = Path(args.out) if args.out else Path("out") / f"campaign-{spec.name}"
    engine = f"Dask ({args.scheduler})" if args.scheduler else f"{workers} local worker process(es)"
    print(
        f"campaign {spec.name!r} ({spec.source}): {spec.episodes} episodes x "
        f"{len(spec.controllers)} controllers, {engine}"
    )
    import threading

    def _term(signum, frame):  # a job scheduler's SIGTERM: stop as cleanly as on Ctrl-C
        raise KeyboardInterrupt

    main_thread = threading.current_thread() is threading.main_thread()
    prev = signal.signal(signal.SIGTERM, _term) if main_thread else None
    try:
        o = run_campaign(
            spec,
            out,
            workers=workers,
            scheduler=args.scheduler,
            resume=args.resume,
            overwrite=args.overwrite,
            quiet=args.quiet,
            figures=not args.no_figures,
            batch=args.batch,
        )
    except KeyboardInterrupt:
        n = len(ResultStore(out).done())
        print(
            f"interrupted: {n} of {spec.episodes} episodes are in {out}/parts; finish with: "
            f"deltaftc campaign {args.spec} --out {out} --resume",
            file=sys.stderr,
        )
        raise
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, prev)
    if o.skipped:
        print(f"resumed: {o.skipped} episodes were already done, ran {o.ran}")
    if o.summary is not None:
        print(summary_table(o.summary))
    figs = ", ".join(str(p) for p in o.figures)
    print(
        f"wrote {out}/results.parquet, summary.json, summary.md"
        + (f", {figs}" if figs else "")
        + f" in {o.wall_s:.1f} s"
    )
    return 0
