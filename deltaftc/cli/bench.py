"""`deltaftc bench`: what a control period of the closed loop costs next to the bare MuJoCo step.

    deltaftc bench [--json FILE] [--quick]

All in one run, on the realistic plant and the paper scenario (ftc_hinf):

* closed loop over bare step: a plain `run_episode` (sensing, FK, model, observer, detector,
  diagnosis, controller, faults, in-memory logging) in its default engine (compiled,
  `deltaftc.engine.kernel`) against the bare plant replaying the episode's recorded inputs (per
  control period: write ctrl and the applied force, then the MuJoCo sub-steps; nothing else)
  from Python through the mujoco bindings; beside it the same episode in the Python engine and
  the bare plant driven from compiled code (physics alone); interleaved, same process;
* each stage's share in the Python engine, from a profiling run (perf_counter around each
  stage's call), and MuJoCo's share of the compiled loop;
* rerun recording overhead, (episode + write_recording) / episode;
* render + overlay + H.264 encode frames per second at 640x480;
* campaign throughput with 1 and 2 local workers;
* batch mode (deltaftc.engine.batch, B = 64 compiled episodes on one thread per core) against
  one-at-a-time episodes in the default (compiled) and the Python engine, wall-clock throughput,
  and its time per episode for campaign-like workloads of 16, 64 and 256 short episodes.

Timings on a shared machine are noisy: per-period costs are CPU time of this process
(`time.process_time`, which does not count the time other jobs hold the cores), wall time is
reported beside it, ratios are taken within one repetition (the two sides interleaved) and
their median is reported, and the load average is recorded before and after.  Recording,
rendering and campaign numbers come from the modules that own them (imported lazily; "n/a"
when a module or its dependency is missing).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime
import importlib
import json
import math
import os
import platform
import statistics
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

TARGETS: dict[str, tuple[str, float, str]] = {
    # key: (comparison, target, what)
    "closed_loop_over_bare_step": ("<=", 2.0, "closed loop / bare MuJoCo step (same control period)"),
    "recording_overhead": ("<=", 1.10, "(episodes + rerun recording) / episodes, as deltaftc run"),
    "render_fps": (">=", 30.0, "render + encode fps at 640x480"),
    "campaign_speedup_2_workers": (">=", 1.8, "campaign throughput, 2 workers / 1 worker"),
    "batch_speedup": (">=", 5.0, "batch (B=64) / one-at-a-time episode throughput (same engine, wall)"),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", default=None, metavar="FILE", help="also write the results as JSON to FILE")
    p.add_argument("--quick", action="store_true", help="shorter episodes and fewer repetitions (about a minute)")


def run(args: argparse.Namespace) -> int:
    res = run_bench(quick=bool(args.quick), log=lambda s: print(s, file=sys.stderr, flush=True))
    print(format_table(res))
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(res, indent=2, default=_json_default) + "\n")
        print(f"wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of tools/bench.py (same options as `deltaftc bench`)."""
    ap = argparse.ArgumentParser(prog="bench", description=__doc__.splitlines()[0])
    add_arguments(ap)
    return run(ap.parse_args(argv))


# =============================================================================================
# timing helpers
# =============================================================================================
@dataclasses.dataclass
class _Timer:
    cpu: float = 0.0
    wall: float = 0.0


@contextlib.contextmanager
def _timed() -> Iterator[_Timer]:
    t = _Timer()
    c0, w0 = time.process_time(), time.perf_counter()
    try:
        yield t
    finally:
        t.cpu, t.wall = time.process_time() - c0, time.perf_counter() - w0


