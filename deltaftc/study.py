"""A study: every controller of a scenario, each in its own episode on the MuJoCo plant, on one
shared reference trajectory -- what `deltaftc run` and `deltaftc render` simulate.

    sc, robot, ref = prepare("paper", controllers=["ftc_hinf", "hinf"], seed=3)
    results = run_all(sc, robot, ref)          # {controller name: EpisodeResult}, scenario order

Every input error (scenario, controllers, seed, engine) is a ConfigError raised by `prepare`,
before anything runs.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from deltaftc.engine import forked, kernel
from deltaftc.engine.episode import ENGINES, load_compiled, run_episode
from deltaftc.engine.progress import Progress
from deltaftc.errors import ConfigError
from deltaftc.model.robot import DeltaRobot
from deltaftc.record import EpisodeResult
from deltaftc.scenario.scenario import Scenario, load_scenario
from deltaftc.scenario.trajectory import Reference, scenario_reference


def prepare(
    source: str | Path | None = None,
    controllers: Sequence[str] | None = None,
    seed: int | None = None,
    engine: str = "auto",
    robot: DeltaRobot | None = None,
) -> tuple[Scenario, DeltaRobot, Reference]:
    """Load the scenario (a built-in name, a TOML path, or None for the default), restricted to
    `controllers` and with the noise `seed` where given, check that `engine` can run every
    controller, and compute the reference; ConfigError on any bad input."""
    robot = robot or DeltaRobot.default()
    sc = load_scenario(source, robot)
    if controllers is not None:
        if not controllers:
            raise ConfigError("--controllers: expected a comma-separated list of names")
        sc = sc.with_controllers(list(controllers))
    if seed is not None:
        if seed < 0:
            raise ConfigError(f"--seed must be >= 0, got {seed}")
        sc = sc.with_seed(seed)
    if engine not in ENGINES:
        raise ConfigError(f"--engine: expected one of {list(ENGINES)}, got {engine!r}")
    if engine == "compiled":
        for spec in sc.controllers:
            why = kernel.unsupported_reason(sc, spec)
            if why:
                raise ConfigError(f"--engine compiled: {why} (use --engine auto or python)")
    return sc, robot, scenario_reference(sc, robot)


def run_all(
    sc: Scenario,
    robot: DeltaRobot | None = None,
    ref: Reference | None = None,
    quiet: bool = False,
    engine: str = "auto",
    seed: int | None = None,
    progress: Progress | None = None,
    workers: int = 1,
    meanwhile: Callable[[], object] | None = None,
) -> dict[str, EpisodeResult]:
    """Run every controller of the scenario (`deltaftc.engine.episode.run_episode`) on the same
    robot, reference and set-up (built once: default the shipped robot and the scenario's
    reference; the MjModel and the fault-free band are shared through their caches);
    {name: EpisodeResult} in the scenario's order.  ``seed``: noise seed (default the scenario's);
    ``engine``: as `run_episode`.  Progress on `progress` (default: a `Progress` on stderr,
    silent if `quiet`): first the compile phase -- the compiled loop of every controller that
    will use it compiled (once per machine, announced) or loaded, so that the episodes' bar
    starts at once and its ETA holds from its first update -- then the episodes.

    ``workers`` > 1: the controllers run in that many forked processes (`deltaftc.engine.forked`:
    each loads only its own compiled loops; the same numbers), while this process calls
    ``meanwhile()`` (what it would do next, e.g. import the plotting libraries); where processes
    cannot be forked, here as with 1, ``meanwhile`` first (its failure is ignored: what it
    prepares is done again where it is used)."""
    progress = progress or Progress(quiet=quiet)
    robot = robot or DeltaRobot.default()
    ref = ref if ref is not None else scenario_reference(sc, robot)
    if workers > 1 and len(sc.controllers) > 1 and forked.available():
        return forked.run_forked(sc, robot, ref, engine, seed, progress, workers, meanwhile)
    if meanwhile is not None:
        with contextlib.suppress(Exception):  # what it prepares is done again, and fails properly, where used
            meanwhile()
    n = len(ref.t)
    results: dict[str, EpisodeResult] = {}
    if engine != "python":
        load_loops(sc, robot, ref, progress)
    what = f"{len(sc.controllers)} x {n} periods"
    with progress.phase("episodes", what, total=n * len(sc.controllers), unit="period") as advance:
        t_cpu = time.thread_time()  # this thread's: the episodes run here
        for spec in sc.controllers:
            advance(0, desc=spec.name)
            r = run_episode(sc, spec, seed=seed, robot=robot, reference=ref, progress=advance, engine=engine)
            results[spec.name] = r
            advance(n - (r.n // 100) * 100)
        advance.state["what"] = what + f", {time.thread_time() - t_cpu:.2f} s CPU"
    return results


def load_loops(sc: Scenario, robot: DeltaRobot, ref: Reference, progress: Progress) -> None:
    """The compile phase of `progress`: the compiled loop of every controller of the scenario that
    runs compiled, compiled or loaded (`deltaftc.engine.episode.load_compiled`)."""
    specs = [s for s in sc.controllers if kernel.unsupported_reason(sc, s) is None]
    types = list(dict.fromkeys(s.type for s in specs))
    if not types:
        return
    with progress.phase("compile", f"{len(types)} episode loop(s) ready ({', '.join(types)})"):
        load_compiled(sc, specs, robot, ref)
