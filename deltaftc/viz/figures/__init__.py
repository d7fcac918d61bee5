"""The figures of a run (the paper's Figures 3-11, plus three of the testbed's own).

    write_all(results, doc, sc, out, robot) -> [DIR/figures/fig03_actuator_motion.png, ...]
    write_all(..., fmt="svg")                  # or "pdf": the same figures as vector files

One file per figure, every controller in its palette colour (deltaftc.viz.style) in every
figure, the fault onset T_f and the detection instant marked by vertical lines, axes in mm,
mm/s and N.  The figures are drawn with matplotlib's object API on the Agg canvas (no pyplot,
no global state), all at the fixed size FIGSIZE_PX, on a fixed layout (`common.arrange`: no
layout engine, which measured every label twice and cost half of each figure).  Episodes that diverged are drawn as far
as they got, their end marked with a cross and "(diverged)" in the legend; the axis limits
follow the episodes that did not diverge so a blown-up trace does not flatten the others.

Families: `tracking` (Figs. 3-6), `paths` (Fig. 7), `forces` (Figs. 8, 9), `estimation`
(Figs. 10, 11 and the fault estimate and transient), `sensors` (the sensor-fault figure);
`common` holds the context and helpers they share.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from deltaftc.analysis.sensor_story import has_sensor_story
from deltaftc.model.robot import DeltaRobot
from deltaftc.viz.figures.common import DPI, FIGSIZE_PX, FigureContext, make_context, save
from deltaftc.viz.figures.estimation import (
    fig10_velocity_estimates,
    fig11_residuals,
    fig12_fault_estimate,
    fig13_fault_transient,
)
from deltaftc.viz.figures.forces import fig08_forces, fig09_criteria
from deltaftc.viz.figures.paths import fig07_paths
from deltaftc.viz.figures.sensors import fig14_sensor_faults
from deltaftc.viz.figures.tracking import (
    fig03_actuator_motion,
    fig04_joint_errors,
    fig05_workspace_trajectories,
    fig06_task_errors,
)


def _any_sensor_story(results: dict[str, Any]) -> bool:
    """Sensor faults, sensor decisions or a redundant camera's samples: otherwise fig14 has nothing to show."""
    return any(has_sensor_story(r) for r in results.values())


@dataclass(frozen=True)
class Figure:
    """One figure of a run.

    Parameters
    ----------
    stem
        Its file stem (OUT/figures/<stem>.<fmt>).
    caption
        Its caption in the report.
    draw
        Draws it: `FigureContext` -> matplotlib Figure.
    cost
        Its relative CPU cost (measured: a figure of one axes grid of time series = 1), so that
        `deltaftc.viz.views` takes the largest first and its processes end together.
    only_when
        Drawn only where this holds of the episodes (unless asked for with ``only``); None: always.
    """

    stem: str
    caption: str
    draw: Callable[[FigureContext], Any]
    cost: float = 1.0
    only_when: Callable[[dict[str, Any]], bool] | None = None


