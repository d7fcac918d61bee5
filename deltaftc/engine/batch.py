"""Batch mode: many fault episodes run together, compiled, on a pool of threads.

    run_batch(scenario, spec, seeds)  ->  [EpisodeResult, ...]     (one per seed, same order)

Every episode is `deltaftc.engine.episode.run_episode(..., engine="compiled")`: its whole loop -- the
analytical side and the MuJoCo steps -- runs in the numba kernel of `deltaftc.engine.kernel`, which
releases the GIL, so `threads` episodes advance at once on as many cores.  The results are
those of one-at-a-time `run_episode` calls with the same arguments, bit for bit, in either
engine (tests/test_batch.py holds batch mode equal to the Python engine).

Supported: what the compiled engine supports (`deltaftc.engine.kernel.unsupported_reason`: an
observer and a controller with compiled laws, e.g. ``stw_tosm`` and ``hinf``, ``ftc_hinf``, ``smc``,
``fl``, with any camera and sensor faults); anything else raises `BatchUnsupportedError` naming the
reason.  Episodes may differ in anything else: seed, actuator and sensor faults, camera,
disturbance, noise, saturation, plant (``plants=``, e.g. perturbed MuJoCo models), duration,
trajectory.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from deltaftc.engine.episode import run_episode
from deltaftc.engine.kernel import kernel, unsupported_reason
from deltaftc.errors import DeltaFTCError
from deltaftc.model.robot import DeltaRobot
from deltaftc.record import EpisodeResult
from deltaftc.scenario.scenario import ControllerSpec, Scenario
from deltaftc.scenario.trajectory import Reference, scenario_reference
from deltaftc.sim.mjcf import build_model
from deltaftc.sim.plant import Plant


class BatchUnsupportedError(DeltaFTCError, ValueError):
    """Batch mode cannot run this scenario or controller (the message says why)."""


def check_supported(sc: Scenario, spec: ControllerSpec) -> None:
    """Raise BatchUnsupportedError when batch mode cannot run this scenario/controller."""
    why = unsupported_reason(sc, spec)
    if why:
        raise BatchUnsupportedError(why.replace("the compiled engine", "batch mode (the compiled engine)"))


def default_threads() -> int:
    """One thread per available core."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def run_batch(
    scenario: Scenario,
    spec: ControllerSpec,
    seeds: Sequence[int | None],
    *,
    scenarios: Sequence[Scenario] | None = None,
    plants: Sequence[Plant] | None = None,
    robot: DeltaRobot | None = None,
    reference: Reference | None = None,
    progress: Callable[[int], None] | None = None,
    threads: int | None = None,
) -> list[EpisodeResult]:
    """Run `spec` through B = len(seeds) episodes, `threads` at a time (default: one per core);
    returns what `run_episode(scenarios[b], spec, seeds[b], robot, reference, plant=plants[b])`
    returns for each b, bit for bit (but `wall_time`: the batch's wall time divided by B).

    scenarios: per-episode scenarios (default: `scenario` for all).
    plants: per-episode plants (default: a fresh `Plant(sc.plant)` each; pass perturbed models here).
    reference: the reference of every episode (default: each scenario's own trajectory).
    progress: called with the number of episode-steps done since the previous call.
    """
    wall0 = time.perf_counter()
    B = len(seeds)
    if B == 0:
        return []
    scs = list(scenarios) if scenarios is not None else [scenario] * B
    if len(scs) != B:
        raise ValueError(f"scenarios has {len(scs)} entries for {B} seeds")
    if plants is not None and len(plants) != B:
        raise ValueError(f"plants has {len(plants)} entries for {B} seeds")
    for s in {id(s): s for s in scs}.values():
        check_supported(s, spec)
    robot = robot or DeltaRobot.default()
    refs: dict[Any, Reference] = {}

    def ref_of(s: Scenario) -> Reference:
        if reference is not None:
            return reference
        key = (s.duration, s.dt_control, s.traj_times.tobytes(), s.traj_points.tobytes())
        if key not in refs:
            refs[key] = scenario_reference(s, robot)
        return refs[key]

    # one MjModel per plant variant and parameters (build_model's cache), shared read-only by the MjData
    pl = list(plants) if plants is not None else [
        Plant(s.plant, substeps=1, model=build_model(s.plant, s.plant_params)) for s in scs
    ]  # fmt: skip
    jobs = [(s, ref_of(s)) for s in scs]  # references and plants made here, not in the threads
    for obs in {s.observer_type for s in scs}:
        kernel(spec.type, obs)  # compile (or load) once, before the threads start
    lock = threading.Lock()

    def tick(k: int) -> None:
        with lock:
            progress(k)

    def one(b: int) -> EpisodeResult:
        s, ref = jobs[b]
        return run_episode(
            s, spec, seed=seeds[b], robot=robot, reference=ref, plant=pl[b], engine="compiled",
            progress=tick if progress is not None else None,
        )  # fmt: skip

    n_threads = max(1, min(B, threads or default_threads()))
    if n_threads == 1:
        results = [one(b) for b in range(B)]
    else:
        with ThreadPoolExecutor(n_threads, thread_name_prefix="deltaftc-batch") as pool:
            results = list(pool.map(one, range(B)))
    wall = (time.perf_counter() - wall0) / B
    for r in results:
        r.wall_time = wall
    return results
