"""Runs and outputs for a Python session: every controller of a scenario in one call, and the
figures of its results.  The names a notebook needs are re-exported by `deltaftc` itself."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from deltaftc.cli.run import metrics_doc
from deltaftc.engine.episode import run_episode
from deltaftc.model.robot import DeltaRobot
from deltaftc.record import EpisodeResult
from deltaftc.scenario.scenario import Scenario
from deltaftc.scenario.trajectory import scenario_reference
from deltaftc.viz.figures import write_all


def run_all(
    scenario: Scenario,
    robot: DeltaRobot | None = None,
    *,
    seed: int | None = None,
    engine: str = "auto",
    progress: Callable[[str], None] | None = None,
) -> dict[str, EpisodeResult]:
    """Run each of the scenario's controllers through one episode; results by controller name.

    The robot (default: the shipped one) and the reference are built once and shared, as
    `deltaftc run` does, so the numbers are the command's.  ``seed``: noise seed (default: the
    scenario's); ``engine``: as `run_episode`; ``progress``: called with each controller's name
    before its episode.
    """
    robot = robot or DeltaRobot.default()
    ref = scenario_reference(scenario, robot)
    results: dict[str, EpisodeResult] = {}
    for spec in scenario.controllers:
        if progress is not None:
            progress(spec.name)
        results[spec.name] = run_episode(scenario, spec, seed=seed, robot=robot, reference=ref, engine=engine)
    return results


def write_figures(
    results: dict[str, EpisodeResult],
    scenario: Scenario,
    out: str | Path,
    robot: DeltaRobot | None = None,
    only: Sequence[str] | None = None,
    report: bool = False,
) -> list[Path]:
    """Write the figures of the results to OUT/figures/*.png; returns their paths.

    ``only``: just these figures (file stems such as ``"fig04_joint_errors"``); ``report``: also
    OUT/report.md and report.html, as `deltaftc run` writes them.
    """
    doc = metrics_doc(scenario, results)
    return write_all(results, doc, scenario, Path(out), robot, report=report, only=only)
