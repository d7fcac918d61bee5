"""Scenario files (TOML, read with `tomllib`), validated with errors that name the file, the
key and the expected value.  The format is documented in `scenarios/README.md`; the paper's
§8 set-up, `scenarios/paper.toml`, is the embedded default of `deltaftc run`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from deltaftc.config import REQUIRED, Table, is_number, params_from_table, read_toml
from deltaftc.controllers import REGISTRY as CONTROLLERS
from deltaftc.errors import ConfigError
from deltaftc.fdi.detection import DETECTORS, DetectionParams
from deltaftc.fdi.diagnosis import DiagnosisParams
from deltaftc.fdi.threshold import Uncertainty
from deltaftc.model.robot import DeltaRobot
from deltaftc.observers import REGISTRY as OBSERVERS
from deltaftc.plugins import broken
from deltaftc.resources import DEFAULT_SCENARIO, scenario_path
from deltaftc.scenario.planning import trajectory_from_config
from deltaftc.scenario.roles import Roles, parse_roles
from deltaftc.sim.expr import compile_expr
from deltaftc.sim.fault_kinds import FAULT_KINDS, FAULT_TYPES, Param
from deltaftc.sim.faults import ActuatorFault, Disturbance, FaultSet, intermittent_windows
from deltaftc.sim.mjcf import TIMESTEP, VARIANTS
from deltaftc.sim.plant_params import PlantParams, parse_plant_table, payload_capacity, static_forces
from deltaftc.sim.sensors import SENSOR_FAULT_TYPES, SENSORS, CameraParams, SensorFault


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of a scenario: its results label, registry type and parameters."""

    name: str  # label in results (e.g. "hinf_truevel")
    type: str  # registry key (e.g. "hinf")
    params: Any


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: the episode's plant, controllers, trajectory, sensors and faults."""

    source: str
    name: str
    description: str
    duration: float
    dt_control: float
    plant: str
    seed: int
    controllers: tuple[ControllerSpec, ...]
    traj_times: np.ndarray
    traj_points: np.ndarray
    encoder_noise_std: float
    saturation: float
    faults: FaultSet
    observer_type: str
    observer_params: Any
    detection: DetectionParams
    camera: CameraParams = field(default_factory=CameraParams)
    sensor_faults: tuple[SensorFault, ...] = ()
    diagnosis: DiagnosisParams = field(default_factory=DiagnosisParams)
    trajectory_info: dict[str, Any] = field(default_factory=dict)
    declared: dict[str, ControllerSpec] = field(default_factory=dict)  # every [controller.X] table
    raw: dict[str, Any] = field(default_factory=dict)
    plant_params: PlantParams = field(default_factory=PlantParams.nominal)  # the MuJoCo plant's ([plant])
    detector_type: str = "band"  # [detection] type: the registry name (deltaftc.fdi.detection.DETECTORS)
    detector_options: Any = None  # [detection.options] of a plug-in detector (its Params, or the table)
    roles: Roles = field(default_factory=Roles)  # [claims]: the proposed controller, its rivals, the baselines

    @property
    def fault_time(self) -> float | None:
        """Earliest onset of any declared fault (actuator or sensor), s."""
        onsets = [f.onset for f in self.faults.actuator] + [f.onset for f in self.sensor_faults]
        return min(onsets, default=None)

    def with_controllers(self, names: list[str]) -> Scenario:
        """The scenario running ``names``: its own or declared controllers, or registry ones with defaults."""
        known = {**self.declared, **{c.name: c for c in self.controllers}}
        out = []
        for n in names:
            if n in known:
                out.append(known[n])
            elif n in CONTROLLERS:
                out.append(_controller_spec(self.source, n, {}))
            else:
                raise ConfigError(
                    f"--controllers: unknown controller {n!r} (scenario has {sorted(known)}; "
                    f"registry has {sorted(CONTROLLERS)})"
                )
        return dataclasses.replace(self, controllers=tuple(out))

    def with_seed(self, seed: int) -> Scenario:
        """The scenario with another noise seed."""
        return dataclasses.replace(self, seed=int(seed))


def _exprs(t: Table, key: str, what: str) -> tuple[tuple[str, ...], tuple[Any, ...]]:
    v = t.get(key, REQUIRED)
    if not (isinstance(v, list) and len(v) == 3 and all(isinstance(x, str) for x in v)):
        raise ConfigError(f"{t.where(key)} must be a list of 3 expression strings (one per channel), got {v!r}")
    fns = tuple(compile_expr(s, f"{t.where(key)}[{i}] ({what})") for i, s in enumerate(v))
    return tuple(v), fns