# in the order of the paper's figures
FIGURE_TABLE: tuple[Figure, ...] = (
    Figure(
        "fig03_actuator_motion",
        "Actuator motion: slider positions q_i against the desired q_d,i (Fig. 3).",
        fig03_actuator_motion,
    ),
    Figure("fig04_joint_errors", "Joint tracking errors q_i - q_d,i (Fig. 4).", fig04_joint_errors),
    Figure(
        "fig05_workspace_trajectories",
        "End-effector position x, y, z against the desired trajectory (Fig. 5).",
        fig05_workspace_trajectories,
    ),
    Figure("fig06_task_errors", "Task-space tracking error components p - p_d (Fig. 6).", fig06_task_errors),
    Figure(
        "fig07_paths",
        "End-effector paths in the working plane with the accuracy points (Fig. 7).",
        fig07_paths,
        cost=1.8,
    ),
    Figure(
        "fig08_forces",
        "Actuator forces: command sent to the motors and total force on the sliders (Fig. 8).",
        fig08_forces,
        cost=2.4,
    ),
    Figure(
        "fig09_criteria",
        "Error criteria ITAE, ITASE and IASE of eq 62 per controller, log scale (Fig. 9).",
        fig09_criteria,
        cost=1.6,
    ),
    Figure(
        "fig10_velocity_estimates",
        "Observer velocity estimates against the true velocities (Fig. 10).",
        fig10_velocity_estimates,
        cost=2.4,
    ),
    Figure("fig11_residuals", "Fault-detection residuals against the threshold (Fig. 11).", fig11_residuals, cost=1.4),
    Figure(
        "fig12_fault_estimate",
        "True actuator fault + disturbance against the observer's force-domain estimate.",
        fig12_fault_estimate,
        cost=1.4,
    ),
    Figure(
        "fig13_fault_transient",
        "Zoom on the fault transient: joint errors and fault estimate.",
        fig13_fault_transient,
        cost=1.8,
    ),
    Figure(
        "fig14_sensor_faults",
        "Sensor-fault story: measured and reconstructed positions, kinematic residual, decisions.",
        fig14_sensor_faults,
        only_when=_any_sensor_story,
    ),
)
BY_STEM: dict[str, Figure] = {f.stem: f for f in FIGURE_TABLE}
# (file stem, caption) of FIGURE_TABLE, in its order; the report uses the captions
FIGURES: list[tuple[str, str]] = [(f.stem, f.caption) for f in FIGURE_TABLE]


FORMATS = ("png", "svg", "pdf")


def figure_stems(results: dict[str, Any], only: Sequence[str] | None = None) -> list[str]:
    """The figures `write_all` draws, in FIGURE_TABLE order: ``only`` (file stems of FIGURE_TABLE;
    ValueError for an unknown one), or every figure but those with nothing to show (`Figure.only_when`)."""
    stems = [f.stem for f in FIGURE_TABLE]
    unknown = sorted(set(only or ()) - set(stems))
    if unknown:
        raise ValueError(f"unknown figure(s) {unknown}; known: {stems}")
    if only is not None:
        return [s for s in stems if s in only]
    return [f.stem for f in FIGURE_TABLE if f.only_when is None or f.only_when(results)]


def figure_path(out: Path, stem: str, fmt: str = "png") -> Path:
    """Where `write_all` writes a figure: OUT/figures/<stem>.<fmt>."""
    return Path(out) / "figures" / f"{stem}.{fmt}"


def draw_figure(ctx: FigureContext, stem: str, path: Path, fmt: str = "png") -> Path:
    """Draw one figure (a file stem of FIGURE_TABLE) and write it to `path`."""
    return save(BY_STEM[stem].draw(ctx), path, fmt)


def write_all(
    results: dict[str, Any],
    doc: dict[str, Any],
    sc: Any,
    out: Path,
    robot: DeltaRobot | None = None,
    only: Sequence[str] | None = None,
    fmt: str = "png",
) -> list[Path]:
    """Write every figure to OUT/figures/<stem>.<fmt> (fmt: png, svg or pdf); returns their paths
    (deltaftc.viz.report writes the report around them).  ``only``: draw just these figures (file
    stems of FIGURE_TABLE); without it, the sensor-fault figure only where an episode has a sensor story."""
    if fmt not in FORMATS:
        raise ValueError(f"figure format must be one of {FORMATS}, got {fmt!r}")
    stems = figure_stems(results, only)
    (Path(out) / "figures").mkdir(parents=True, exist_ok=True)
    ctx = make_context(results, doc, sc, robot or DeltaRobot.default())
    return [draw_figure(ctx, stem, figure_path(out, stem, fmt), fmt) for stem in stems]


__all__ = [
    "BY_STEM",
    "DPI",
    "FIGSIZE_PX",
    "FIGURES",
    "FIGURE_TABLE",
    "FORMATS",
    "Figure",
    "FigureContext",
    "fig03_actuator_motion",
    "fig04_joint_errors",
    "fig05_workspace_trajectories",
    "fig06_task_errors",
    "fig07_paths",
    "fig08_forces",
    "fig09_criteria",
    "fig10_velocity_estimates",
    "fig11_residuals",
    "fig12_fault_estimate",
    "fig13_fault_transient",
    "fig14_sensor_faults",
    "draw_figure",
    "figure_path",
    "figure_stems",
    "make_context",
    "write_all",
]
