"""One fault episode: the closed loop around the MuJoCo plant, in either engine.

`run_episode` builds the episode (plant at the reference's start, sensors, observer, controller,
detector, diagnoser: an `Episode`), runs its loop in the Python engine
(`deltaftc.engine.python_loop`) or the compiled one (`deltaftc.engine.kernel`), with
bit-identical results, and returns the record as an `EpisodeResult`.

Controllers and observers see only the readings and their own analytical model; the true
state is recorded beside the estimates, for metrics.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from deltaftc.controllers import REGISTRY as CONTROLLERS
from deltaftc.controllers.tuning import operating_point, protocol_params
from deltaftc.engine import kernel
from deltaftc.engine.python_loop import run_python
from deltaftc.engine.setup import Episode
from deltaftc.engine.stages import PREPARED_SERIES
from deltaftc.fdi.detection import DETECTORS
from deltaftc.fdi.diagnosis import Diagnoser
from deltaftc.fdi.threshold import fault_free_band, payload_split
from deltaftc.interface import Controller
from deltaftc.memo import Identity, Memo
from deltaftc.model.robot import DeltaRobot
from deltaftc.observers import REGISTRY as OBSERVERS
from deltaftc.record import SERIES, EpisodeResult
from deltaftc.scenario.scenario import ControllerSpec, Scenario, load_scenario
from deltaftc.scenario.trajectory import Reference, scenario_reference
from deltaftc.sim.mjcf import build_model
from deltaftc.sim.plant import Plant
from deltaftc.sim.sensors import sensor_streams

ENGINES = ("auto", "compiled", "python")


def make_controller(spec: ControllerSpec, robot: DeltaRobot, dt: float, saturation: float = math.inf) -> Controller:
    """Instantiate a controller, its gains left at 0 resolved by the tuning protocol (controllers/tuning.py),
    told the actuator limit (N) the loop saturates its command at."""
    cls = CONTROLLERS[spec.type]
    controller = cls(robot, protocol_params(spec.params, robot.model_terms(robot.q0).Minv), dt)
    controller.saturation = float(saturation)
    return controller


def run_episode(
    scenario: Scenario,
    spec: ControllerSpec,
    seed: int | None = None,
    robot: DeltaRobot | None = None,
    reference: Reference | None = None,
    progress: Callable[[int], None] | None = None,
    plant: Plant | None = None,
    engine: str = "auto",
) -> EpisodeResult:
    """Run one controller through the scenario on a fresh MuJoCo plant; never raises on divergence.

    engine: ``"python"`` (`deltaftc.engine.python_loop`), ``"compiled"`` (`deltaftc.engine.kernel`;
    EngineUnavailable when it cannot run this scenario) or ``"auto"`` (compiled where it can, else
    Python).  Both give bit-identical results; ``extra["engine"]`` says which ran.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    wall0 = time.perf_counter()
    e = prepare_episode(scenario, spec, seed, robot, reference, progress, plant)
    engine_used, outcome = "python", None
    if engine != "python":
        why = kernel.unsupported_reason(scenario, spec, e.plant)
        if why is None:
            outcome = kernel.run_compiled(e)
            engine_used = "compiled"
        elif engine == "compiled":
            raise kernel.EngineUnavailable(why)
    if outcome is None:
        outcome = run_python(e)
    extra = {
        "controller_params": _params_dict(e.controller.params),
        "engine": engine_used,
        "operating_point": operating_point(e.controller.params, e.robot.model_terms(e.robot.q0).Minv),
    }
    return episode_record(e, spec.name, outcome, wall0, extra)


def episode_record(
    e: Episode,
    label: str,
    outcome: Any,
    wall0: float,
    extra: dict[str, Any],
    alarms: list[tuple[float, int]] | None = None,
    copy: bool = False,
) -> EpisodeResult:
    """The `EpisodeResult` of episode e's first ``outcome.last`` periods (a `LoopOutcome`), labelled
    ``label``; ``alarms``: the detector's rising edges (default: those the detector holds); ``copy``:
    copy the arrays (a record taken while the episode may go on)."""
    sc, n = e.scenario, outcome.last
    for name, limit in zip(PREPARED_SERIES, e.detector.alarm_limits(), strict=True):
        e.series[list(SERIES).index(name)] = limit
    cut = (lambda a: a.copy()) if copy else (lambda a: a)  # noqa: E731
    return EpisodeResult(
        controller=label,
        scenario=sc.name,
        plant=sc.plant,
        seed=e.seed,
        dt=sc.dt_control,
        fault_time=sc.fault_time,
        faulty_channels=sc.faults.faulty_channels(),
        threshold=list(sc.detection.margin),
        t=cut(e.t[:n]),
        series={name: cut(e.series[i, :n]) for i, name in enumerate(SERIES)},
        qpos=cut(e.qpos[:n]),
        status=outcome.status,
        reason=outcome.reason,
        t_detect=e.diag.t_detect,
        alarms=[(float(a), int(c)) for a, c in e.detector.alarms] if alarms is None else alarms,
        events=list(e.diag.events) if copy else e.diag.events,
        faults=declared_faults(sc),
        isolated_channels=sorted(e.diag.isolated),
        max_constraint_violation=outcome.max_violation,
        max_tilt=outcome.max_tilt,
        wall_time=time.perf_counter() - wall0,
        extra=extra,
        horizon=int(e.n),
        out_of_model=e.diag.out_of_model,
    )