def _refuse_broken_plugin(where: str, name: Any) -> None:
    """ConfigError when `name` is a plug-in that could not be loaded (`deltaftc.plugins`), with why."""
    why = broken(name) if isinstance(name, str) else None
    if why is not None:
        raise ConfigError(f"{where}: {why}")


def _controller_spec(source: str, name: str, table: dict[str, Any]) -> ControllerSpec:
    t = Table(source, f"controller.{name}", table)
    ctype = t.choice("type", tuple(CONTROLLERS), name if name in CONTROLLERS else REQUIRED)
    cls = CONTROLLERS[ctype]
    params_tab = {k: v for k, v in table.items() if k != "type"}
    params = params_from_table(cls.Params, params_tab, f"{source}: [controller.{name}]")
    return ControllerSpec(name, ctype, params)


def load_scenario(path: str | Path | None = None, robot: DeltaRobot | None = None) -> Scenario:
    """Read, validate and resolve a scenario: a file, or a built-in name such as ``"paper"``
    (default: the paper's scenario)."""
    path = scenario_path(path) if path is not None else DEFAULT_SCENARIO
    return parse_scenario(read_toml(path, "scenario file"), str(path), robot)


def parse_scenario(data: dict[str, Any], src: str, robot: DeltaRobot | None = None) -> Scenario:
    """Validate and resolve a parsed scenario; ``src`` names it in errors, ``robot`` checks the
    trajectory's workspace (default: the shipped robot)."""
    robot = robot or DeltaRobot.default()
    top = Table(src, "", data)
    sc = top.sub("scenario", required=True)
    name = sc.string("name", REQUIRED)
    if not name.strip() or not name.isprintable():
        raise ConfigError(f"{sc.where('name')} must be a non-empty printable name, got {name!r}")
    description = sc.string("description", "")
    duration = sc.num("duration", REQUIRED, 0.01, 600.0, "s")
    dt = sc.num("dt_control", 0.001, 1e-4, 0.01, "s")
    plant = sc.choice("plant", VARIANTS, "realistic")
    substeps = round(dt / TIMESTEP)
    if substeps < 1 or abs(substeps * TIMESTEP - dt) > 1e-12:
        raise ConfigError(
            f"{sc.where('dt_control')} must be a multiple of the MuJoCo timestep {TIMESTEP:g} s, got {dt!r}"
        )
    seed = sc.num("seed", 0, 0, 2**32 - 1)
    if not float(seed).is_integer():
        raise ConfigError(f"{sc.where('seed')} must be an integer, got {seed!r}")
    ctrl_names = sc.strings("controllers", ["ftc_hinf", "ftc_smc", "ftc_fl", "hinf", "smc", "fl"], "controller names")
    sc.finish()

    ctab = top.sub("controller")
    ctab.entries()
    specs = []
    for cname in ctrl_names:
        table = ctab.data.get(cname, {})
        _refuse_broken_plugin(sc.where("controllers"), table.get("type", cname) if isinstance(table, dict) else cname)
        if cname not in CONTROLLERS and "type" not in table:
            raise ConfigError(
                f"{sc.where('controllers')}: unknown controller {cname!r} "
                f"(registry: {sorted(CONTROLLERS)}; or declare [controller.{cname}] with a 'type')"
            )
        specs.append(_controller_spec(src, cname, table))
    declared = {c: _controller_spec(src, c, ctab.data[c]) for c in ctab.data}
    if len(set(ctrl_names)) != len(ctrl_names):
        raise ConfigError(f"{sc.where('controllers')} lists a controller twice: {ctrl_names}")
    roles = parse_roles(top.sub("claims"), [*ctrl_names, *declared])  # the listed and the declared

    # trajectory
    tr = top.sub("trajectory", required=True)
    mode = tr.choice("mode", ("points", "obstacles"), "points")
    info: dict[str, Any] = {"mode": mode}
    if mode == "points":
        times = tr.get("times", REQUIRED)
        pts = tr.get("points", REQUIRED)
        z0 = tr.num("z0", None, -2.0, 2.0, "m")
        if not (isinstance(times, list) and len(times) >= 2 and all(is_number(x) for x in times)):
            raise ConfigError(f"{tr.where('times')} must be a list of >= 2 times in s, got {times!r}")
        if not (isinstance(pts, list) and len(pts) == len(times)):
            raise ConfigError(f"{tr.where('points')} must be a list of {len(times)} points (one per time)")
        arr = []
        for i, p in enumerate(pts):
            ok = (
                isinstance(p, list)
                and all(is_number(x) for x in p)
                and (len(p) == 3 or (len(p) == 2 and z0 is not None))
            )
            if not ok:
                raise ConfigError(
                    f"{tr.where('points')}[{i}] must be [x, y, z] in m (or [x, y] with z0 given), got {p!r}"
                )
            arr.append([float(p[0]), float(p[1]), float(p[2]) if len(p) == 3 else z0])
        t_arr = np.array(times, float)
        if np.any(np.diff(t_arr) <= 0):
            raise ConfigError(f"{tr.where('times')} must increase strictly, got {times}")
        p_arr = np.array(arr)
        for i, p in enumerate(p_arr):
            why = robot.workspace_violation(p)
            if why is not None:
                raise ConfigError(f"{tr.where('points')}[{i}]: accuracy point unreachable: {why}")
        tr.finish()
    else:
        t_arr, p_arr, pinfo = trajectory_from_config(tr.data, robot, src)
        info.update(pinfo)
    if t_arr[0] < 0:
        raise ConfigError(f"{src}: trajectory times must be >= 0 s, got {t_arr[0]}")
    # a trajectory longer than scenario.duration is cut by the episode's end (short test runs)

    sens = top.sub("sensors")
    noise = sens.num("encoder_noise_std", 1e-5, 0.0, 0.01, "m")
    present = "camera" in sens.data  # [sensors.camera] without keys is a camera with the defaults
    cam_t = sens.sub("camera")
    camera = CameraParams(
        enabled=cam_t.boolean("enabled", True) and present,
        rate=cam_t.num("rate", 200.0, 1.0, 10000.0, "Hz"),
        noise_std=cam_t.num("noise_std", 2e-5, 0.0, 0.01, "m"),
        latency=cam_t.num("latency", 0.01, 0.0, 1.0, "s"),
    )
    cam_t.finish()
    sens.finish()

    act = top.sub("actuator")
    sat = act.num("saturation", 100.0, 1e-3, 1e4, "N")
    act.finish()
    plant_params = _plant_params(top.sub("plant"), plant, sat, robot)

    flt = top.sub("faults")
    afaults = []
    alist = flt.get("actuator", [])
    if not isinstance(alist, list):
        raise ConfigError(f"{flt.where('actuator')} must be an array of tables [[faults.actuator]]")
    for i, fd in enumerate(alist):
        afaults.append(_actuator_fault(src, i, fd, duration, int(seed)))
    _check_windows(src, afaults, duration)
    slist = flt.get("sensor", [])
    if not isinstance(slist, list):
        raise ConfigError(f"{flt.where('sensor')} must be an array of tables [[faults.sensor]]")
    sfaults = tuple(_sensor_fault(src, i, fd) for i, fd in enumerate(slist))
    if any(f.sensor == "camera" for f in sfaults) and not camera.enabled:
        raise ConfigError(f"{src}: a [[faults.sensor]] on the camera needs [sensors.camera] (enabled = true)")
    flt.finish()

    dg = top.sub("diagnosis")
    diag = params_from_table(DiagnosisParams, dg.entries(), f"{src}: [diagnosis]")

    dist_t = top.sub("disturbance")
    if "expr" in dist_t:
        texts, fns = _exprs(dist_t, "expr", "disturbance")
        dist = Disturbance(fns, texts)
    else:
        dist = Disturbance()
    dist_t.finish()

    ob = top.sub("observer")
    _refuse_broken_plugin(ob.where("type"), ob.data.get("type"))
    otype = ob.choice("type", tuple(OBSERVERS), "stw_tosm")
    otab = {k: v for k, v in ob.data.items() if k != "type"}
    oparams = params_from_table(OBSERVERS[otype].Params, otab, f"{src}: [observer]")

    det, dtype, dopts = _detection(top.sub("detection"))
    top.finish()

    return Scenario(
        source=src,
        name=name,
        description=description,
        duration=duration,
        dt_control=dt,
        plant=plant,
        seed=int(seed),
        controllers=tuple(specs),
        traj_times=t_arr,
        traj_points=p_arr,
        encoder_noise_std=noise,
        saturation=sat,
        faults=FaultSet(tuple(afaults), dist),
        observer_type=otype,
        observer_params=oparams,
        detection=det,
        camera=camera,
        sensor_faults=sfaults,
        diagnosis=diag,
        trajectory_info=info,
        declared=declared,
        raw=data,
        plant_params=plant_params,
        detector_type=dtype,
        detector_options=dopts,
        roles=roles,
    )


