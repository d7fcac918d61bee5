"""Closed loop against the bare MuJoCo step: what a control period of `run_episode` costs next to
the bare plant replaying the episode's recorded inputs, each stage's share in the Python engine,
and a sensor-fault episode (camera, encoder faults, kinematic diagnosis) beside the actuator-only one."""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Iterator
from typing import Any

import mujoco
import numpy as np

from deltaftc.bench.timing import Timer, median, timed
from deltaftc.controllers import REGISTRY
from deltaftc.engine import python_loop
from deltaftc.engine.episode import run_episode
from deltaftc.engine.kernel import bare_steps
from deltaftc.fdi.detection import Detector
from deltaftc.fdi.diagnosis import Diagnoser
from deltaftc.model.robot import DeltaRobot
from deltaftc.observers.stw_tosm import STWTOSM
from deltaftc.resources import scenario_path
from deltaftc.scenario.scenario import load_scenario
from deltaftc.scenario.trajectory import Trajectory, scenario_reference
from deltaftc.sim.plant import Plant, load_model


def setup(duration: float) -> dict[str, Any]:
    """The bench's episode: the paper scenario shortened to `duration` s with ftc_hinf, its robot,
    reference and one shared MjModel."""
    robot = DeltaRobot.default()
    sc = dataclasses.replace(load_scenario(robot=robot), duration=duration).with_controllers(["ftc_hinf"])
    n = int(round(sc.duration / sc.dt_control))
    ref = Trajectory(sc.traj_times, sc.traj_points).reference(robot, np.arange(n) * sc.dt_control)
    return {"robot": robot, "sc": sc, "spec": sc.controllers[0], "ref": ref, "n": n, "model": load_model(sc.plant)}


def episode(env: dict[str, Any], sc: Any = None, spec: Any = None, engine: str = "auto") -> Any:
    """One episode on the bench's shared model and reference (default: its scenario and controller)."""

    sc = env["sc"] if sc is None else sc
    plant = Plant(sc.plant, substeps=1, model=env["model"])
    spec = env["spec"] if spec is None else spec
    return run_episode(sc, spec, robot=env["robot"], reference=env["ref"], plant=plant, engine=engine)


def bare_plant(env: dict[str, Any], r: Any, compiled: bool = False) -> tuple[Timer, int]:
    """The bare plant replaying the episode's inputs: per period ctrl + applied force + sub-steps,
    driven from Python (mujoco bindings) or from compiled code (`kernel.bare_steps`)."""

    sc = env["sc"]
    plant = Plant(sc.plant, substeps=1, model=env["model"])
    ts = float(plant.model.opt.timestep)
    sub = plant.substeps = max(1, int(round(sc.dt_control / ts)))
    plant.set_state(env["ref"].q[0], np.zeros(3), env["robot"])
    m, d = plant.model, plant.data
    tau = np.ascontiguousarray(r["tau_sat"])
    frc = np.ascontiguousarray(r["fault"] + r["dist"])
    dof = plant.slider_dof
    step1, step2 = mujoco.mj_step1, mujoco.mj_step2
    n = len(tau)
    if compiled:
        bare_steps(plant, tau[:1], frc[:1])  # compile or load before timing
        plant.set_state(env["ref"].q[0], np.zeros(3), env["robot"])
        with timed() as tm:
            bare_steps(plant, tau, frc)
        return tm, n
    with timed() as tm:
        for k in range(n):
            d.ctrl[:] = tau[k]
            d.qfrc_applied[dof] = frc[k]
            for _ in range(sub):
                step2(m, d)
                step1(m, d)
    return tm, n


STAGES = (
    "sensing (encoders, diagnosis of readings)",
    "model (FK, J, M, M^-1, G)",
    "observer (STW-TOSM, 10 sub-steps)",
    "detector + actuator diagnosis",
    "controller",
    "faults + disturbance",
    "MuJoCo step (2 x 0.5 ms)",
    "plant health check (every 10th period)",
)


