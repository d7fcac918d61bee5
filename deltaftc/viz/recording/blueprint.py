"""The layout of a recording in the rerun viewer (its blueprint): an overview tab, a tab per
controller, the videos and the scenario summary."""

from __future__ import annotations

from typing import Any

import numpy as np

from deltaftc.viz.recording.columns import TIMELINE


def build_blueprint(
    names: list[str],
    offsets: dict[str, np.ndarray],
    ftc_names: list[str],
    video_names: list[str],
    plane: tuple[np.ndarray, float] | None = None,
    sensor_names: list[str] | tuple[str, ...] = (),
) -> Any:
    """The layout a reviewer gets: an overview tab (3D, fault-state lanes, events, the task error of
    every controller, the first FTC controller's fault estimate, residuals and forces), a tab per
    controller with all its plots, the videos (when attached) and the scenario summary."""
    import rerun as rr
    import rerun.blueprint as rrb
    import rerun.blueprint.components as rrbc

    focus = (ftc_names or names)[0] if names else ""
    trail_range = rrb.VisibleTimeRanges(
        timeline=TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative(0.0)
    )
    xs = [float(offsets[n][0]) for n in names] or [0.0]
    width = max(xs) - min(xs) + 0.8
    eye = rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=(0.0, -(0.55 * width + 0.55), 0.08),  # every robot in view, 1 to 6 controllers
        look_target=(0.0, 0.0, -0.33),
        eye_up=(0.0, 0.0, 1.0),
    )
    view3d = rrb.Spatial3DView(
        name="Robots: " + ", ".join(names) + " (coloured trail: platform so far, black: desired path)",
        origin="/",
        contents=[f"/{n}/world/**" for n in names],
        overrides={f"/{n}/world/trail": trail_range for n in names},
        eye_controls=eye,
        line_grid=rrb.LineGrid3D(visible=False),
    )
    if plane is None:
        plane = (np.array([0.0, 0.0, -0.42]), 0.3)
    center, extent = plane
    first = names[0] if names else ""
    top = rrb.Spatial3DView(
        name="Top view of the working plane: desired path (black), trails, obstacles (red) + margins (orange)",
        origin="/",
        contents=[f"/{first}/top/**"] + [f"/{n}/top/{e}" for n in names[1:] for e in ("trail", "platform")],
        overrides={f"/{n}/top/trail": trail_range for n in names},
        eye_controls=rrb.EyeControls3D(
            kind=rrb.Eye3DKind.Orbital,
            position=(float(center[0]), float(center[1]), float(center[2]) + 1.25 * extent),
            look_target=(float(center[0]), float(center[1]), float(center[2])),
            eye_up=(0.0, 1.0, 0.0),
        ),
        line_grid=rrb.LineGrid3D(
            visible=True, spacing=0.05, plane=rr.components.Plane3D.XY.with_distance(-float(center[2]))
        ),
    )
    lanes = rrb.StateTimelineView(
        name="Fault state per controller" + (" (actuator, sensors)" if sensor_names else ""),
        origin="/",
        contents=[f"/{n}/status" for n in names] + [f"/{n}/sensor_status" for n in sensor_names],
    )
    log = rrb.TextLogView(
        name="Events (DEBUG: later alarms)",
        origin="/",
        contents=["/events"] + [f"/{n}/events" for n in names],
        columns=rrb.TextLogColumns(
            timeline_columns=[rrbc.TimelineColumn(TIMELINE)],
            text_log_columns=[rrbc.TextLogColumn("LogLevel"), rrbc.TextLogColumn("Body")],
        ),
        rows=rrb.TextLogRows(filter_by_log_level=["INFO", "WARN", "ERROR"]),
    )

    def markers(plot: str, who: list[str]) -> list[str]:
        return [f"/{n}/markers/{plot}/**" for n in who]

    def plot(name: str, contents: list[str], corner: str = "LeftTop", legend: bool = True) -> Any:
        return rrb.TimeSeriesView(
            name=name, origin="/", contents=contents, plot_legend=rrb.PlotLegend(corner=corner, visible=legend)
        )

    plots = [
        plot(
            "Task-space error |p_d - p| [mm], all controllers",
            [f"/{n}/task/error_norm" for n in names] + markers("task", [focus] if focus else []),
        )
    ]
    if focus:
        plots += [
            plot(
                f"{focus}: fault+dist true (light) vs estimate M z_hat [N]",
                [f"/{focus}/fault/**"] + markers("fault", [focus]),
            ),
            plot(f"{focus}: residual vs +-threshold [N]", [f"/{focus}/residual/**"] + markers("residual", [focus])),
            plot(
                f"{focus}: force commanded (light) vs applied (dark) [N]",
                [f"/{focus}/force/tau_cmd", f"/{focus}/force/tau_applied"] + markers("force", [focus]),
                corner="LeftBottom",
            ),
        ]
    sfocus = focus if focus in sensor_names else (list(sensor_names) or [""])[0]
    if sfocus:
        plots += [
            plot(
                f"{sfocus}: encoder error vs true q, raw (light) vs used after reconstruction (dark) [mm]",
                [f"/{sfocus}/sensor/enc_error/**"] + markers("sensor", [sfocus]),
            ),
            plot(
                f"{sfocus}: kinematic residual q_meas - IK(p_cam) vs +-threshold [mm]",
                [f"/{sfocus}/sensor/kin/**"] + markers("kin", [sfocus]),
            ),
        ]
    overview = rrb.Horizontal(
        rrb.Vertical(view3d, top, row_shares=[0.5, 0.5]),
        rrb.Vertical(
            rrb.Grid(*plots, grid_columns=2),
            rrb.Horizontal(lanes, log, column_shares=[0.42, 0.58]),
            row_shares=[0.7, 0.3],
        ),
        column_shares=[0.4, 0.6],
        name="Overview",
    )
    tabs = [overview]
    for n in names:
        tabs.append(
            rrb.Grid(
                plot(f"{n}: q (dark) vs q_d (light) [m]", [f"/{n}/joint/q", f"/{n}/joint/q_d"]),
                plot(f"{n}: joint error q_d - q [mm]", [f"/{n}/joint/error"] + markers("task", [n])),
                plot(f"{n}: task error p_d - p [mm]", [f"/{n}/task/error"] + markers("task", [n])),
                plot(
                    f"{n}: force commanded (light), saturated, applied (dark), +-saturation [N]",
                    [f"/{n}/force/**"] + markers("force", [n]),
                ),
                plot(f"{n}: fault + dist, true (light) vs estimate [N]", [f"/{n}/fault/**"] + markers("fault", [n])),
                plot(f"{n}: residual vs threshold [N]", [f"/{n}/residual/**"] + markers("residual", [n])),
                plot(f"{n}: slider velocity, true (light) vs observer [m/s]", [f"/{n}/velocity/**"]),
                *sensor_tab_views(n, n in sensor_names, plot, markers),
                rrb.StateTimelineView(
                    name=f"{n}: fault state",
                    origin="/",
                    contents=[f"/{n}/status"] + ([f"/{n}/sensor_status"] if n in sensor_names else []),
                ),
                grid_columns=2,
                name=n,
            )
        )
    if video_names:
        tabs.append(
            rrb.Grid(*[rrb.Spatial2DView(name=f"{n} video", origin=f"/{n}/video") for n in video_names], name="Videos")
        )
    tabs.append(rrb.TextDocumentView(name="Summary", origin="/scenario"))
    return rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=0),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        auto_views=False,
    )


def sensor_tab_views(n: str, on: bool, plot: Any, markers: Any) -> list[Any]:
    if not on:
        return []
    return [
        plot(
            f"{n}: encoder reading (light) vs q_used by the loop (dark) [m]",
            [f"/{n}/sensor/q_meas", f"/{n}/sensor/q_used"],
        ),
        plot(
            f"{n}: encoder error, raw (light) vs used (dark) [mm]",
            [f"/{n}/sensor/enc_error/**"] + markers("sensor", [n]),
        ),
        plot(f"{n}: kinematic residual vs threshold [mm]", [f"/{n}/sensor/kin/**"] + markers("kin", [n])),
    ]
