"""The campaign spec (TOML, format in `scenarios/README.md`, "Campaign specs"): its validation
into a `CampaignSpec` and its digest (what decides an episode's outcome)."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from deltaftc.analysis.metrics import METRICS
from deltaftc.campaign.distributions import DIST_FORMS, Checker, Dist, num_range, parse_dist
from deltaftc.config import Table, is_number, read_toml
from deltaftc.errors import ConfigError
from deltaftc.resources import DEFAULT_SCENARIO, SCENARIO_DIR, scenario_path
from deltaftc.scenario.roles import Roles, parse_roles
from deltaftc.scenario.scenario import load_scenario
from deltaftc.sim.fault_kinds import FAULT_KINDS, FAULT_TYPES, Draw
from deltaftc.sim.mjcf import VARIANTS
from deltaftc.sim.plant_params import PARAMETERS, SCALE_RANGE
from deltaftc.sim.sensors import SENSOR_FAULT_TYPES, SENSORS

# Numeric metrics of deltaftc.analysis.metrics.episode_metrics that [success] may bound.
SUCCESS_METRICS = tuple(m.name for m in METRICS if m.boundable)
DEFAULT_SUCCESS = {"rms_error_after_fault": 0.002}  # m, when the spec has no [success]
# The default episode timeout: max(TIMEOUT_FLOOR_S, TIMEOUT_PER_S x simulated seconds x controllers).
# An episode costs about 0.06 s of wall time per simulated second and controller in the compiled
# engine and 0.3 s in the Python engine; the floor covers a fresh worker's imports and compilation.
TIMEOUT_FLOOR_S, TIMEOUT_PER_S = 60.0, 50.0
TIMEOUT_RANGE = (0.1, 1e6)  # s: the values [campaign] episode_timeout may take


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign: the scenario and what each episode draws.

    ``variant`` draws the plant variant; ``plant`` maps a plant parameter ([draw.plant], the names
    of `deltaftc.sim.plant_params.PARAMETERS`) to ("abs" | "scale", its distribution).
    ``fault`` ([draw.fault], an actuator fault) and ``sensor_fault`` ([draw.sensor_fault]) are
    None when the episodes keep the scenario's faults of that family; ``fault_template`` is the
    scenario's expression fault (scaled when the fault type "expression" is drawn).  ``sequence``
    ([draw.sequence]) draws several faults per episode, each of a drawn kind ("actuator": from
    ``fault``, "sensor": from ``sensor_fault``) at drawn, spaced onsets.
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
    variant: Dist
    noise_seed: Dist
    noise_std: Dist | None
    fault: dict[str, Dist] | None
    fault_template: dict[str, Any] | None
    plant: dict[str, tuple[str, Dist]]
    sensor_fault: dict[str, Dist] | None = None
    sequence: dict[str, Any] | None = None
    episode_timeout: float | None = None  # s of wall time per episode ([campaign] episode_timeout); None: default
    # the scenario's trajectory as resolved once (a planned one becomes its sampled points, so an
    # episode does not re-plan: the episode loop only uses the times and points)
    trajectory: dict[str, Any] | None = None
    roles: Roles = dataclasses.field(default_factory=Roles)  # [claims], else the scenario's: who the claims compare

    def with_episodes(self, n: int) -> CampaignSpec:
        """The same campaign with its first ``n`` episodes."""
        if n < 1:
            raise ConfigError(f"--episodes must be >= 1, got {n}")
        return dataclasses.replace(self, episodes=int(n))

    def with_controllers(self, names: list[str]) -> CampaignSpec:
        return dataclasses.replace(self, controllers=tuple(names))

    def with_duration(self, duration: float) -> CampaignSpec:
        return dataclasses.replace(self, duration=float(duration))

    def with_episode_timeout(self, seconds: float) -> CampaignSpec:
        """The same campaign with another per-episode timeout (``--episode-timeout``)."""
        if not (is_number(seconds) and TIMEOUT_RANGE[0] <= seconds <= TIMEOUT_RANGE[1]):
            raise ConfigError(
                f"--episode-timeout must be a number of seconds in [{TIMEOUT_RANGE[0]:g}, {TIMEOUT_RANGE[1]:g}], "
                f"got {seconds!r}"
            )
        return dataclasses.replace(self, episode_timeout=float(seconds))

    @property
    def timeout_s(self) -> float:
        """Wall-clock seconds an episode (every controller) may take before its worker is killed and
        the episode retried: ``episode_timeout``, or by default
        max(`TIMEOUT_FLOOR_S`, `TIMEOUT_PER_S` x duration x controllers)."""
        if self.episode_timeout is not None:
            return self.episode_timeout
        return max(TIMEOUT_FLOOR_S, TIMEOUT_PER_S * self.duration * len(self.controllers))

    def digest_doc(self) -> dict[str, Any]:
        """Everything that decides an episode's outcome (not the count, bounds or retries).

        Its keys name the draws as a campaign written with an earlier spec format did ("plant":
        the variant, "params": the plant parameters), and the sensor-fault and sequence draws
        appear only when drawn, so that such a campaign keeps its digest and can be resumed."""
        doc = {
            "scenario": {k: v for k, v in self.scenario_raw.items() if k != "claims"},  # roles decide no outcome
            "seed": self.seed,
            "controllers": list(self.controllers),
            "duration": self.duration,
            "plant": self.variant.to_json(),
            "noise_seed": self.noise_seed.to_json(),
            "noise_std": None if self.noise_std is None else self.noise_std.to_json(),
            "fault": None if self.fault is None else {k: d.to_json() for k, d in self.fault.items()},
            "params": {k: [m, d.to_json()] for k, (m, d) in self.plant.items()},
        }
        if self.sensor_fault is not None:
            doc["sensor_fault"] = {k: d.to_json() for k, d in self.sensor_fault.items()}
        if self.sequence is not None:
            doc["sequence"] = {k: d.to_json() if isinstance(d, Dist) else d for k, d in self.sequence.items()}
        return doc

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
            "episode_timeout_s": self.timeout_s,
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
    """Read and validate a campaign spec (a file, or a built-in name such as ``"campaign_paper"``);
    errors name the file, the key and what was expected."""
    path = scenario_path(path)
    data = read_toml(path, "campaign spec")
    return parse_campaign(data, str(path), base_dir=path.parent)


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
    episode_timeout = c.num("episode_timeout", None, *TIMEOUT_RANGE, "s")
    c.finish()
    roles = parse_roles(top.sub("claims"), ctrls, sc.roles, "the campaign's")

    success = _success_bounds(top.sub("success"))
    dr = top.sub("draw")
    variant = parse_dist(
        dr.where("variant"),
        dr.get("variant", sc.plant),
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
    if "params" in dr:
        raise ConfigError(f"{dr.where('params')} is unknown: the plant parameters are drawn in [draw.plant]")
    if "plant" in dr and not isinstance(dr.data["plant"], dict):
        raise ConfigError(
            f"{dr.where('plant')} must be a table [draw.plant] of plant parameters (the scenario's [plant] keys); "
            f"the plant variant is drawn by 'draw.variant', got {dr.data['plant']!r}"
        )
    plant = _plant_draws(dr.sub("plant"))

    template = next(
        (copy.deepcopy(f) for f in sc.raw.get("faults", {}).get("actuator", []) if f.get("type") == "expression"), None
    )
    in_seq = "sequence" in dr
    fault: dict[str, Dist] | None = None
    if "fault" in dr:
        first = (sc.raw.get("faults", {}).get("actuator") or [None])[0]
        fault = _fault_draws(dr.sub("fault"), float(duration), first, template is not None, spath, in_seq)
    sensor_fault: dict[str, Dist] | None = None
    if "sensor_fault" in dr:
        sensor_fault = _sensor_fault_draws(dr.sub("sensor_fault"), float(duration), sc.camera.enabled, spath, in_seq)
    sequence = _sequence_draws(dr.sub("sequence"), float(duration), fault, sensor_fault) if in_seq else None
    kept = [f.onset for f in sc.faults.actuator] if fault is None else []
    kept += [f.onset for f in sc.sensor_faults] if sensor_fault is None else []
    if sequence is None and kept and min(kept) >= duration:
        raise ConfigError(
            f"{c.where('duration')}={duration:g} s ends before the scenario's fault onset {min(kept):g} s"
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
        episode_timeout=episode_timeout,
        success=success,
        variant=variant,
        noise_seed=noise_seed,
        noise_std=noise_std,
        fault=fault,
        fault_template=template,
        plant=plant,
        sensor_fault=sensor_fault,
        sequence=sequence,
        roles=roles,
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


def _plant_draws(pt: Table) -> dict[str, tuple[str, Dist]]:
    """[draw.plant]: each plant parameter (the scenario's [plant] names) absolute (``m_e``) or as a
    factor on its nominal value (``m_e_scale``); ranges from `deltaftc.sim.plant_params.PARAMETERS`."""
    params: dict[str, tuple[str, Dist]] = {}
    for k, v in pt.entries().items():
        base_key, mode = (k[: -len("_scale")], "scale") if k.endswith("_scale") else (k, "abs")
        info = PARAMETERS.get(base_key)
        if info is None:
            raise ConfigError(
                f"{pt.where(k)} is unknown (expected one of {sorted(PARAMETERS)}, each as an absolute value or as "
                f"'<name>_scale', a factor on the nominal value of models/delta3p2us/params.toml)"
            )
        if base_key in params:
            raise ConfigError(f"{pt.where(k)}: '{base_key}' is given both absolute and as '{base_key}_scale'")
        if mode == "scale":
            chk = num_range(SCALE_RANGE[0], SCALE_RANGE[1], "(factor)", lo_strict=True)
        else:
            chk = num_range(info.lo, info.hi, info.unit, lo_strict=info.lo_strict)
        params[base_key] = (mode, parse_dist(pt.where(k), v, chk))
    return params


def _onset_checker(duration: float) -> Checker:
    return Checker(
        f"an onset in [0, {duration:g}) s (the episode duration)", lambda x: is_number(x) and 0 <= x < duration
    )


def _probability(t: Table, fault: dict[str, Any], in_seq: bool) -> None:
    """The optional ``probability`` that an episode has the fault of table ``t`` (a number in [0, 1])."""
    if "probability" not in t:
        return
    if in_seq:
        raise ConfigError(f"{t.where('probability')} is given but [draw.sequence] decides which faults an episode has")
    v = t.get("probability")
    if not (is_number(v) and 0 <= v <= 1):
        raise ConfigError(f"{t.where('probability')} must be a number in [0, 1], got {v!r}")
    fault["probability"] = Dist("const", (float(v),))


def _fault_draws(
    ft: Table, duration: float, first: dict[str, Any] | None, has_template: bool, spath: Path, in_seq: bool = False
) -> dict[str, Dist]:
    """[draw.fault]: type, onset, growth rate, channel and the magnitude of each drawn type;
    onset and nu default to those of the scenario's ``first`` actuator fault.  In a sequence
    (``in_seq``) the onset is the sequence's and may not be given."""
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
    if in_seq and "onset" in ft:
        raise ConfigError(f"{ft.where('onset')} is given but [draw.sequence] draws the onsets")
    for key, default in (
        ("onset", first.get("onset") if first else None),
        ("nu", first.get("nu", "inf") if first else None),
    ):
        if key == "onset" and in_seq:
            continue
        v = ft.get(key, default)
        if v is None:
            raise ConfigError(f"{ft.where(key)} is missing and the scenario has no fault to take it from")
        if key == "onset":
            chk = _onset_checker(duration)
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
    # each kind's draws (`deltaftc.sim.fault_kinds`): first the others (an intermittent fault's
    # on/off pattern), then the magnitudes
    draws = [(k.name, d, False) for k in FAULT_KINDS.values() for d in k.draws[1:]]
    draws += [(k.name, k.draws[0], True) for k in FAULT_KINDS.values() if k.draws]
    for ftype, d, magnitude in draws:
        chk = _draw_checker(d)
        if ftype in types:
            v = ft.get(d.key, d.default)
            if v is None:
                raise ConfigError(f"{ft.where(d.key)} is missing: fault type '{ftype}' needs it ({chk.expect})")
            fault[d.key] = parse_dist(ft.where(d.key), v, chk)
        elif d.key in ft:
            also = f" ({ft.where('type')})" if magnitude else ""
            raise ConfigError(f"{ft.where(d.key)} is given but fault type '{ftype}' is never drawn{also}")
    _probability(ft, fault, in_seq)
    ft.finish()
    return fault


def _draw_checker(d: Draw) -> Checker:
    """What the [draw.fault] key ``d`` of a fault kind may draw: numbers in its range and unit."""
    return num_range(d.lo, d.hi, d.unit)


# [draw.sensor_fault]: the magnitude key of each sensor-fault type ([[faults.sensor]] 'value')
SENSOR_MAGNITUDE: dict[str, Checker] = {
    "bias": num_range(-1.0, 1.0, "m"),
    "drift": num_range(-1.0, 1.0, "m/s"),
    "gain": num_range(-1.0, 1.0, "(reading x (1 + gain))"),
    "noise_burst": num_range(0.0, 1.0, "m (std)"),
}


def _sensor_fault_draws(st: Table, duration: float, camera: bool, spath: Path, in_seq: bool = False) -> dict[str, Dist]:
    """[draw.sensor_fault]: sensor, type, channel, onset, duration and the magnitude of each drawn
    type (`SENSOR_MAGNITUDE`; freeze and dropout have none).  In a sequence (``in_seq``) the onset
    is the sequence's and may not be given."""
    fault: dict[str, Dist] = {}
    fault["sensor"] = parse_dist(
        st.where("sensor"),
        st.get("sensor", "encoder"),
        Checker(f"one of {list(SENSORS)}", lambda v: v in SENSORS, numeric=False),
    )
    if "camera" in fault["sensor"].support() and not camera:
        raise ConfigError(
            f"{st.where('sensor')} can draw 'camera', but the scenario {spath} has no [sensors.camera] (enabled)"
        )
    if "type" not in st:
        raise ConfigError(f"{st.where('type')} is missing (expected {DIST_FORMS} of {list(SENSOR_FAULT_TYPES)})")
    fault["type"] = parse_dist(
        st.where("type"),
        st.get("type"),
        Checker(f"one of {list(SENSOR_FAULT_TYPES)}", lambda v: v in SENSOR_FAULT_TYPES, numeric=False),
    )
    types = set(fault["type"].support())
    fault["channel"] = parse_dist(
        st.where("channel"),
        st.get("channel", [1, 2, 3]),
        Checker(
            "a channel 1, 2 or 3 (camera: axis x, y, z)",
            lambda x: x in (1, 2, 3) and not isinstance(x, bool),
            integer=True,
        ),
    )
    if in_seq:
        if "onset" in st:
            raise ConfigError(f"{st.where('onset')} is given but [draw.sequence] draws the onsets")
    else:
        if "onset" not in st:
            raise ConfigError(f"{st.where('onset')} is missing (expected {DIST_FORMS} of onsets in s)")
        fault["onset"] = parse_dist(st.where("onset"), st.get("onset"), _onset_checker(duration))
    fault["duration"] = parse_dist(
        st.where("duration"),
        st.get("duration", "inf"),
        Checker('a duration > 0 in s or "inf" (to the end)', lambda x: x == "inf" or (is_number(x) and 0 < x <= 1e4)),
    )
    for ftype, chk in SENSOR_MAGNITUDE.items():
        if ftype in types:
            if ftype not in st:
                raise ConfigError(f"{st.where(ftype)} is missing: sensor-fault type '{ftype}' needs it ({chk.expect})")
            fault[ftype] = parse_dist(st.where(ftype), st.get(ftype), chk)
        elif ftype in st:
            raise ConfigError(
                f"{st.where(ftype)} is given but sensor-fault type '{ftype}' is never drawn ({st.where('type')})"
            )
    _probability(st, fault, in_seq)
    st.finish()
    return fault


def _sequence_draws(
    qt: Table, duration: float, fault: dict[str, Dist] | None, sensor_fault: dict[str, Dist] | None
) -> dict[str, Any]:
    """[draw.sequence]: the number of faults per episode (``count``), each one's kind ("actuator"
    from [draw.fault], "sensor" from [draw.sensor_fault]), the onset ``window`` [lo, hi] (s) and the
    minimum ``spacing`` (s) between consecutive onsets."""
    seq: dict[str, Any] = {}
    if "count" not in qt:
        raise ConfigError(f"{qt.where('count')} is missing (expected {DIST_FORMS} of integers in [1, 8])")
    seq["count"] = parse_dist(
        qt.where("count"),
        qt.get("count"),
        Checker(
            "a number of faults in [1, 8]",
            lambda x: isinstance(x, int) and not isinstance(x, bool) and 1 <= x <= 8,
            integer=True,
        ),
    )
    tables = {"actuator": fault is not None, "sensor": sensor_fault is not None}
    have = [k for k, ok in tables.items() if ok]
    if not have:
        raise ConfigError(f"{qt.where('kind')}: [draw.sequence] needs [draw.fault] and/or [draw.sensor_fault]")
    seq["kind"] = parse_dist(
        qt.where("kind"),
        qt.get("kind", have),
        Checker(
            f"one of {have} (a kind needs its table: [draw.fault] or [draw.sensor_fault])",
            lambda v: v in have,
            numeric=False,
        ),
    )
    w = qt.get("window")
    if w is None:
        raise ConfigError(f"{qt.where('window')} is missing (expected [lo, hi]: the onsets' window in s)")
    if not (isinstance(w, list) and len(w) == 2 and all(is_number(x) for x in w) and 0 <= w[0] <= w[1] < duration):
        raise ConfigError(
            f"{qt.where('window')} must be [lo, hi] in s with 0 <= lo <= hi < {duration:g} (the episode duration), "
            f"got {w!r}"
        )
    seq["window"] = [float(w[0]), float(w[1])]
    sp = qt.get("spacing", 0.0)
    if not (is_number(sp) and sp >= 0):
        raise ConfigError(f"{qt.where('spacing')} must be a time >= 0 in s, got {sp!r}")
    seq["spacing"] = float(sp)
    n_max = max(seq["count"].support())
    if (n_max - 1) * seq["spacing"] > seq["window"][1] - seq["window"][0] + 1e-12:
        raise ConfigError(
            f"{qt.where('spacing')}={sp:g} s: {n_max} faults spaced so far apart do not fit in the window "
            f"{seq['window']} s"
        )
    qt.finish()
    return seq