@contextlib.contextmanager
def stage_probes(acc: dict[str, float], controller_cls: type) -> Iterator[None]:
    """Wrap each stage's entry point (a class's method, or a function as the Python engine's loop
    names it) with a perf_counter accumulator (restored on exit)."""

    probes: list[tuple[Any, str, str]] = [
        (python_loop, "read_encoders", STAGES[0]),
        (python_loop, "camera_step", STAGES[0]),
        (Diagnoser, "reading", STAGES[0]),
        (DeltaRobot, "model_terms", STAGES[1]),
        (STWTOSM, "update", STAGES[2]),
        (Detector, "update", STAGES[3]),
        (Diagnoser, "actuator", STAGES[3]),
        (controller_cls, "control", STAGES[4]),
        (python_loop, "fault_env", STAGES[5]),
        (python_loop, "fault_forces", STAGES[5]),
        (python_loop, "lock_targets", STAGES[5]),
        (Plant, "step", STAGES[6]),
        (python_loop, "plant_health", STAGES[7]),
    ]
    saved = []
    pc = time.perf_counter
    for cls, name, stage in probes:
        own = name in cls.__dict__
        orig = getattr(cls, name)
        saved.append((cls, name, own, cls.__dict__.get(name)))

        def wrap(fn: Callable[..., Any], stage: str = stage) -> Callable[..., Any]:
            def probe(*a: Any, **kw: Any) -> Any:
                t0 = pc()
                try:
                    return fn(*a, **kw)
                finally:
                    acc[stage] = acc.get(stage, 0.0) + (pc() - t0)

            return probe

        setattr(cls, name, wrap(orig))
    try:
        yield
    finally:
        for cls, name, own, orig in reversed(saved):
            if own:
                setattr(cls, name, orig)
            else:
                delattr(cls, name)


def bench_closed_loop(env: dict[str, Any], reps: int, log: Callable[[str], None]) -> dict[str, Any]:
    """Per control period: the compiled closed loop (default engine), the Python engine, the bare
    plant from Python and from compiled code; ratios within each repetition, medians reported."""
    cols: dict[str, list[float]] = {k: [] for k in ("loop", "loop_py", "bare", "bare_c", "loop_w", "bare_w")}
    ratios, ratios_c, ratios_py, ratios_wall = [], [], [], []
    r = None
    episode(env)  # warm-up (imports, compiled-code cache)
    for i in range(reps):
        with timed() as tl:
            r = episode(env)
        n = r.n
        with timed() as tp:
            rpy = episode(env, engine="python")
        tb, nb = bare_plant(env, r)
        tc, _ = bare_plant(env, r, compiled=True)
        cols["loop"].append(tl.cpu / n * 1e6)
        cols["loop_py"].append(tp.cpu / rpy.n * 1e6)
        cols["bare"].append(tb.cpu / nb * 1e6)
        cols["bare_c"].append(tc.cpu / nb * 1e6)
        cols["loop_w"].append(tl.wall / n * 1e6)
        cols["bare_w"].append(tb.wall / nb * 1e6)
        ratios.append(cols["loop"][-1] / cols["bare"][-1])
        ratios_c.append(cols["loop"][-1] / cols["bare_c"][-1])
        ratios_py.append(cols["loop_py"][-1] / cols["bare"][-1])
        ratios_wall.append(cols["loop_w"][-1] / cols["bare_w"][-1])
        log(
            f"  rep {i + 1}/{reps}: compiled loop {cols['loop'][-1]:.0f} us, Python engine {cols['loop_py'][-1]:.0f} us, "
            f"bare {cols['bare'][-1]:.0f} us (compiled {cols['bare_c'][-1]:.0f} us) per period -> {ratios[-1]:.2f}x"
        )
    assert r is not None
    # stage shares of the Python engine: a profiling run (the probes cost ~0.3 us per call)

    acc: dict[str, float] = {}
    with stage_probes(acc, REGISTRY[env["spec"].type]), timed() as tp:
        rp = episode(env, engine="python")
    n = rp.n
    total = tp.wall / n * 1e6
    stages = {s: acc.get(s, 0.0) / n * 1e6 for s in STAGES}
    stages["loop glue, plant reads, logging (rest)"] = total - sum(stages.values())
    loop, bare_c = median(cols["loop"]), median(cols["bare_c"])
    return {
        "episode": {"scenario": env["sc"].name, "controller": env["spec"].name, "plant": env["sc"].plant, "periods": n},
        "status": r.status,
        "engine": r.extra.get("engine"),
        "repetitions": reps,
        "closed_loop_us_per_period": loop,
        "bare_step_us_per_period": median(cols["bare"]),
        "bare_step_compiled_us_per_period": bare_c,
        "python_engine_us_per_period": median(cols["loop_py"]),
        "closed_loop_us_per_period_wall": median(cols["loop_w"]),
        "bare_step_us_per_period_wall": median(cols["bare_w"]),
        "ratio_per_repetition": [round(x, 3) for x in ratios],
        "ratio_wall_per_repetition": [round(x, 3) for x in ratios_wall],
        "ratio": median(ratios),
        "ratio_wall": median(ratios_wall),
        "ratio_over_compiled_bare_step": median(ratios_c),
        "python_engine_ratio": median(ratios_py),
        "compiled_over_python_engine": median([a / b for a, b in zip(cols["loop_py"], cols["loop"], strict=True)]),
        "mujoco_share_of_compiled_loop": bare_c / loop,
        "bare_definition": "per period: d.ctrl and d.qfrc_applied written, then 2 x (mj_step2 + mj_step1), "
        "replaying the episode's recorded inputs, from Python through the mujoco bindings "
        "(bare_step_compiled: the same from compiled code)",
        "stage_us_per_period": {k: round(v, 2) for k, v in stages.items()},
        "stage_share": {k: round(v / total, 4) for k, v in stages.items()},
        "stage_shares_engine": "python",
        "profiled_total_us_per_period_wall": round(total, 2),
        "_result": r,
    }


