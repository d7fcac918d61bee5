"""Throughput: campaign episodes per second with 1 and 2 local workers, and batch mode
(`deltaftc.engine.batch`) against one-at-a-time episodes."""

from __future__ import annotations

import dataclasses
import importlib
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from deltaftc.analysis.metrics import episode_metrics
from deltaftc.bench.closed_loop import setup
from deltaftc.bench.timing import median, timed
from deltaftc.engine.batch import default_threads, run_batch
from deltaftc.engine.episode import run_episode
from deltaftc.resources import SCENARIO_DIR
from deltaftc.scenario.scenario import load_scenario
from deltaftc.sim.faults import ActuatorFault, FaultSet
from deltaftc.sim.plant import Plant


def bench_campaign(quick: bool) -> dict[str, Any]:
    """Campaign throughput with 2 local workers over 1 (the paper campaign; shortened when quick)."""
    campaign = importlib.import_module("deltaftc.campaign")

    spec = campaign.load_campaign(SCENARIO_DIR / "campaign_paper.toml")
    if quick:
        n_ep, spec = 4, spec.with_duration(0.5).with_controllers(["ftc_hinf", "hinf"])
    else:  # the campaign's own 4 s episodes, enough of them that worker start-up (~1 s) does not dominate
        n_ep = 32
    out = campaign.measure_speedup(spec, n_episodes=n_ep, workers=(1, 2), repeats=1 if quick else 2)
    out = dict(out)
    out["value"] = out.get("speedup")
    out["dt_control_s"] = load_scenario(spec.scenario_path).dt_control
    return out


# =============================================================================================
# 3. batch mode
# =============================================================================================
def campaign_like_scenarios(sc: Any, count: int, seed: int = 7) -> tuple[list[Any], list[int]]:
    """Per-episode scenarios of one structure: a bias fault with drawn channel, onset and
    magnitude on top of the scenario's disturbance, and a drawn noise seed."""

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

    env = setup(duration)
    sc, spec, robot, ref, model = env["sc"], env["spec"], env["robot"], env["ref"], env["model"]
    B = batch or 64
    n_single = min(B, 4 if quick else 8)
    rounds = 1 if quick else 2
    scs, seeds = campaign_like_scenarios(sc, max(B, *sizes))

    def plants(k: int) -> list[Any]:
        return [Plant(sc.plant, substeps=1, model=model) for _ in range(k)]

    single_cpu, single_wall, py_wall, batch_cpu, batch_wall = [], [], [], [], []
    identical = True
    for i in range(rounds):
        ps = plants(n_single)
        with timed() as ts:
            singles = [
                run_episode(scs[b], spec, seed=seeds[b], robot=robot, reference=ref, plant=ps[b])
                for b in range(n_single)
            ]
        ps = plants(n_single)
        with timed() as tpy:
            for b in range(n_single):
                run_episode(scs[b], spec, seed=seeds[b], robot=robot, reference=ref, plant=ps[b], engine="python")
        ps = plants(B)
        with timed() as tb:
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
        with timed() as tw:
            run_batch(sc, spec, seeds[:size], scenarios=scs[:size], plants=ps, robot=robot, reference=ref)
        workload[str(size)] = {"ms_per_episode": tw.wall / size * 1e3, "ms_per_episode_cpu": tw.cpu / size * 1e3}
        log(f"  campaign-like batch of {size}: {tw.wall / size * 1e3:.1f} ms/episode (wall)")
    n = env["n"]
    return {
        "value": median(speed),
        "speedup_over_python_engine": median(speed_py),
        "batch_size": B,
        "threads": default_threads(),
        "episode_s": sc.duration,
        "periods": n,
        "timer": "wall clock (the batch runs on several threads; CPU time would add them up)",
        "one_at_a_time_ms_per_episode": median(single_wall) * 1e3,
        "python_engine_ms_per_episode": median(py_wall) * 1e3,
        "batch_ms_per_episode": median(batch_wall) * 1e3,
        "one_at_a_time_us_per_period": median(single_wall) / n * 1e6,
        "batch_us_per_episode_period": median(batch_wall) / n * 1e6,
        "one_at_a_time_ms_per_episode_cpu": median(single_cpu) * 1e3,
        "batch_ms_per_episode_cpu": median(batch_cpu) * 1e3,
        "speedup_per_round": [round(x, 3) for x in speed],
        "identical_to_one_at_a_time": bool(identical),
        "workload": "bias fault with drawn channel/onset/magnitude + eq 49 disturbance + drawn noise seed, "
        "ftc_hinf, shared MjModel, one-at-a-time episodes use the same model and reference",
        "campaign_like_ms_per_episode": workload,
    }