def _detector_type(de: Table) -> tuple[str, Any]:
    """[detection] type (a registry name: "band" or a plug-in) and its [detection.options]."""
    _refuse_broken_plugin(de.where("type"), de.data.get("type"))
    dtype = de.choice("type", tuple(DETECTORS), "band")
    raw = de.get("options")
    if raw is None:
        return dtype, None
    if not isinstance(raw, dict):
        raise ConfigError(f"{de.where('options')} must be a table [detection.options], got {raw!r}")
    cls = DETECTORS[dtype]
    if dtype == "band":
        raise ConfigError(f"{de.where('options')}: the built-in detector takes its settings in [detection] itself")
    params = getattr(cls, "Params", None)
    return dtype, raw if params is None else params_from_table(params, raw, f"{de.source}: [detection.options]")


def _detection(de: Table) -> tuple[DetectionParams, str, Any]:
    """[detection], [detection.uncertainty] (deltaftc.fdi.detection, deltaftc.fdi.threshold) and the
    detector's type and options."""
    dtype, dopts = _detector_type(de)
    d = DetectionParams()
    thr_raw = de.get("threshold")
    thr: tuple[float, float, float] | None = None
    if thr_raw is not None:
        scalar = isinstance(thr_raw, (int, float)) and not isinstance(thr_raw, bool)
        vals = [thr_raw] * 3 if scalar else de.numbers("threshold", 3)  # one for every channel
        if not all(is_number(x) and math.isfinite(x) and x > 0 for x in vals):
            raise ConfigError(f"{de.where('threshold')} must be finite numbers > 0 N, got {thr_raw}")
        thr = tuple(float(x) for x in vals)
    kw: dict[str, Any] = {}
    for key, lo, hi, unit in (
        ("noise_std", 0.0, 1e3, "N"), ("unmodelled", 0.0, 1e3, "N"), ("filter_time", 0.0, 1.0, "s"),
        ("estimate_filter_time", 0.0, 1.0, "s"), ("hold_time", 0.0, 1.0, "s"), ("isolation_window", 0.0, 10.0, "s"),
        ("release_ratio", 0.0, 1.0, ""), ("clear_time", 0.0, 10.0, "s"), ("mismatch_hold", 0.0, 1e3, "s"),
        ("change_time", 0.0, 1e3, "s"), ("change_hold", 0.0, 10.0, "s"), ("window", 0.0, 10.0, "s"),
        ("authority_time", 0.0, 1e3, "s"), ("reconstructed_noise_std", 0.0, 1e3, "N"),
        ("coupled_noise_std", 0.0, 1e3, "N"), ("valid_error", 0.0, 1.0, "m"),
    ):  # fmt: skip
        kw[key] = de.num(key, getattr(d, key), lo, hi, unit)
    kw["false_alarm_rate"] = de.num("false_alarm_rate", d.false_alarm_rate, unit="per hour", above=0.0)
    raw_u = de.get("uncertainty")
    if raw_u is False:
        unc = Uncertainty.none()
    elif raw_u is None or isinstance(raw_u, dict):
        unc = _uncertainty(de.sub("uncertainty"))
    else:
        raise ConfigError(f"{de.where('uncertainty')} must be a table [detection.uncertainty] or false, got {raw_u!r}")
    de.finish()
    d = DetectionParams(threshold=thr, uncertainty=unc, **kw)
    if not min(d.margin) > 0:
        raise ConfigError(
            f"{de.where('noise_std')}: the designed threshold is 0 N (noise_std = unmodelled = 0): every residual "
            "ripple would alarm; give noise_std or unmodelled > 0, or a threshold"
        )
    return d, dtype, dopts


