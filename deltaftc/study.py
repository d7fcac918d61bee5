"""A study: every controller of a scenario, each in its own episode on the MuJoCo plant, on one
shared reference trajectory -- what `deltaftc run` and `deltaftc render` simulate.

    sc, robot, ref = prepare("paper", controllers=["ftc_hinf", "hinf"], seed=3)
    results = run_all(sc, robot, ref)          # {controller name: EpisodeResult}, scenario order

Every input error (scenario, controllers, seed, engine) is a ConfigError raised by `prepare`,
before anything runs.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from tqdm import tqdm

from deltaftc.engine import kernel
from deltaftc.engine.episode import ENGINES, run_episode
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
) -> dict[str, EpisodeResult]:
    """Run every controller of the scenario (`deltaftc.engine.episode.run_episode`) on the same
    robot and reference (built once: default the shipped robot and the scenario's reference);
    {name: EpisodeResult} in the scenario's order.  ``seed``: noise seed (default the scenario's);
    ``engine``: as `run_episode`.  A progress bar on stderr unless `quiet`; the compiled loop is
    compiled first (with a note) where a controller will use it."""
    robot = robot or DeltaRobot.default()
    ref = ref if ref is not None else scenario_reference(sc, robot)
    n = len(ref.t)
    results: dict[str, EpisodeResult] = {}
    if engine != "python":  # compile (or load) first, with a note, the loops the controllers will run
        for spec in sc.controllers:
            if kernel.unsupported_reason(sc, spec) is None:
                kernel.kernel(spec.type, sc.observer_type)
    tty = sys.stderr.isatty()
    with tqdm(
        total=n * len(sc.controllers), unit="step", disable=quiet, file=sys.stderr, mininterval=0.1 if tty else 5.0
    ) as bar:
        for spec in sc.controllers:
            bar.set_description(spec.name)
            r = run_episode(sc, spec, seed=seed, robot=robot, reference=ref, progress=bar.update, engine=engine)
            results[spec.name] = r
            bar.update(n - (r.n // 100) * 100)
    return results