def _loadavg() -> list[float] | None:
    return [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None


def machine_info() -> dict[str, Any]:
    import mujoco

    cpu = platform.processor() or ""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "cpus_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "mujoco": mujoco.__version__,
        "numba": _version("numba"),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    return info


def _version(mod: str) -> str | None:
    try:
        return importlib.import_module(mod).__version__
    except Exception:  # noqa: BLE001
        return None


def _median(xs: list[float]) -> float:
    return float(statistics.median(xs))


# =============================================================================================
# 1. closed loop vs bare step, stage shares
# =============================================================================================
def _setup(duration: float) -> dict[str, Any]:
    from deltaftc.model.robot import DeltaRobot
    from deltaftc.scenario.scenario import load_scenario
    from deltaftc.scenario.trajectory import Trajectory
    from deltaftc.sim.plant import load_model

    robot = DeltaRobot.default()
    sc = dataclasses.replace(load_scenario(robot=robot), duration=duration).with_controllers(["ftc_hinf"])
    n = int(round(sc.duration / sc.dt_control))
    ref = Trajectory(sc.traj_times, sc.traj_points).reference(robot, np.arange(n) * sc.dt_control)
    return {"robot": robot, "sc": sc, "spec": sc.controllers[0], "ref": ref, "n": n, "model": load_model(sc.plant)}


def _episode(env: dict[str, Any], sc: Any = None, spec: Any = None, engine: str = "auto") -> Any:
    """One episode on the bench's shared model and reference (default: its scenario and controller)."""
    from deltaftc.engine.episode import run_episode
    from deltaftc.sim.plant import Plant

    sc = env["sc"] if sc is None else sc
    plant = Plant(sc.plant, substeps=1, model=env["model"])
    spec = env["spec"] if spec is None else spec
    return run_episode(sc, spec, robot=env["robot"], reference=env["ref"], plant=plant, engine=engine)


def _bare(env: dict[str, Any], r: Any, compiled: bool = False) -> tuple[_Timer, int]:
    """The bare plant replaying the episode's inputs: per period ctrl + applied force + sub-steps,
    driven from Python (mujoco bindings) or from compiled code (`kernel.bare_steps`)."""
    import mujoco

    from deltaftc.sim.plant import Plant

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
        from deltaftc.engine.kernel import bare_steps

        bare_steps(plant, tau[:1], frc[:1])  # compile or load before timing
        plant.set_state(env["ref"].q[0], np.zeros(3), env["robot"])
        with _timed() as tm:
            bare_steps(plant, tau, frc)
        return tm, n
    with _timed() as tm:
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
def _stage_probes(acc: dict[str, float], controller_cls: type) -> Iterator[None]:
    """Wrap each stage's entry point with a perf_counter accumulator (restored on exit)."""
    from deltaftc.fdi.detection import Detector
    from deltaftc.fdi.diagnosis import Diagnoser
    from deltaftc.model.robot import DeltaRobot
    from deltaftc.observers.stw_tosm import STWTOSM
    from deltaftc.sim.faults import FaultSet
    from deltaftc.sim.plant import Plant
    from deltaftc.sim.sensors import Camera, Encoders

    probes = [
        (Encoders, "read", STAGES[0]),
        (Camera, "step", STAGES[0]),
        (Diagnoser, "reading", STAGES[0]),
        (DeltaRobot, "model_terms", STAGES[1]),
        (STWTOSM, "update", STAGES[2]),
        (Detector, "update", STAGES[3]),
        (Diagnoser, "actuator", STAGES[3]),
        (controller_cls, "control", STAGES[4]),
        (FaultSet, "evaluate", STAGES[5]),
        (Plant, "step", STAGES[6]),
        (Plant, "health", STAGES[7]),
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
    _episode(env)  # warm-up (imports, compiled-code cache)
    for i in range(reps):
        with _timed() as tl:
            r = _episode(env)
        n = r.n
        with _timed() as tp:
            rpy = _episode(env, engine="python")
        tb, nb = _bare(env, r)
        tc, _ = _bare(env, r, compiled=True)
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
    from deltaftc.controllers import REGISTRY

    acc: dict[str, float] = {}
    with _stage_probes(acc, REGISTRY[env["spec"].type]), _timed() as tp:
        rp = _episode(env, engine="python")
    n = rp.n
    total = tp.wall / n * 1e6
    stages = {s: acc.get(s, 0.0) / n * 1e6 for s in STAGES}
    stages["loop glue, plant reads, logging (rest)"] = total - sum(stages.values())
    loop, bare_c = _median(cols["loop"]), _median(cols["bare_c"])
    return {
        "episode": {"scenario": env["sc"].name, "controller": env["spec"].name, "plant": env["sc"].plant, "periods": n},
        "status": r.status,
        "engine": r.extra.get("engine"),
        "repetitions": reps,
        "closed_loop_us_per_period": loop,
        "bare_step_us_per_period": _median(cols["bare"]),
        "bare_step_compiled_us_per_period": bare_c,
        "python_engine_us_per_period": _median(cols["loop_py"]),
        "closed_loop_us_per_period_wall": _median(cols["loop_w"]),
        "bare_step_us_per_period_wall": _median(cols["bare_w"]),
        "ratio_per_repetition": [round(x, 3) for x in ratios],
        "ratio_wall_per_repetition": [round(x, 3) for x in ratios_wall],
        "ratio": _median(ratios),
        "ratio_wall": _median(ratios_wall),
        "ratio_over_compiled_bare_step": _median(ratios_c),
        "python_engine_ratio": _median(ratios_py),
        "compiled_over_python_engine": _median([a / b for a, b in zip(cols["loop_py"], cols["loop"], strict=True)]),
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


# =============================================================================================
# 2. recording, rendering, campaign (other modules; lazily)
# =============================================================================================
def _optional(what: str, fn: Callable[[], dict[str, Any]], log: Callable[[str], None]) -> dict[str, Any]:
    try:
        return fn()
    except Exception as exc:  # noqa: BLE001 - a missing module or dependency is "n/a", not a failure
        log(f"  {what}: n/a ({type(exc).__name__}: {exc})")
        return {"value": None, "reason": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(limit=3)}


def bench_recording(env: dict[str, Any], reps: int = 3) -> dict[str, Any]:
    """(episodes + write_recording) / episodes, CPU time, median over `reps` interleaved pairs.

    The headline is what `deltaftc run` does: the paper scenario's controllers (all four, the
    bench's episode length), then one recording of them.  Beside it: one controller alone
    (``single_controller_value``; fixed per-file costs weigh more), and ``first_write_value``,
    which adds ``import rerun`` (once per process, whatever is recorded)."""
    from deltaftc.scenario.scenario import load_scenario

    with _timed() as ti:
        importlib.import_module("rerun")
    rec = importlib.import_module("deltaftc.viz.recording")
    sc_all = dataclasses.replace(load_scenario(robot=env["robot"]), duration=env["sc"].duration)

    def episodes(sc: Any) -> dict[str, Any]:
        return {spec.name: _episode(env, sc, spec) for spec in sc.controllers}

    res: dict[str, Any] = {"import_rerun_cpu_s": ti.cpu}
    with tempfile.TemporaryDirectory(prefix="deltaftc-bench-") as tmp:
        for key, sc in (("paper_run", sc_all), ("single_controller", env["sc"])):
            ratios, ratios_wall, ep, wr = [], [], [], []
            for i in range(reps):
                with _timed() as te:
                    results = episodes(sc)
                with _timed() as tr:
                    rec.write_recording(results, sc, Path(tmp) / f"{key}{i}.rrd", env["robot"])
                ratios.append((te.cpu + tr.cpu) / te.cpu)
                ratios_wall.append((te.wall + tr.wall) / te.wall)
                ep.append(te.cpu)
                wr.append(tr.cpu)
            e, w = _median(ep), _median(wr)
            res[key] = {
                "controllers": [c.name for c in sc.controllers],
                "value": _median(ratios),
                "ratios": ratios,
                "wall_value": _median(ratios_wall),
                "episodes_cpu_s": e,
                "recording_cpu_s": w,
                "first_write_value": (e + w + ti.cpu) / e,
                "rrd_bytes": (Path(tmp) / f"{key}{reps - 1}.rrd").stat().st_size,
            }
    res["value"] = res["paper_run"]["value"]
    res["single_controller_value"] = res["single_controller"]["value"]
    res["first_write_value"] = res["paper_run"]["first_write_value"]
    res["periods"] = env["n"]
    return res


def bench_render(quick: bool) -> dict[str, Any]:
    render = importlib.import_module("deltaftc.viz.render")
    n_frames = 30 if quick else 60
    fps = float(render.measure_fps(640, 480, n_frames=n_frames))
    return {"value": fps, "width": 640, "height": 480, "frames": n_frames}


def bench_campaign(quick: bool) -> dict[str, Any]:
    campaign = importlib.import_module("deltaftc.campaign.campaign")
    from deltaftc.resources import SCENARIO_DIR

    spec = campaign.load_campaign(SCENARIO_DIR / "campaign_paper.toml")
    if quick:
        n_ep, spec = 4, spec.with_duration(0.5).with_controllers(["ftc_hinf", "hinf"])
    else:  # the campaign's own 4 s episodes, enough of them that worker start-up (~1 s) does not dominate
        n_ep = 32
    out = campaign.measure_speedup(spec, n_episodes=n_ep, workers=(1, 2), repeats=1 if quick else 2)
    out = dict(out)
    out["value"] = out.get("speedup")
    return out


# =============================================================================================
# 3. batch mode
# =============================================================================================
def campaign_like_scenarios(sc: Any, count: int, seed: int = 7) -> tuple[list[Any], list[int]]:
    """Per-episode scenarios of one structure: a bias fault with drawn channel, onset and
    magnitude on top of the scenario's disturbance, and a drawn noise seed."""
    from deltaftc.sim.faults import ActuatorFault, FaultSet

    rng = np.random.default_rng(seed)
    out, seeds = [], []
    for _ in range(count):
        f = ActuatorFault(
            "bias",
            onset=float(rng.uniform(min(0.2, 0.4 * sc.duration), 0.8 * sc.duration)),
            nu=float(rng.choice([math.inf, 50.0])),
            channel=int(rng.integers(1, 4)),
            value=float(rng.uniform(-30.0, 30.0)),
            label="bias",
        )
        out.append(dataclasses.replace(sc, faults=FaultSet((f,), sc.faults.disturbance)))
        seeds.append(int(rng.integers(0, 2**32 - 1)))
    return out, seeds


WORKLOAD_SIZES = (16, 64, 256)


def bench_batch(
    quick: bool,
    log: Callable[[str], None],
    duration: float = 0.5,
    batch: int | None = None,
    sizes: tuple[int, ...] = WORKLOAD_SIZES,
) -> dict[str, Any]:
    """Batch mode against one-at-a-time episodes (B = `batch`, default 64), and
    the batch's time per episode for campaign-like workloads of `sizes` episodes."""
    from deltaftc.analysis.metrics import episode_metrics
    from deltaftc.engine.batch import run_batch
    from deltaftc.engine.episode import run_episode
    from deltaftc.sim.plant import Plant

    env = _setup(duration)
    sc, spec, robot, ref, model = env["sc"], env["spec"], env["robot"], env["ref"], env["model"]
    B = batch or 64
    n_single = min(B, 4 if quick else 8)
    rounds = 1 if quick else 2
    scs, seeds = campaign_like_scenarios(sc, max(B, *sizes))

    def plants(k: int) -> list[Any]:
        return [Plant(sc.plant, substeps=1, model=model) for _ in range(k)]

    from deltaftc.engine.batch import default_threads

    single_cpu, single_wall, py_wall, batch_cpu, batch_wall = [], [], [], [], []
    identical = True
    for i in range(rounds):
        ps = plants(n_single)
        with _timed() as ts:
            singles = [
                run_episode(scs[b], spec, seed=seeds[b], robot=robot, reference=ref, plant=ps[b])
                for b in range(n_single)
            ]
        ps = plants(n_single)
        with _timed() as tpy:
            for b in range(n_single):
                run_episode(scs[b], spec, seed=seeds[b], robot=robot, reference=ref, plant=ps[b], engine="python")
        ps = plants(B)
        with _timed() as tb:
            rb = run_batch(sc, spec, seeds[:B], scenarios=scs[:B], plants=ps, robot=robot, reference=ref)
        single_cpu.append(ts.cpu / n_single)
        single_wall.append(ts.wall / n_single)
        py_wall.append(tpy.wall / n_single)
        batch_cpu.append(tb.cpu / B)
        batch_wall.append(tb.wall / B)
        for a, b in zip(singles, rb, strict=False):
            same = all(np.array_equal(a.series[k], b.series[k], equal_nan=True) for k in a.series)
            identical &= same and episode_metrics(a) == episode_metrics(b)
        log(
            f"  round {i + 1}/{rounds}: one-at-a-time {single_wall[-1] * 1e3:.0f} ms/episode (Python engine "
            f"{py_wall[-1] * 1e3:.0f} ms), batch of {B} {batch_wall[-1] * 1e3:.0f} ms/episode (wall) -> "
            f"{single_wall[-1] / batch_wall[-1]:.2f}x"
        )
    speed = [s / b for s, b in zip(single_wall, batch_wall, strict=True)]
    speed_py = [s / b for s, b in zip(py_wall, batch_wall, strict=True)]
    workload = {}
    for size in sizes:
        ps = plants(size)
        with _timed() as tw:
            run_batch(sc, spec, seeds[:size], scenarios=scs[:size], plants=ps, robot=robot, reference=ref)
        workload[str(size)] = {"ms_per_episode": tw.wall / size * 1e3, "ms_per_episode_cpu": tw.cpu / size * 1e3}
        log(f"  campaign-like batch of {size}: {tw.wall / size * 1e3:.1f} ms/episode (wall)")
    n = env["n"]
    return {
        "value": _median(speed),
        "speedup_over_python_engine": _median(speed_py),
        "batch_size": B,
        "threads": default_threads(),
        "episode_s": sc.duration,
        "periods": n,
        "timer": "wall clock (the batch runs on several threads; CPU time would add them up)",
        "one_at_a_time_ms_per_episode": _median(single_wall) * 1e3,
        "python_engine_ms_per_episode": _median(py_wall) * 1e3,
        "batch_ms_per_episode": _median(batch_wall) * 1e3,
        "one_at_a_time_us_per_period": _median(single_wall) / n * 1e6,
        "batch_us_per_episode_period": _median(batch_wall) / n * 1e6,
        "one_at_a_time_ms_per_episode_cpu": _median(single_cpu) * 1e3,
        "batch_ms_per_episode_cpu": _median(batch_cpu) * 1e3,
        "speedup_per_round": [round(x, 3) for x in speed],
        "identical_to_one_at_a_time": bool(identical),
        "workload": "bias fault with drawn channel/onset/magnitude + eq 49 disturbance + drawn noise seed, "
        "ftc_hinf, shared MjModel, one-at-a-time episodes use the same model and reference",
        "campaign_like_ms_per_episode": workload,
    }


# =============================================================================================
# the whole bench
# =============================================================================================
def run_bench(quick: bool = False, log: Callable[[str], None] = lambda s: None) -> dict[str, Any]:
    t0 = time.perf_counter()
    info = machine_info()
    info["load_avg_before"] = _loadavg()
    log(f"deltaftc bench ({'quick' if quick else 'full'}), load average {info['load_avg_before']}")
    env = _setup(1.0 if quick else 4.0)
    log("closed loop vs bare MuJoCo step ...")
    cl = bench_closed_loop(env, 3 if quick else 5, log)
    cl.pop("_result")  # the episode itself is not part of the JSON
    log("rerun recording ...")
    rec = _optional("recording", lambda: bench_recording(env), log)
    log("render + encode ...")
    ren = _optional("render", lambda: bench_render(quick), log)
    log("campaign 1 vs 2 workers ...")
    camp = _optional("campaign", lambda: bench_campaign(quick), log)
    log("batch mode ...")
    bat = bench_batch(quick, log, duration=0.25 if quick else 0.5)
    info["load_avg_after"] = _loadavg()
    info["bench_wall_s"] = round(time.perf_counter() - t0, 1)
    return assemble(quick, cl, rec, ren, camp, bat, info)


def assemble(
    quick: bool,
    cl: dict[str, Any],
    rec: dict[str, Any],
    ren: dict[str, Any],
    camp: dict[str, Any],
    bat: dict[str, Any],
    info: dict[str, Any],
) -> dict[str, Any]:
    """The bench's JSON document from its parts: the five headline ratios, their verdicts, the
    stage shares and the campaign-like time per episode at top level, everything in `details`."""
    out: dict[str, Any] = {
        "closed_loop_over_bare_step": cl["ratio"],
        "recording_overhead": rec.get("value"),
        "render_fps": ren.get("value"),
        "campaign_speedup_2_workers": camp.get("value"),
        "batch_speedup": bat["value"],
    }
    out["targets"] = {k: _verdict(k, out[k]) for k in TARGETS}
    out["stage_share"] = cl["stage_share"]
    out["campaign_ms_per_episode"] = {k: v["ms_per_episode"] for k, v in bat["campaign_like_ms_per_episode"].items()}
    out["details"] = {
        "quick": quick,
        "timer": "process_time (CPU of this process) for per-period costs; wall time beside it",
        "closed_loop": cl,
        "recording": rec,
        "render": ren,
        "campaign": camp,
        "batch": bat,
        "machine": info,
    }
    return out


def _verdict(key: str, value: float | None) -> dict[str, Any]:
    op, target, what = TARGETS[key]
    if value is None:
        ok: bool | str = "n/a"
    else:
        ok = bool(value <= target) if op == "<=" else bool(value >= target)
    return {"what": what, "target": f"{op} {target:g}", "pass": ok}


def format_table(res: dict[str, Any]) -> str:
    d = res["details"]
    cl = d["closed_loop"]
    rows = [("metric", "value", "target", "pass")]
    for k in TARGETS:
        v = res[k]
        t = res["targets"][k]
        vs = "n/a" if v is None else (f"{v:.1f}" if k == "render_fps" else f"{v:.2f}x")
        ps = t["pass"] if isinstance(t["pass"], str) else ("PASS" if t["pass"] else "FAIL")
        rows.append((k, vs, t["target"], ps))
    w = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(c.ljust(w[i]) for i, c in enumerate(r)) for r in rows]
    lines.insert(1, "  ".join("-" * x for x in w))
    lines.append("")
    lines.append(
        f"closed loop ({cl['engine']}) {cl['closed_loop_us_per_period']:.1f} us vs bare {cl['bare_step_us_per_period']:.1f} us "
        f"per period of a {cl['episode']['periods']}-period episode (CPU; wall {cl['closed_loop_us_per_period_wall']:.1f} vs "
        f"{cl['bare_step_us_per_period_wall']:.1f} us)"
    )
    lines.append(
        f"  bare step from compiled code {cl['bare_step_compiled_us_per_period']:.1f} us -> closed loop / it "
        f"{cl['ratio_over_compiled_bare_step']:.2f}x (MuJoCo {100 * cl['mujoco_share_of_compiled_loop']:.0f} % of the "
        f"compiled loop); Python engine {cl['python_engine_us_per_period']:.0f} us = {cl['python_engine_ratio']:.2f}x bare, "
        f"{cl['compiled_over_python_engine']:.1f}x slower than compiled"
    )
    lines.append("Python engine stage shares (profiling run, wall, us per period):")
    for s, us in cl["stage_us_per_period"].items():
        lines.append(f"  {s:<46} {us:8.1f}  {100 * cl['stage_share'][s]:5.1f} %")
    b = d["batch"]
    lines.append(
        f"batch of {b['batch_size']} on {b['threads']} threads: {b['batch_ms_per_episode']:.1f} ms/episode vs one-at-a-time "
        f"{b['one_at_a_time_ms_per_episode']:.1f} ms (Python engine {b['python_engine_ms_per_episode']:.0f} ms -> "
        f"{b['speedup_over_python_engine']:.1f}x), {b['episode_s']} s episodes, wall; identical results: "
        f"{b['identical_to_one_at_a_time']}"
    )
    lines.append(
        "campaign-like batch, ms per episode (wall): "
        + ", ".join(f"B={k}: {v['ms_per_episode']:.1f}" for k, v in b["campaign_like_ms_per_episode"].items())
    )
    rec = d["recording"]
    for key in ("paper_run", "single_controller"):
        if key in rec:
            x = rec[key]
            lines.append(
                f"recording, {key} ({', '.join(x['controllers'])}): {x['recording_cpu_s']:.2f} s CPU per "
                f"{x['episodes_cpu_s']:.2f} s of episodes -> {x['value']:.2f}x (wall {x['wall_value']:.2f}x); with a first import rerun "
                f"({rec['import_rerun_cpu_s']:.2f} s): {x['first_write_value']:.2f}x"
            )
    for key in ("recording", "render", "campaign"):
        if d[key].get("value") is None:
            lines.append(f"{key}: n/a ({d[key].get('reason')})")
    m = d["machine"]
    lines.append(
        f"machine: {m['cpu']}, {m['cpu_count']} CPUs, load {m['load_avg_before']} -> {m['load_avg_after']}, "
        f"python {m['python']}, numpy {m['numpy']}, mujoco {m['mujoco']}"
    )
    return "\n".join(lines)


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, float) and not math.isfinite(o):
        return str(o)
    return str(o)