def bench_sensor_side(env: dict[str, Any], reps: int, log: Callable[[str], None]) -> dict[str, Any]:
    """Per control period in the compiled engine: the sensor_faults scenario (camera at 200 Hz,
    encoder bias and freeze, kinematic diagnosis) beside the bench's actuator-only paper episode,
    same duration, controller and plant, alternated within each repetition; best of `reps`."""
    robot, paper = env["robot"], env["sc"]
    sc = load_scenario(scenario_path("sensor_faults"), robot=robot)
    sc = dataclasses.replace(sc, duration=paper.duration).with_controllers([env["spec"].type])
    senv = dict(env, sc=sc, spec=sc.controllers[0], ref=scenario_reference(sc, robot))
    cols: dict[str, list[float]] = {"actuator": [], "sensor": []}
    r = episode(senv, engine="compiled")  # warm-up (compiled-code cache)
    for i in range(reps):
        with timed() as ta:
            ra = episode(env, engine="compiled")
        with timed() as ts:
            r = episode(senv, engine="compiled")
        cols["actuator"].append(ta.cpu / ra.n * 1e6)
        cols["sensor"].append(ts.cpu / r.n * 1e6)
        log(
            f"  rep {i + 1}/{reps}: compiled, paper {cols['actuator'][-1]:.1f} us, sensor_faults {cols['sensor'][-1]:.1f} us per period"
        )
    best_a, best_s = min(cols["actuator"]), min(cols["sensor"])
    return {
        "episode": {"scenario": sc.name, "controller": sc.controllers[0].name, "periods": r.n},
        "engine": r.extra.get("engine"),
        "sensor_events": len(r.events),
        "repetitions": reps,
        "actuator_only_us_per_period": best_a,
        "sensor_faults_us_per_period": best_s,
        "ratio": best_s / best_a,
        "ratio_per_repetition": [round(s / a, 3) for a, s in zip(cols["actuator"], cols["sensor"], strict=True)],
        "definition": "CPU per period of run_episode(engine='compiled'), best of the repetitions",
    }