def prepare_episode(
    scenario: Scenario,
    spec: ControllerSpec,
    seed: int | None = None,
    robot: DeltaRobot | None = None,
    reference: Reference | None = None,
    progress: Callable[[int], None] | None = None,
    plant: Plant | None = None,
) -> Episode:
    """The episode ready to run in either engine: the plant at the reference's start, the
    sensors, observer, controller, detector and diagnoser reset, the record empty (NaN)."""
    robot = robot or DeltaRobot.default()
    seed = scenario.seed if seed is None else int(seed)
    dt = scenario.dt_control
    plant = plant or Plant(scenario.plant, substeps=1, model=build_model(scenario.plant, scenario.plant_params))
    ts = float(plant.model.opt.timestep)
    plant.substeps = max(1, int(round(dt / ts)))
    if abs(plant.substeps * ts - dt) > 1e-12:
        raise ValueError(f"dt_control={dt} is not a multiple of the MuJoCo timestep {ts}")
    n = int(round(scenario.duration / dt))
    t = np.arange(n) * dt
    if reference is None:
        reference = scenario_reference(scenario, robot)
    enc_faults = tuple(f for f in scenario.sensor_faults if f.sensor == "encoder")
    cam_faults = tuple(f for f in scenario.sensor_faults if f.sensor == "camera")
    plant.set_state(reference.q[0], np.zeros(3), robot)
    controller = make_controller(spec, robot, dt, scenario.saturation)
    controller.reset()
    det = scenario.detection
    lo, hi, split, dmp = shared_band(robot, reference, n, det.uncertainty, max(1, int(round(det.window / dt))))
    detector = DETECTORS[scenario.detector_type](det, dt, lo, hi, n, options=scenario.detector_options)
    if scenario.detector_type == "band":  # a plug-in's residual need not be the lumped force the split bounds
        detector.payload_split(split, dmp)
    return Episode(
        scenario=scenario,
        seed=seed,
        robot=robot,
        plant=plant,
        t=t,
        reference=reference,
        sensors=sensor_streams(t, scenario.encoder_noise_std, enc_faults, scenario.camera, cam_faults, seed),
        observer=OBSERVERS[scenario.observer_type](robot, scenario.observer_params),
        controller=controller,
        detector=detector,
        diag=Diagnoser(
            scenario.diagnosis, detector, scenario.camera, robot, dt, scenario.encoder_noise_std, n, reference.q[:n]
        ),
        series=np.full((len(SERIES), n, 3), np.nan),
        qpos=np.full((n, plant.model.nq), np.nan),
        progress=progress,
    )


# The set-up that every episode of a reference shares, made once: the fault-free band along it
# (the model, the plant variant's MjModel and the reference itself are shared by their callers:
# `deltaftc.study`, the campaign worker, `build_model`'s cache).  Keyed by the reference object
# (held weakly, as the robot: a new reference, even an equal one, makes its own band) and the band's inputs.
_BANDS: Memo[tuple[Any, ...]] = Memo(maxsize=16)


def shared_band(
    robot: DeltaRobot, reference: Reference, n: int, uncertainty: Any, window_steps: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, float]]:
    """`fault_free_band` and `payload_split` along the first n samples of `reference`, computed
    once per (robot, reference, n, uncertainty, window); (lo, hi, split, dm_p), the arrays fresh
    copies (an episode may change them)."""
    r = reference

    def make() -> tuple[Any, ...]:
        args = (robot, r.p[:n], r.pdd[:n], r.qd[:n], r.qdd[:n], uncertainty, window_steps)
        return (*fault_free_band(*args), *payload_split(*args))

    lo, hi, split, dmp = _BANDS.get_or_make((Identity(robot), Identity(reference), n, uncertainty, window_steps), make)
    return lo.copy(), hi.copy(), split.copy(), dmp


def load_compiled(
    sc: Scenario, specs: Any, robot: DeltaRobot | None = None, reference: Reference | None = None
) -> None:
    """Compile (first use of the code on this machine) or load the compiled loop of each of
    `specs` that runs compiled, once per loop (`kernel.loop_key`), by running its first two periods."""
    tiny = dataclasses.replace(sc, duration=2 * sc.dt_control)
    seen = set()
    for spec in specs:
        key = kernel.loop_key(sc, spec)
        if key is not None and key not in seen:
            seen.add(key)
            run_episode(tiny, spec, robot=robot, reference=reference, engine="compiled")


def warm() -> None:
    """Compile or load the compiled loop of every default controller (a worker pool's forkserver
    calls this once, so that every forked worker inherits the loaded code)."""
    sc = load_scenario()
    load_compiled(sc, sc.controllers)


def declared_faults(scenario: Scenario) -> list[dict[str, Any]]:
    """The scenario's faults as ground truth for the metrics (class, component, channels, onset)."""
    out = [
        {"class": "actuator", "component": "actuator", "channels": f.channels(), "onset": f.onset, "label": f.label,
         "windows": [[a, b if math.isfinite(b) else None] for a, b in f.active_windows]}
        for f in scenario.faults.actuator
    ]  # fmt: skip
    out += [
        {
            "class": "sensor",
            "component": f.sensor,
            "channels": [f.channel],
            "onset": f.onset,
            "label": f.label,
            "type": f.type,
        }
        for f in scenario.sensor_faults
    ]
    return out


def _params_dict(p: Any) -> dict[str, Any]:
    out = {}
    for f in dataclasses.fields(p):
        v = getattr(p, f.name)
        out[f.name] = v if not isinstance(v, float) or math.isfinite(v) else str(v)
    return out
