"""The campaign spec (TOML, format in `scenarios/README.md`, "Campaign specs"): its validation
into a `CampaignSpec` and its digest (what decides an episode's outcome)."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from deltaftc.campaign.distributions import DIST_FORMS, Checker, Dist, num_range, parse_dist
from deltaftc.config import Table, is_number, read_toml
from deltaftc.errors import ConfigError
from deltaftc.model.robot import load_params
from deltaftc.resources import DEFAULT_SCENARIO, PARAMS_FILE, SCENARIO_DIR
from deltaftc.scenario.scenario import load_scenario
from deltaftc.sim.faults import FAULT_TYPES
from deltaftc.sim.mjcf import VARIANTS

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
DEFAULT_SUCCESS = {"rms_error_after_fault": 0.002}  # m, when the spec has no [success]


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign: the scenario and what each episode draws.

    ``fault`` is None when every episode keeps the scenario's own faults; ``fault_template`` is
    the scenario's expression fault (scaled when the fault type "expression" is drawn);
    ``params`` maps a plant parameter to ("abs" | "scale", its distribution).
    """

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
    fault: dict[str, Dist] | None
    fault_template: dict[str, Any] | None
    params: dict[str, tuple[str, Dist]]
    nominal_params: dict[str, float] = field(default_factory=dict)
    # the scenario's trajectory as resolved once (a planned one becomes its sampled points, so an
    # episode does not re-plan: the episode loop only uses the times and points)
    trajectory: dict[str, Any] | None = None

    def with_episodes(self, n: int) -> CampaignSpec:
        """The same campaign with its first ``n`` episodes."""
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
        """16 hex digits of the SHA-256 of `digest_doc`: a resumed campaign must keep it."""
        text = json.dumps(self.digest_doc(), sort_keys=True, default=json_default)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def doc(self) -> dict[str, Any]:
        """The spec as resolved (written to ``campaign.json``)."""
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


def json_default(o: Any) -> Any:
    """`json.dumps` ``default`` for the campaign's documents: numpy scalars, non-finite floats as text."""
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
    """Validate a parsed campaign spec; ``source`` names it in errors and a relative scenario path
    is looked up in ``base_dir`` (default: the working directory), then among the built-in scenarios."""
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    top = Table(source, "", data)
    c = top.sub("campaign")
    if "campaign" not in top:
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
        if not spath.exists() and (SCENARIO_DIR / scen).exists():
            spath = SCENARIO_DIR / scen
    else:
        raise ConfigError(
            f"{c.where('scenario')} must be a path to a scenario TOML (relative to the spec), got {scen!r}"
        )
    try:
        sc = load_scenario(spath)
    except ConfigError as exc:
        raise ConfigError(f"{c.where('scenario')}: {exc}") from None
    episodes = c.integer("episodes", None, 1, 10_000_000, expect="an integer >= 1")
    if episodes is None:
        raise ConfigError(f"{c.where('episodes')} is missing (expected an integer >= 1)")
    seed = c.integer("seed", 0, 0, 2**63 - 1, expect="an integer >= 0")
    what = "distinct controller names"
    ctrls = c.strings("controllers", [s.name for s in sc.controllers], what)
    if len(set(ctrls)) != len(ctrls):
        raise ConfigError(f"{c.where('controllers')} must be a non-empty list of {what}, got {ctrls!r}")
    try:
        sc.with_controllers(ctrls)
    except ConfigError as exc:
        raise ConfigError(f"{c.where('controllers')}: {str(exc).removeprefix('--controllers: ')}") from None
    duration = c.get("duration", sc.duration)
    if not (is_number(duration) and sc.dt_control <= duration <= sc.duration):
        raise ConfigError(
            f"{c.where('duration')} must be a number of seconds in [{sc.dt_control:g}, {sc.duration:g}] "
            f"(the scenario's duration), got {duration!r}"
        )
    max_attempts = c.integer("max_attempts", 3, 1, 100)
    c.finish()

    success = _success_bounds(top.sub("success"))
    dr = top.sub("draw")
    plant = parse_dist(
        dr.where("plant"),
        dr.get("plant", sc.plant),
        Checker(f"one of {list(VARIANTS)}", lambda v: v in VARIANTS, numeric=False),
    )
    noise_seed = parse_dist(
        dr.where("noise_seed"),
        dr.get("noise_seed", {"int": [0, 2**32 - 1]}),
        Checker(
            "an integer seed in [0, 2^32-1]",
            lambda v: isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2**32,
            integer=True,
        ),
    )
    noise_std = None
    if "encoder_noise_std" in dr:
        noise_std = parse_dist(dr.where("encoder_noise_std"), dr.get("encoder_noise_std"), num_range(0.0, 0.01, "m"))
    params = _param_draws(dr.sub("params"))

    template = next(
        (copy.deepcopy(f) for f in sc.raw.get("faults", {}).get("actuator", []) if f.get("type") == "expression"), None
    )
    ft = dr.sub("fault")
    fault: dict[str, Dist] | None = None
    if "fault" in dr:
        first = (sc.raw.get("faults", {}).get("actuator") or [None])[0]
        fault = _fault_draws(ft, float(duration), first, template is not None, spath)
    elif sc.faults.onset is not None and sc.faults.onset >= duration:
        raise ConfigError(
            f"{c.where('duration')}={duration:g} s ends before the scenario's fault onset {sc.faults.onset:g} s"
        )
    dr.finish()
    top.finish()

    nominal_p = load_params(PARAMS_FILE)
    nominal = {
        k: float(getattr(nominal_p if sec == "mass" else nominal_p.realistic, k))
        for k, (sec, _, _) in PARAM_KEYS.items()
    }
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


