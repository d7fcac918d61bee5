"""The working plane in a recording: desired path, accuracy points, obstacles with their
safety margins, the platform's trail, and the controller's label in 3D."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from deltaftc.analysis.timeline import Timeline
from deltaftc.record import EpisodeResult
from deltaftc.scenario.obstacles import grow
from deltaftc.viz.recording.columns import ColumnWriter
from deltaftc.viz.recording.events import STATE_COLORS


def obstacle_outlines(info: Mapping[str, Any]) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """(outline (k,2), margin outline (k,2) or None) for each obstacle in a planned scenario."""
    obstacles = list(info.get("obstacles") or [])
    margin = info.get("margin")
    out = []
    grown = None
    if obstacles and margin:
        try:
            grown = grow(obstacles, float(margin))
        except Exception:
            grown = None
    th = np.linspace(0.0, 2 * np.pi, 73)
    circle = np.stack([np.cos(th), np.sin(th)], axis=1)
    for i, ob in enumerate(obstacles):
        if isinstance(ob, Mapping):
            center, radius, verts = ob.get("center"), ob.get("radius"), ob.get("vertices")
        else:
            center, radius, verts = (
                getattr(ob, "center", None),
                getattr(ob, "radius", None),
                getattr(ob, "vertices", None),
            )
        if verts is not None:
            v = np.asarray(verts, float).reshape(-1, 2)
            outline = np.vstack([v, v[:1]])
        elif center is not None and radius is not None:
            outline = np.asarray(center, float)[None, :] + float(radius) * circle
        else:
            continue
        mline = None
        if grown is not None:
            try:
                b = np.asarray(grown[i].boundary(), float).reshape(-1, 2)
                mline = np.vstack([b, b[:1]])
            except Exception:
                mline = None
        if mline is None and margin:
            if verts is None:
                mline = np.asarray(center, float)[None, :] + (float(radius) + float(margin)) * circle
            else:  # Minkowski sum of the polygon with a disc: hull of discs at the vertices
                pts = (np.asarray(verts, float)[:, None, :] + float(margin) * circle[None, :, :]).reshape(-1, 2)
                mline = _hull(pts)
                mline = np.vstack([mline, mline[:1]])
        out.append((outline, mline))
    return out


def _hull(p: np.ndarray) -> np.ndarray:
    """Convex hull (monotone chain), counter-clockwise."""
    p = p[np.lexsort((p[:, 1], p[:, 0]))]

    def half(pts: np.ndarray) -> list[np.ndarray]:
        h: list[np.ndarray] = []
        for q in pts:
            while len(h) >= 2 and np.cross(h[-1] - h[-2], q - h[-2]) <= 0:
                h.pop()
            h.append(q)
        return h

    lower, upper = half(p), half(p[::-1])
    return np.array(lower[:-1] + upper[:-1])


def log_plane(w: ColumnWriter, root: str, sc: Any, r: EpisodeResult, color: tuple, top: bool) -> None:
    """Desired path, accuracy points, obstacles with margins and the platform trail under ``root``.

    Radii are in UI points (negative), so lines stay legible at any zoom."""
    rr, rec = w.rr, w.rec
    p_d = r["p_d"]
    if len(p_d):
        rec.log(f"{root}/path", rr.LineStrips3D([p_d], colors=[(30, 30, 30)], radii=[-1.0]), static=True)
    info = getattr(sc, "trajectory_info", None) or {}
    pts = np.asarray(getattr(sc, "traj_points", np.zeros((0, 3))), float).reshape(-1, 3)
    if len(pts) and info.get("mode", "points") == "points":  # accuracy points (planned paths are dense)
        rec.log(f"{root}/waypoints", rr.Points3D(pts, colors=[(30, 30, 30)], radii=[-3.0]), static=True)
    if info.get("obstacles"):
        z0 = info.get("z0")
        z = float(z0) if z0 is not None else (float(np.mean(p_d[:, 2])) if len(p_d) else 0.0)
        for i, (outline, mline) in enumerate(obstacle_outlines(info)):
            o3 = np.column_stack([outline, np.full(len(outline), z)])
            base = f"{root}/obstacles/{i + 1}"
            rec.log(base, rr.LineStrips3D([o3], colors=[(200, 30, 30)], radii=[-1.5]), static=True)
            fan = np.array([[0, k, k + 1] for k in range(1, len(o3) - 2)], dtype=np.uint32)
            if len(fan):
                rec.log(
                    f"{base}/fill",
                    rr.Mesh3D(vertex_positions=o3[:-1], triangle_indices=fan, albedo_factor=(220, 60, 60, 90)),
                    static=True,
                )
            if mline is not None:
                m3 = np.column_stack([mline, np.full(len(mline), z)])
                rec.log(f"{base}/margin", rr.LineStrips3D([m3], colors=[(240, 150, 40)], radii=[-1.0]), static=True)
    rec.send_columns(f"{root}/trail", indexes=w.index, columns=rr.Points3D.columns(positions=r["p"]))
    rec.log(f"{root}/trail", rr.Points3D.from_fields(colors=[color], radii=[-1.5 if top else -1.0]), static=True)
    if top:  # the platform now (latest-at), labelled
        rec.send_columns(f"{root}/platform", indexes=w.index, columns=rr.Points3D.columns(positions=r["p"]))
        rec.log(
            f"{root}/platform",
            rr.Points3D.from_fields(colors=[color], radii=[-5.0], labels=[r.controller], show_labels=False),
            static=True,
        )


def log_scene(w: ColumnWriter, root: str, sc: Any, r: EpisodeResult, color: tuple, timeline: Timeline) -> None:
    """The working plane under ``root`` and a label below the robot: its name and fault state,
    updated at the state transitions."""
    rr, rec = w.rr, w.rec
    log_plane(w, root, sc, r, color, top=False)
    states = timeline.actuator_lane()
    label_pos = [[0.0, 0.0, -0.62]]  # below the platform, clear of the robot
    rec.send_columns(
        f"{root}/label",
        indexes=w.at([s[0] for s in states]),
        columns=rr.Points3D.columns(
            positions=np.tile(label_pos, (len(states), 1)),
            labels=[f"{r.controller}\n{s}" for _, s in states],
            colors=[STATE_COLORS.get(s, color) for _, s in states],
        ),
    )
    rec.log(f"{root}/label", rr.Points3D.from_fields(radii=[0.012], show_labels=True), static=True)


def working_plane(sc: Any, results: Mapping[str, EpisodeResult]) -> tuple[np.ndarray, float]:
    """Centre and extent (m) of the working plane's content: paths, trails, obstacles."""
    pts = [r[k][:, :2] for r in results.values() for k in ("p_d", "p") if len(r.t)]
    info = getattr(sc, "trajectory_info", None) or {}
    pts += [np.asarray(m if m is not None else o) for o, m in obstacle_outlines(info)]
    zs = [r["p_d"][:, 2] for r in results.values() if len(r.t)]
    if not pts:
        return np.array([0.0, 0.0, -0.42]), 0.3
    xy = np.vstack(pts)
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    z = float(np.nanmean(np.concatenate(zs))) if zs else 0.0
    return np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, z]), float(max(hi - lo).max() + 0.02)