def _uncertainty(ut: Table) -> Uncertainty:
    """[detection.uncertainty]: an interval [lo, hi] per plant parameter, the disturbance bound."""
    base = Uncertainty()
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(Uncertainty):
        if f.name == "disturbance":
            kw[f.name] = ut.num(f.name, base.disturbance, 0.0, 1e3, "N")
            continue
        v = ut.get(f.name, getattr(base, f.name))
        ok = isinstance(v, (list, tuple)) and len(v) == 2 and all(is_number(x) and math.isfinite(x) for x in v)
        if not ok or not 0 <= v[0] <= v[1]:
            raise ConfigError(f"{ut.where(f.name)} must be an interval [lo, hi] with 0 <= lo <= hi, got {v!r}")
        kw[f.name] = (float(v[0]), float(v[1]))
    ut.finish()
    return Uncertainty(**kw)


def _plant_params(pt: Table, variant: str, saturation: float, robot: DeltaRobot) -> PlantParams:
    """[plant]: the MuJoCo plant's parameters (`deltaftc.sim.plant_params`), each in its physical
    range; a payload (or masses) that the sliders cannot hold still at the home pose within the
    saturation force is rejected (`payload_capacity`)."""
    params, keys = parse_plant_table(pt.entries(), pt.where, variant)
    payload = params.payload if variant == "realistic" else 0.0
    cap = payload_capacity(robot, params, saturation)
    if payload > cap and "payload" in keys and cap >= 0:
        raise ConfigError(
            f"{pt.where(keys['payload'])} must be a payload in [0, {cap:.4g}] kg (the actuators' static capacity: "
            f"the holding force at the home pose reaches the {saturation:g} N saturation), got {payload:g} kg"
        )
    mass_keys = [keys[k] for k in ("m_a", "m_II", "m_e", "payload") if k in keys]
    if payload > cap and mass_keys:
        need = float(np.max(np.abs(static_forces(robot, params, payload))))
        raise ConfigError(
            f"{pt.where(mass_keys[0])}: the plant's masses need {need:.4g} N per slider to hold the home pose, "
            f"over the {saturation:g} N saturation ([actuator] saturation)"
        )
    return params


