"""The tracking figures: slider positions, joint errors, end-effector position, task errors (the paper's Figures 3-6)."""

from __future__ import annotations

from matplotlib.figure import Figure

from deltaftc.viz.figures.common import (
    MM,
    FigureContext,
    series,
    stacked,
)


def fig03_actuator_motion(ctx: FigureContext) -> Figure:
    return stacked(
        ctx,
        "Actuator motion: slider positions q_i vs desired",
        lambda r: series(r, "q", MM),
        [f"q{i + 1} (mm)" for i in range(3)],
        desired=lambda r: series(r, "q_d", MM),
    )


def fig04_joint_errors(ctx: FigureContext) -> Figure:
    return stacked(
        ctx,
        "Joint tracking errors e_i = q_i - q_d,i",
        lambda r: series(r, "q", MM) - series(r, "q_d", MM),
        [f"e{i + 1} (mm)" for i in range(3)],
        zero_line=True,
    )


def fig05_workspace_trajectories(ctx: FigureContext) -> Figure:
    return stacked(
        ctx,
        "End-effector position vs desired trajectory (workspace)",
        lambda r: series(r, "p", MM),
        [f"{c} (mm)" for c in "xyz"],
        desired=lambda r: series(r, "p_d", MM),
    )


def fig06_task_errors(ctx: FigureContext) -> Figure:
    return stacked(
        ctx,
        "Task-space tracking errors p - p_d",
        lambda r: series(r, "p", MM) - series(r, "p_d", MM),
        [f"e_{c} (mm)" for c in "xyz"],
        zero_line=True,
    )