def _success_bounds(st: Table) -> dict[str, float]:
    """[success]: an upper bound per metric (default `DEFAULT_SUCCESS`)."""
    success: dict[str, float] = {}
    for k, v in st.entries().items():
        if k not in SUCCESS_METRICS:
            raise ConfigError(f"{st.where(k)} is not a metric (expected one of {list(SUCCESS_METRICS)})")
        if not (is_number(v) and v >= 0):
            raise ConfigError(f"{st.where(k)} must be an upper bound >= 0 in the metric's unit, got {v!r}")
        success[k] = float(v)
    return success or dict(DEFAULT_SUCCESS)


def _param_draws(pt: Table) -> dict[str, tuple[str, Dist]]:
    """[draw.params]: each plant parameter absolute (``m_e``) or as a factor (``m_e_scale``)."""
    params: dict[str, tuple[str, Dist]] = {}
    for k, v in pt.entries().items():
        base_key, mode = (k[: -len("_scale")], "scale") if k.endswith("_scale") else (k, "abs")
        if base_key not in PARAM_KEYS:
            raise ConfigError(
                f"{pt.where(k)} is unknown (expected one of {sorted(PARAM_KEYS)}, each as an absolute value or as "
                f"'<name>_scale', a factor on the nominal value of models/delta3p2us/params.toml)"
            )
        if base_key in params:
            raise ConfigError(f"{pt.where(k)}: '{base_key}' is given both absolute and as '{base_key}_scale'")
        section, lo, strict = PARAM_KEYS[base_key]
        if mode == "scale":
            chk = num_range(0.0, 100.0, "(factor)", lo_strict=strict)
        else:
            chk = num_range(lo, 1e3, "kg" if section == "mass" or base_key == "payload" else "", lo_strict=strict)
        params[base_key] = (mode, parse_dist(pt.where(k), v, chk))
    return params


def _fault_draws(
    ft: Table, duration: float, first: dict[str, Any] | None, has_template: bool, spath: Path
) -> dict[str, Dist]:
    """[draw.fault]: type, onset, growth rate, channel and the magnitude of each drawn type;
    onset and nu default to those of the scenario's ``first`` actuator fault."""
    fault: dict[str, Dist] = {}
    types_chk = Checker(f"one of {list(FAULT_TYPES)}", lambda v: v in FAULT_TYPES, numeric=False)
    if "type" not in ft:
        raise ConfigError(f"{ft.where('type')} is missing (expected {DIST_FORMS} of {list(FAULT_TYPES)})")
    fault["type"] = parse_dist(ft.where("type"), ft.get("type"), types_chk)
    types = set(fault["type"].support())
    if "expression" in types and not has_template:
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
            chk = Checker(
                f"an onset in [0, {duration:g}) s (the episode duration)", lambda x: is_number(x) and 0 <= x < duration
            )
        else:
            chk = Checker(
                'a growth rate > 0 in 1/s or "inf" (abrupt)', lambda x: x == "inf" or (is_number(x) and x > 0)
            )
        fault[key] = parse_dist(ft.where(key), v, chk)
    fault["channel"] = parse_dist(
        ft.where("channel"),
        ft.get("channel", [1, 2, 3]),
        Checker("a channel 1, 2 or 3", lambda x: x in (1, 2, 3) and not isinstance(x, bool), integer=True),
    )
    magnitude = {
        "expression": ("scale", num_range(-100.0, 100.0, "(factor on the scenario's expression)"), 1.0),
        "bias": ("bias", num_range(-1e4, 1e4, "N"), None),
        "loss_of_effectiveness": ("k", num_range(0.0, 1.0), None),
        "stuck": ("stuck", num_range(-1e4, 1e4, "N"), None),
    }
    for ftype, (key, chk, default) in magnitude.items():
        if ftype in types:
            v = ft.get(key, default)
            if v is None:
                raise ConfigError(f"{ft.where(key)} is missing: fault type '{ftype}' needs it ({chk.expect})")
            fault[key] = parse_dist(ft.where(key), v, chk)
        elif key in ft:
            raise ConfigError(f"{ft.where(key)} is given but fault type '{ftype}' is never drawn ({ft.where('type')})")
    ft.finish()
    return fault