def _sensor_fault(src: str, i: int, fd: Any) -> SensorFault:
    t = Table(src, f"faults.sensor[{i}]", fd)
    sensor = t.choice("sensor", SENSORS, "encoder")
    ftype = t.choice("type", SENSOR_FAULT_TYPES, REQUIRED)
    onset = t.num("onset", REQUIRED, 0.0, 1e4, "s")
    duration = t.num("duration", math.inf, 0.0, 1e4, "s")
    ch = t.num("channel", REQUIRED, 1, 3)
    if not float(ch).is_integer():
        raise ConfigError(f"{t.where('channel')} must be 1, 2 or 3, got {ch!r}")
    units = {"bias": "m", "drift": "m/s", "gain": "(dimensionless)", "noise_burst": "m"}
    if ftype in units:
        val = t.num("value", REQUIRED, -1.0 if ftype != "noise_burst" else 0.0, 1.0, units[ftype])
    else:
        val = 0.0
    label = t.string("label", f"{sensor} {ftype}")
    t.finish()
    return SensorFault(sensor, ftype, int(ch), onset, duration, val, label)


# how an expression fault enters the applied force: eq 30, tau + delta_tau (the default), or eq 28,
# tau - beta delta (the expressions negated); scenarios/README.md, "The fault's sign"
EXPRESSION_SIGNS = ("eq30", "eq28")


