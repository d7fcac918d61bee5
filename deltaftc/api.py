"""Writers for a Python session, results first: the figures (and report) of a set of results.
The names a notebook needs are re-exported by `deltaftc` itself (`deltaftc.EXPORTS`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from deltaftc.model.robot import DeltaRobot
from deltaftc.record import EpisodeResult
from deltaftc.scenario.scenario import Scenario
from deltaftc.viz.outputs import metrics_doc
from deltaftc.viz.outputs import write_figures as _write_figures_and_report


def write_figures(
    results: Mapping[str, EpisodeResult],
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
    from deltaftc.viz.figures import write_all  # matplotlib: imported only when figures are drawn

    doc = metrics_doc(scenario, results)
    robot = robot or DeltaRobot.default()
    if report:
        return _write_figures_and_report(Path(out), results, doc, scenario, robot, only=only)
    return write_all(dict(results), doc, scenario, Path(out), robot, only=only)