def _actuator_fault(src: str, i: int, fd: Any, episode: float, seed: int) -> ActuatorFault:
    """[[faults.actuator]] entry i (`episode`: the scenario's duration, s; `seed`: its seed, the
    default of an intermittent pattern's)."""
    t = Table(src, f"faults.actuator[{i}]", fd)
    ftype = t.choice("type", FAULT_TYPES, REQUIRED)
    kind = FAULT_KINDS[ftype]  # its keys, ranges and units
    windows: tuple[tuple[float, float], ...] = ()
    if ftype == "intermittent" and "windows" in t:
        windows = _windows(t, episode)
        onset = windows[0][0]
    else:
        onset = t.num("onset", REQUIRED, 0.0, 1e4, "s")
    duration = t.num("duration", math.inf, -math.inf, math.inf, "s")
    if not duration > 0:
        raise ConfigError(f"{t.where('duration')} must be a duration > 0 s (absent: the fault stays), got {duration!r}")
    if ftype == "intermittent" and not windows:
        mean_on = _param(t, kind.param("mean_on"))
        mean_off = _param(t, kind.param("mean_off"))
        p = kind.param("seed")
        pattern_seed = t.integer(p.key, seed, int(p.lo), int(p.hi))
        windows = intermittent_windows(pattern_seed, onset, min(onset + duration, episode), mean_on, mean_off)
        if not windows:
            raise ConfigError(f"{t.where('onset')}: the intermittent pattern has no window inside the episode")
    elif windows and "duration" in t:
        raise ConfigError(f"{t.where('duration')}: an intermittent fault takes either windows or onset/duration")
    nu_raw = t.get("nu", "inf")
    if nu_raw == "inf":
        nu = math.inf
    elif is_number(nu_raw) and float(nu_raw) > 0:
        nu = float(nu_raw)
    else:
        raise ConfigError(f'{t.where("nu")} must be a growth rate > 0 in 1/s or "inf" (abrupt), got {nu_raw!r}')
    label = t.string("label", ftype)
    if ftype == "expression":
        texts, fns = _exprs(t, "expr", f"actuator fault {i}")
        if t.choice("sign", EXPRESSION_SIGNS, "eq30") == "eq28":  # tau - beta delta: the expressions negated
            texts = tuple(x if x.strip() in ("", "0", "0.0") else f"-({x})" for x in texts)
            fns = tuple(compile_expr(x, f"{t.where('expr')}[{j}] (actuator fault {i})") for j, x in enumerate(texts))
        t.finish()
        return ActuatorFault(ftype, onset, nu, exprs=fns, texts=texts, label=label, duration=duration)
    ch = t.num("channel", REQUIRED, 1, 3)
    if not float(ch).is_integer():
        raise ConfigError(f"{t.where('channel')} must be 1, 2 or 3, got {ch!r}")
    mag = kind.magnitude_param  # None: the kind has no magnitude (locked, dropout)
    val = 0.0 if mag is None else _param(t, mag)
    t.finish()
    return ActuatorFault(ftype, onset, nu, int(ch), val, label=label, duration=duration, windows=windows)


def _param(t: Table, p: Param) -> float:
    """The required numeric fault key ``p`` (`deltaftc.sim.fault_kinds`) in its valid range and unit."""
    return t.num(p.key, REQUIRED, p.lo, p.hi, p.unit)


def _windows(t: Table, episode: float) -> tuple[tuple[float, float], ...]:
    """``windows = [[start, end], ...]``: increasing, non-overlapping windows (s) of an intermittent fault."""
    v = t.get("windows")
    bad = ConfigError(f"{t.where('windows')} must be a list of [start, end] windows (s, start < end, in time order), "
                      f"got {v!r}")  # fmt: skip
    if not isinstance(v, list) or not v:
        raise bad
    out: list[tuple[float, float]] = []
    for w in v:
        if not (isinstance(w, list) and len(w) == 2 and all(is_number(x) for x in w)):
            raise bad
        a, b = float(w[0]), float(w[1])
        if not (0.0 <= a < b) or (out and a < out[-1][1]):
            raise bad
        out.append((a, b))
    return tuple(out)


def _check_windows(src: str, faults: list[ActuatorFault], episode: float) -> None:
    """Every window of a fault that ends (a duration, intermittent windows) starts inside the
    episode [0, episode) (a permanent fault may start after the end of a shortened episode: it
    never acts); two faults of one kind on one channel never overlap where one of them ends (two
    permanent ones stack: a later degradation adds to an earlier one); a slider is never locked
    twice at once."""
    for i, f in enumerate(faults):
        where = f"{src}: [[faults.actuator]] entry {i + 1} ({f.label!r})"
        for a, b in f.active_windows:
            if a >= episode and math.isfinite(b):
                raise ConfigError(f"{where}: its window starting at {a:g} s is outside the episode [0, {episode:g}) s")
        for j, g in enumerate(faults[:i]):
            if g.type != f.type or f.type == "expression" or g.channel != f.channel:
                continue
            overlap = any(a < d and c < b for a, b in f.active_windows for c, d in g.active_windows)
            if overlap and f.type == "locked":
                raise ConfigError(f"{where}: slider {f.channel} is already locked then (entry {j + 1}, {g.label!r})")
            if overlap and (f.windows or g.windows or math.isfinite(f.duration) or math.isfinite(g.duration)):
                raise ConfigError(f"{where}: its window overlaps entry {j + 1} ({g.label!r}), a {f.type} fault "
                                  f"on the same channel {f.channel}")  # fmt: skip
