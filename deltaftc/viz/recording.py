"""Rerun recordings of fault episodes (``recording.rrd``) and ``deltaftc view FILE``.

`write_recording` writes one ``.rrd`` for an episode with every controller in its own entity
subtree, so they can be compared in one viewer.  Everything per control step goes through
``send_columns`` (one call per entity), on the timeline ``sim_time`` (seconds).  Layout::

    /scenario                                TextDocument: scenario, fault, per-controller summary
    /<ctrl>/world                            static Transform3D: the controller's sideways offset in 3D
    /<ctrl>/world/robot/<body>               Transform3D per step: MuJoCo body pose (xpos, xquat)
    /<ctrl>/world/robot/<body>/<geom>        static Transform3D (geom in body, as in the MJCF) + Mesh3D
    /<ctrl>/world/path, waypoints            desired platform path (LineStrips3D), accuracy points
    /<ctrl>/world/obstacles/<i>[/margin]     obstacles and their safety margins (scenarios in "obstacles" mode)
    /<ctrl>/world/trail                      platform position per step (Points3D; shown up to the cursor)
    /<ctrl>/world/label                      controller name and fault state above the robot (at events)
    /<ctrl>/joint/{q,q_d}                    slider positions, true and desired [m]
    /<ctrl>/joint/error                      q_d - q [mm]
    /<ctrl>/task/{error,error_norm}          p_d - p and |p_d - p| [mm]
    /<ctrl>/force/{tau_cmd,tau_sat,tau_applied,limit}   commanded, saturated, applied force, +-saturation [N]
    /<ctrl>/fault/{true,estimate}            true fault + disturbance vs the observer's M z_hat [N]
    /<ctrl>/residual/{value,threshold}       filtered residual vs +-threshold [N]
    /<ctrl>/velocity/{true,estimate}         slider velocity: MuJoCo vs observer [m/s]
    /<ctrl>/sensor/{q_meas,q_used}           encoder reading and the value the loop used (reconstructed) [m]
    /<ctrl>/sensor/enc_error/{raw,used}      q_meas - q and q_used - q [mm]
    /<ctrl>/sensor/kin/{residual,threshold}  kinematic residual q_meas - IK(p_cam) vs +-kin_threshold [mm]
                                             (the sensor/ subtree only with sensor faults or a camera)
    /events                                  TextLog: the declared fault onsets (actuator and sensor), once
    /<ctrl>/events                           TextLog: detection, isolation, sensor faults isolated, accommodation
    /<ctrl>/status, /<ctrl>/sensor_status    StateChange: actuator and sensor fault state lanes
    /<ctrl>/markers/<plot>/<event>           vertical event markers drawn in the plots
    /<ctrl>/video                            the rendered MP4 (AssetVideo + VideoFrameReference), when given

Multi-channel series are one entity with three scalars per row (channels 1..3).  A blueprint
is sent with the recording: the 3D view, the controllers' task error, the fault estimate, the
residuals, the forces, the fault-state lanes and the event log on one screen, with a tab per
controller for the remaining plots.
"""

from __future__ import annotations

import argparse
import functools
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from deltaftc.analysis.sensor_story import has_sensor_story, sensor_state_changes
from deltaftc.errors import ConfigError
from deltaftc.record import EpisodeResult

TIMELINE = "sim_time"
APPLICATION_ID = "deltaftc"
ROBOT_SPACING = 0.8  # m between the controllers' robots in the 3D view (base radius 0.34 m)

# colours (RGB 0..255)
CHANNEL_COLORS = [(228, 26, 28), (55, 126, 184), (77, 175, 74)]
CHANNEL_LIGHT = [(251, 154, 153), (166, 206, 227), (178, 223, 138)]
CHANNEL_DARK = [(130, 10, 12), (20, 55, 110), (25, 95, 25)]
CONTROLLER_PALETTE = [(0, 158, 115), (230, 159, 0), (86, 180, 233), (204, 121, 167), (213, 94, 0), (0, 114, 178)]
EVENT_COLORS = {
    "onset": (220, 30, 30),
    "detection": (255, 140, 0),
    "accommodation": (0, 160, 90),
    "sensor_onset": (150, 40, 200),
    "sensor": (40, 170, 200),
}
STATE_COLORS = {
    "nominal": (110, 110, 110),
    "fault (undetected)": (220, 30, 30),
    "fault detected": (255, 140, 0),
    "accommodating": (0, 160, 90),
    "diverged": (120, 0, 120),
}


def _rr():
    import rerun as rr

    return rr


# ==========================================================================================
# robot geometry (the MJCF's meshes, loaded with trimesh) and MuJoCo body poses
# ==========================================================================================
@dataclass(frozen=True)
class GeomVisual:
    """One mesh geom of the MJCF: vertices in the geom frame, the geom's pose in its body."""

    body: str
    name: str
    vertices: np.ndarray  # (3k, 3) float32, one triangle per 3 rows (flat shading)
    normals: np.ndarray  # (3k, 3) float32
    pos: np.ndarray  # (3,) geom position in the body frame (as authored in the MJCF)
    quat: np.ndarray  # (4,) wxyz, geom orientation in the body frame
    rgba: tuple[float, float, float, float]


def load_stl_triangles(path: Path) -> np.ndarray:
    """Triangles (k, 3, 3) of an STL file.  Binary STL (what `mjcf.build_meshes` writes through
    trimesh) is read directly with numpy, which saves trimesh's ~0.3 s import (scipy); other
    files go through ``trimesh.load``.  tests/test_recording.py checks both agree."""
    data = Path(path).read_bytes()
    if len(data) >= 84:
        k = int(np.frombuffer(data, "<u4", 1, 80)[0])
        if len(data) == 84 + 50 * k:
            rec = np.frombuffer(data, np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]), k, 84)
            return rec["v"].astype(float)
    import trimesh

    tm = trimesh.load(str(path), file_type="stl", force="mesh", process=False)
    return np.asarray(tm.vertices, float)[np.asarray(tm.faces)]


@functools.lru_cache(maxsize=4)
def robot_visuals(variant: str) -> tuple[GeomVisual, ...]:
    """The mesh geoms of ``delta_<variant>.xml``: STL files through trimesh, poses as authored (MjSpec)."""
    import mujoco

    from deltaftc.sim.mjcf import model_path

    xml = model_path(variant, scene=False)
    spec = mujoco.MjSpec.from_file(str(xml))
    meshdir = xml.parent / (spec.meshdir or "")
    meshes = {m.name: m for m in spec.meshes}
    materials = {m.name: tuple(float(c) for c in m.rgba) for m in spec.materials}
    out = []
    for g in spec.geoms:
        if g.type != mujoco.mjtGeom.mjGEOM_MESH or g.meshname not in meshes:
            continue
        m = meshes[g.meshname]
        tri = load_stl_triangles(meshdir / m.file)
        tri = tri * np.asarray(m.scale, float)
        fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
        rgba = materials.get(g.material) or tuple(float(c) for c in g.rgba)
        out.append(
            GeomVisual(
                body=g.parent.name,
                name=g.name,
                vertices=tri.reshape(-1, 3).astype(np.float32),
                normals=np.repeat(fn, 3, axis=0).astype(np.float32),
                pos=np.array(g.pos, float),
                quat=np.array(g.quat, float),
                rgba=rgba,  # type: ignore[arg-type]
            )
        )
    return tuple(out)


@functools.lru_cache(maxsize=4)
def _model(variant: str):
    from deltaftc.sim.plant import load_model

    return load_model(variant)


def body_poses(variant: str, qpos: np.ndarray) -> tuple[list[str], np.ndarray, np.ndarray]:
    """World poses of the MuJoCo bodies for each recorded qpos row (mj_kinematics).

    Returns (body names, positions (n, nbody, 3), quaternions (n, nbody, 4) in MuJoCo's wxyz)."""
    import mujoco

    model = _model(variant)
    data = mujoco.MjData(model)
    n = len(qpos)
    pos = np.empty((n, model.nbody, 3))
    quat = np.empty((n, model.nbody, 4))
    qv, xpos, xquat, kin = data.qpos, data.xpos, data.xquat, mujoco.mj_kinematics  # views, bound once
    for k, row in enumerate(np.asarray(qpos, float)):
        qv[:] = row
        kin(model, data)
        pos[k] = xpos
        quat[k] = xquat
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) or f"body{i}" for i in range(model.nbody)]
    return names, pos, quat


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


# ==========================================================================================
# events
# ==========================================================================================
@dataclass(frozen=True)
class Event:
    t: float
    kind: str  # onset | sensor_onset | detection | isolation | sensor | accommodation | alarm | diverged
    text: str
    level: str = "INFO"


EVENT_ORDER = {
    "onset": 0,
    "sensor_onset": 1,
    "detection": 2,
    "isolation": 3,
    "sensor": 4,
    "accommodation": 5,
    "alarm": 6,
    "diverged": 7,
}


def is_ftc(name: str, ctrl_type: str | None = None) -> bool:
    """FTC controllers switch their accommodation on at the detection time."""
    return name.startswith("ftc") or (ctrl_type or "").startswith("ftc")


def declared_onsets(r: EpisodeResult) -> list[Event]:
    """The declared faults (ground truth, ``r.faults``) as onset events: actuator ("onset") and
    sensor ("sensor_onset").  Without declared faults, ``r.fault_time`` is an actuator onset."""
    out = []
    for f in r.faults:
        chs = ", ".join(str(c) for c in f.get("channels") or []) or "-"
        label = f" '{f['label']}'" if f.get("label") else ""
        if f.get("class") == "sensor":
            what = f"{f.get('component', 'sensor')} {chs}" if f.get("component") == "encoder" else f.get("component")
            text = f"SENSOR FAULT ONSET{label}: {what} ({f.get('type', '?')})"
            out.append(Event(float(f["onset"]), "sensor_onset", text, "WARN"))
        else:
            out.append(
                Event(float(f["onset"]), "onset", f"ACTUATOR FAULT ONSET{label} (faulty channels {chs})", "WARN")
            )
    if not r.faults and r.fault_time is not None:
        chs = ", ".join(str(c) for c in r.faulty_channels) or "-"
        out.append(Event(float(r.fault_time), "onset", f"ACTUATOR FAULT ONSET (faulty channels {chs})", "WARN"))
    out.sort(key=lambda e: (e.t, EVENT_ORDER[e.kind]))
    return out


def _sensor_text(r: EpisodeResult, e: dict[str, Any]) -> str:
    comp, ch, why = e.get("component"), e.get("channel"), e.get("type", "")
    if comp == "encoder":
        return f"{r.controller}: SENSOR FAULT isolated: encoder {ch} ({why}); reading reconstructed (q_used)"
    return f"{r.controller}: SENSOR FAULT isolated: {comp} ({why}); {comp} dropped"


def episode_events(r: EpisodeResult, ftc: bool, isolation_window: float = 0.1) -> list[Event]:
    """The fault story of one episode, in time order: the declared onsets (actuator and sensor),
    actuator detection (with the channels isolated at that instant), later isolations, sensor
    faults diagnosed (``r.events``), accommodation (FTC controllers), further alarms, divergence."""
    ev: list[Event] = list(declared_onsets(r))
    tf = r.actuator_fault_time
    if r.t_detect is not None:
        td = float(r.t_detect)
        first = [e.get("channel") for e in r.events if e.get("class") == "actuator" and abs(e["t"] - td) < 1e-12]
        first = first or [c for a, c in r.alarms if abs(a - td) < 1e-12]
        late = "" if tf is None else f" +{1e3 * (td - tf):.0f} ms"
        false = " FALSE ALARM (before the fault)" if tf is None or td < tf else ""
        thr = np.asarray(r.threshold, float)
        res = np.abs(r["residual"])
        win = (r.t >= td - 1e-12) & (r.t <= td + isolation_window + 1e-12)
        iso_now, iso_later = [], []
        for c in r.isolated_channels:
            idx = np.flatnonzero(win & (res[:, c - 1] > thr[c - 1]))
            ti = float(r.t[idx[0]]) if len(idx) else td
            (iso_now if ti <= td + 1e-12 else iso_later).append((ti, c))
        chs = ", ".join(str(c) for c in sorted(set(first))) or "?"
        iso = f", isolated: ch {', '.join(str(c) for _, c in iso_now)}" if iso_now else ""
        text = f"{r.controller}: ACTUATOR FAULT DETECTED{late}{false} (alarm ch {chs}){iso}"
        ev.append(Event(td, "detection", text, "WARN"))
        for ti, c in iso_later:
            ev.append(Event(ti, "isolation", f"{r.controller}: actuator fault isolated to ch {c}", "WARN"))
        if ftc:
            ev.append(Event(td, "accommodation", f"{r.controller}: accommodation ON (compensates M z_hat)"))
        for a, c in r.alarms:
            if a > td + 1e-12:
                ev.append(Event(float(a), "alarm", f"{r.controller}: alarm ch {c}", "DEBUG"))
    for e in r.events:
        if e.get("class") == "sensor":
            ev.append(Event(float(e["t"]), "sensor", _sensor_text(r, e), "WARN"))
    if r.status != "ok":
        t_end = float(r.t[-1]) if len(r.t) else 0.0
        ev.append(Event(t_end, "diverged", f"{r.controller}: DIVERGED: {r.reason}", "ERROR"))
    ev.sort(key=lambda e: (e.t, EVENT_ORDER.get(e.kind, 9)))
    return ev


def state_changes(r: EpisodeResult, ftc: bool) -> list[tuple[float, str]]:
    """(time, state) transitions of the episode's actuator-fault state (for the StateChange lanes)."""
    t0 = float(r.t[0]) if len(r.t) else 0.0
    out = [(t0, "nominal")]
    tf, td = r.actuator_fault_time, r.t_detect
    if tf is not None and (td is None or tf <= td):
        out.append((float(tf), "fault (undetected)"))
    if td is not None:
        out.append((float(td), "accommodating" if ftc else "fault detected"))
    if r.status != "ok":
        out.append((float(r.t[-1]) if len(r.t) else t0, "diverged"))
    out.sort(key=lambda x: x[0])
    return out


# ==========================================================================================
# writing
# ==========================================================================================
def time_column(times: Any) -> Any:
    """The simulation-time index for ``times`` (s), rounded to whole nanoseconds (rerun truncates
    float seconds, which would put k * 1 ms at k ms - 1 ns for some k)."""
    ns = np.round(np.asarray(times, float) * 1e9).astype(np.int64)
    return _rr().TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))


class _Writer:
    def __init__(self, rec: Any, t: np.ndarray):
        self.rr = _rr()
        self.rec = rec
        self.t = np.asarray(t, float)
        self.index = self.at(self.t)

    def at(self, times: Any) -> list[Any]:
        return [time_column(times)]

    def series(self, path: str, values: np.ndarray, names: list[str], colors: list, widths: float | list = 1.5) -> None:
        rr = self.rr
        v = np.asarray(values, float)
        if v.ndim == 1:
            v = v[:, None]
        self.rec.send_columns(path, indexes=self.index, columns=rr.Scalars.columns(scalars=v))
        w = widths if isinstance(widths, list) else [widths] * v.shape[1]
        self.rec.log(path, rr.SeriesLines(names=names, colors=colors, widths=w), static=True)

    def constant(self, path: str, values: list[float], t0: float, t1: float, names: list[str], colors: list) -> None:
        """Horizontal lines (thresholds, limits): two rows, at the start and at the end."""
        rr = self.rr
        v = np.tile(np.asarray(values, float), (2, 1))
        self.rec.send_columns(path, indexes=self.at([t0, t1]), columns=rr.Scalars.columns(scalars=v))
        self.rec.log(path, rr.SeriesLines(names=names, colors=colors, widths=[1.0] * len(values)), static=True)

    def marker(self, path: str, t: float, lo: float, hi: float, name: str, color: tuple) -> None:
        """A vertical line at time t from lo to hi (two rows at the same time)."""
        rr = self.rr
        self.rec.send_columns(
            path, indexes=self.at([t, t + 1e-9]), columns=rr.Scalars.columns(scalars=np.array([[lo], [hi]], float))
        )
        self.rec.log(
            path,
            rr.SeriesLines(names=[name], colors=[color], widths=[1.5], aggregation_policy="Off"),
            static=True,
        )


def _span(*arrays: np.ndarray, pad: float = 0.05) -> tuple[float, float]:
    vals = np.concatenate([np.ravel(a) for a in arrays])
    vals = vals[np.isfinite(vals)]
    if not len(vals):
        return -1.0, 1.0
    lo, hi = float(vals.min()), float(vals.max())
    d = max(hi - lo, 1e-9) * pad
    return lo - d, hi + d


def _ch_names(prefix: str) -> list[str]:
    return [f"{prefix}{i + 1}" for i in range(3)]


def _obstacle_outlines(info: Mapping[str, Any]) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """(outline (k,2), margin outline (k,2) or None) for each obstacle in a planned scenario."""
    obstacles = list(info.get("obstacles") or [])
    margin = info.get("margin")
    out = []
    grown = None
    if obstacles and margin:
        try:
            from deltaftc.scenario.planning import grow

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


def _log_robot(w: _Writer, root: str, r: EpisodeResult) -> None:
    """Static meshes and per-step body poses of one controller's robot."""
    rr, rec = w.rr, w.rec
    visuals = robot_visuals(r.plant)
    names, pos, quat = body_poses(r.plant, r.qpos)
    ids = {n: i for i, n in enumerate(names)}
    used = {g.body for g in visuals}
    for b in sorted(used, key=lambda b: ids.get(b, 0)):
        i = ids.get(b)
        if i is None:
            continue
        path = f"{root}/robot/{b}"
        p, q = pos[:, i], wxyz_to_xyzw(quat[:, i])
        if np.all(p == p[0]) and np.all(q == q[0]):  # a fixed body (the base)
            rec.log(path, rr.Transform3D(translation=p[0], quaternion=q[0]), static=True)
        else:
            rec.send_columns(path, indexes=w.index, columns=rr.Transform3D.columns(translation=p, quaternion=q))
    for g in visuals:  # the geom's pose in its body and its mesh: one static row
        rgba = [int(round(255 * c)) for c in g.rgba]
        rec.log(
            f"{root}/robot/{g.body}/{g.name}",
            rr.Transform3D(translation=g.pos, quaternion=wxyz_to_xyzw(g.quat)),
            rr.Mesh3D(vertex_positions=g.vertices, vertex_normals=g.normals, albedo_factor=rgba),
            static=True,
        )


def _log_plane(w: _Writer, root: str, sc: Any, r: EpisodeResult, color: tuple, top: bool) -> None:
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
        for i, (outline, mline) in enumerate(_obstacle_outlines(info)):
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


def _log_scene(w: _Writer, root: str, sc: Any, r: EpisodeResult, color: tuple, ftc: bool) -> None:
    rr, rec = w.rr, w.rec
    _log_plane(w, root, sc, r, color, top=False)
    # name + fault state below the robot, updated at the state transitions
    states = state_changes(r, ftc)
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


def _log_series(w: _Writer, c: str, sc: Any, r: EpisodeResult, color: tuple, events: list[Event]) -> None:
    rr, rec = w.rr, w.rec
    S, L = CHANNEL_COLORS, CHANNEL_LIGHT
    t0 = float(r.t[0]) if len(r.t) else 0.0
    t1 = float(r.t[-1]) if len(r.t) else 0.0
    w.series(f"/{c}/joint/q", r["q"], _ch_names("q"), S, 2.0)
    w.series(f"/{c}/joint/q_d", r["q_d"], _ch_names("q_d"), L, 1.0)
    e_q = 1e3 * (r["q_d"] - r["q"])
    w.series(f"/{c}/joint/error", e_q, _ch_names("e_q"), S)
    e_p = 1e3 * (r["p_d"] - r["p"])
    w.series(f"/{c}/task/error", e_p, [f"e_{a}" for a in "xyz"], S)
    w.series(f"/{c}/task/error_norm", np.linalg.norm(e_p, axis=1), [c], [color], 2.0)
    w.series(f"/{c}/force/tau_cmd", r["tau_cmd"], _ch_names("cmd"), L, 3.0)
    w.series(f"/{c}/force/tau_sat", r["tau_sat"], _ch_names("sat"), S, 1.0)
    w.series(f"/{c}/force/tau_applied", r["tau_applied"], _ch_names("applied"), CHANNEL_DARK, 1.5)
    sat = float(getattr(sc, "saturation", 100.0))
    w.constant(f"/{c}/force/limit", [sat, -sat], t0, t1, ["+sat", "-sat"], [(0, 0, 0), (0, 0, 0)])
    truth = r["fault"] + r["dist"]
    w.series(f"/{c}/fault/true", truth, _ch_names("true"), L, 3.0)
    w.series(f"/{c}/fault/estimate", r["fault_est"], _ch_names("est"), S, 1.0)
    w.series(f"/{c}/residual/value", r["residual"], _ch_names("r"), S, 1.5)
    thr = [float(x) for x in r.threshold]
    if len(set(thr)) == 1:
        w.constant(f"/{c}/residual/threshold", [thr[0], -thr[0]], t0, t1, ["+thr", "-thr"], [(0, 0, 0)] * 2)
    else:
        w.constant(
            f"/{c}/residual/threshold", thr + [-x for x in thr], t0, t1, _ch_names("+thr") + _ch_names("-thr"), L + L
        )
    w.series(f"/{c}/velocity/true", r["qd"], _ch_names("true"), L, 3.0)
    w.series(f"/{c}/velocity/estimate", r["qd_hat"], _ch_names("est"), S, 1.0)

    sensor = has_sensor_story(r)
    if sensor:
        _log_sensor_series(w, c, sc, r)

    # events: text log (the onsets are logged once, at /events), state lanes, vertical markers
    own = [e for e in events if e.kind not in ("onset", "sensor_onset")]
    if own:
        rec.send_columns(
            f"/{c}/events",
            indexes=w.at([e.t for e in own]),
            columns=rr.TextLog.columns(text=[e.text for e in own], level=[e.level for e in own]),
        )
    states = state_changes(r, ftc=any(e.kind == "accommodation" for e in events))
    rec.send_columns(
        f"/{c}/status",
        indexes=w.at([s[0] for s in states]),
        columns=rr.StateChange.columns(state=[s for _, s in states]),
    )
    rec.log(
        f"/{c}/status",
        rr.StateConfiguration(values=list(STATE_COLORS), colors=list(STATE_COLORS.values())),
        static=True,
    )
    spans = {
        "task": _span(np.linalg.norm(e_p, axis=1), np.zeros(1)),
        "fault": _span(truth, r["fault_est"]),
        "residual": _span(r["residual"], np.asarray(thr), -np.asarray(thr)),
        "force": _span(r["tau_sat"], r["tau_cmd"], r["tau_applied"]),
    }
    if sensor:
        sensor_states = sensor_state_changes(r)
        rec.send_columns(
            f"/{c}/sensor_status",
            indexes=w.at([s[0] for s in sensor_states]),
            columns=rr.StateChange.columns(state=[s for _, s in sensor_states]),
        )
        values = sorted({s for _, s in sensor_states})
        rec.log(
            f"/{c}/sensor_status",
            rr.StateConfiguration(values=values, colors=[_sensor_state_color(v) for v in values]),
            static=True,
        )
        kin = 1e3 * r["kin_residual"]
        kthr = 1e3 * float(getattr(getattr(sc, "diagnosis", None), "kin_threshold", 5e-4))
        spans["sensor"] = _span(1e3 * (r["q_meas"] - r["q"]), 1e3 * (r["q_used"] - r["q"]))
        spans["kin"] = _span(kin, np.array([kthr, -kthr]))
    plots = {
        "onset": ("task", "fault", "residual", "force"),
        "detection": ("task", "fault", "residual", "force"),
        "sensor_onset": ("task", "sensor", "kin"),
        "sensor": ("task", "sensor", "kin"),
    }
    seen: dict[tuple[str, str], int] = {}
    for e in events:
        for plot in plots.get(e.kind, ()):
            if plot not in spans:
                continue
            k = seen[(plot, e.kind)] = seen.get((plot, e.kind), 0) + 1
            lo, hi = spans[plot]
            path = f"/{c}/markers/{plot}/{e.kind}" + (f"_{k}" if k > 1 else "")
            w.marker(path, e.t, lo, hi, MARKER_NAMES[e.kind], EVENT_COLORS[e.kind])


MARKER_NAMES = {
    "onset": "fault onset",
    "detection": "detection",
    "sensor_onset": "sensor fault onset",
    "sensor": "sensor fault isolated",
}


def _sensor_state_color(state: str) -> tuple[int, int, int]:
    if state == "sensors ok":
        return (110, 110, 110)
    if "undetected" in state:
        return (220, 30, 30)
    if "camera" in state:
        return (120, 0, 120)
    return (0, 160, 90)


def _log_sensor_series(w: _Writer, c: str, sc: Any, r: EpisodeResult) -> None:
    """The sensor-fault story: the encoder reading (raw) and the value the loop used after
    reconstruction, their errors against MuJoCo's true q, the kinematic residual vs its threshold."""
    S, L = CHANNEL_COLORS, CHANNEL_LIGHT
    t0 = float(r.t[0]) if len(r.t) else 0.0
    t1 = float(r.t[-1]) if len(r.t) else 0.0
    w.series(f"/{c}/sensor/q_meas", r["q_meas"], _ch_names("q_meas"), L, 3.0)
    w.series(f"/{c}/sensor/q_used", r["q_used"], _ch_names("q_used"), S, 1.0)
    w.series(f"/{c}/sensor/enc_error/raw", 1e3 * (r["q_meas"] - r["q"]), _ch_names("raw"), L, 3.0)
    w.series(f"/{c}/sensor/enc_error/used", 1e3 * (r["q_used"] - r["q"]), _ch_names("used"), S, 1.5)
    if np.isfinite(r["kin_residual"]).any():
        w.series(f"/{c}/sensor/kin/residual", 1e3 * r["kin_residual"], _ch_names("r_kin"), S, 1.5)
        kthr = 1e3 * float(getattr(getattr(sc, "diagnosis", None), "kin_threshold", 5e-4))
        w.constant(f"/{c}/sensor/kin/threshold", [kthr, -kthr], t0, t1, ["+thr", "-thr"], [(0, 0, 0)] * 2)


def _log_video(w: _Writer, c: str, video: Path, t_end: float) -> bool:
    """Attach <ctrl>.mp4 (frame timestamps read as simulation time); False when it cannot be read."""
    rr, rec = w.rr, w.rec
    try:
        asset = rr.AssetVideo(path=video)
        ts = np.asarray(asset.read_frame_timestamps_nanos(), dtype=np.int64)
    except Exception as exc:  # unreadable or unsupported codec: the recording goes on without it
        print(f"recording: skipping video {video}: {exc}", file=sys.stderr)
        return False
    if not len(ts):
        return False
    rec.log(f"/{c}/video", asset, static=True)
    rec.send_columns(
        f"/{c}/video",
        indexes=[rr.TimeColumn(TIMELINE, duration=ts.astype("timedelta64[ns]"))],
        columns=rr.VideoFrameReference.columns_nanos(ts),
    )
    return True


def _summary_markdown(sc: Any, results: Mapping[str, EpisodeResult]) -> str:
    first = next(iter(results.values()), None)
    tf = getattr(sc, "fault_time", None)
    lines = [
        f"## Scenario `{getattr(sc, 'name', '?')}`",
        "",
        str(getattr(sc, "description", "") or ""),
        "",
        f"* plant: **{getattr(sc, 'plant', '?')}**, first fault onset: **{tf if tf is not None else 'none'} s**",
        f"* detection threshold: {list(first.threshold) if first else '-'} N",
    ]
    lines += [f"* {e.t:g} s: {e.text}" for e in (declared_onsets(first) if first else [])]
    lines += [
        "",
        "| controller | status | actuator fault detected [s] | isolated | sensor faults isolated "
        "| RMS \\|e_p\\| after fault [mm] | max \\|e_p\\| [mm] |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        ep = np.linalg.norm(r["p_d"] - r["p"], axis=1) * 1e3
        after = ep[r.t >= tf] if tf is not None else ep
        rms = f"{np.sqrt(np.mean(after**2)):.3f}" if len(after) else "-"
        mx = f"{ep.max():.3f}" if len(ep) else "-"
        det = f"{r.t_detect:.3f}" if r.t_detect is not None else "-"
        sens = ", ".join(
            f"{e['component']} {e['channel'] or ''} @ {e['t']:.3f} s".replace("  ", " ")
            for e in r.events
            if e.get("class") == "sensor"
        )
        lines.append(f"| {name} | {r.status} | {det} | {r.isolated_channels} | {sens or '-'} | {rms} | {mx} |")
    return "\n".join(lines) + "\n"


# ==========================================================================================
# blueprint
# ==========================================================================================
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
                *_sensor_tab_views(n, n in sensor_names, plot, markers),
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


def _sensor_tab_views(n: str, on: bool, plot: Any, markers: Any) -> list[Any]:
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


def _plane(sc: Any, results: Mapping[str, EpisodeResult]) -> tuple[np.ndarray, float]:
    """Centre and extent (m) of the working plane's content: paths, trails, obstacles."""
    pts = [r[k][:, :2] for r in results.values() for k in ("p_d", "p") if len(r.t)]
    info = getattr(sc, "trajectory_info", None) or {}
    pts += [np.asarray(m if m is not None else o) for o, m in _obstacle_outlines(info)]
    zs = [r["p_d"][:, 2] for r in results.values() if len(r.t)]
    if not pts:
        return np.array([0.0, 0.0, -0.42]), 0.3
    xy = np.vstack(pts)
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    z = float(np.nanmean(np.concatenate(zs))) if zs else 0.0
    return np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, z]), float(max(hi - lo).max() + 0.02)


def write_recording(
    results: Mapping[str, EpisodeResult],
    sc: Any,
    path: str | Path,
    robot: Any = None,
    video_dir: str | Path | None = None,
) -> Path:
    """Write ``path`` (an .rrd) with every controller's episode, the robot in 3D and the blueprint.

    Returns the path.  ``video_dir``: a folder with ``<controller>.mp4`` files to attach (optional)."""
    import rerun as rr

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(results)
    types = {s.name: s.type for s in getattr(sc, "controllers", ()) if hasattr(s, "name")}
    ftc = {n: is_ftc(n, types.get(n)) for n in names}
    iso_win = float(getattr(getattr(sc, "detection", None), "isolation_window", 0.1))
    offsets = {n: np.array([(i - (len(names) - 1) / 2) * ROBOT_SPACING, 0.0, 0.0]) for i, n in enumerate(names)}

    rec = rr.RecordingStream(APPLICATION_ID, make_default=False, make_thread_default=False)
    videos = {}
    if video_dir is not None:
        for n in names:
            f = Path(video_dir) / f"{n}.mp4"
            if f.is_file():
                videos[n] = f
    rec.save(path)
    try:
        rec.send_recording_name(f"{getattr(sc, 'name', 'episode')}: " + ", ".join(names))
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(
            "/scenario", rr.TextDocument(_summary_markdown(sc, results), media_type=rr.MediaType.MARKDOWN), static=True
        )
        first = next(iter(results.values()), None)
        onsets = declared_onsets(first) if first is not None else []
        if onsets:  # ground truth, the same for every controller: logged once
            rec.send_columns(
                "/events",
                indexes=[time_column([e.t for e in onsets])],
                columns=rr.TextLog.columns(text=[e.text for e in onsets], level=[e.level for e in onsets]),
            )
        with_video = []
        for i, n in enumerate(names):
            r = results[n]
            color = CONTROLLER_PALETTE[i % len(CONTROLLER_PALETTE)]
            w = _Writer(rec, r.t)
            events = episode_events(r, ftc[n], iso_win)
            root = f"/{n}/world"
            rec.log(root, rr.Transform3D(translation=offsets[n]), static=True)
            _log_robot(w, root, r)
            _log_scene(w, root, sc, r, color, ftc[n])
            _log_plane(w, f"/{n}/top", sc, r, color, top=True)
            _log_series(w, n, sc, r, color, events)
            if n in videos and _log_video(w, n, videos[n], float(r.t[-1]) if len(r.t) else 0.0):
                with_video.append(n)
        rec.send_blueprint(
            build_blueprint(
                names,
                offsets,
                [n for n in names if ftc[n]],
                with_video,
                _plane(sc, results),
                [n for n in names if has_sensor_story(results[n])],
            )
        )
    finally:
        rec.flush()
        rec.disconnect()
    return path


# ==========================================================================================
# `deltaftc view FILE`
# ==========================================================================================
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="a recording written by `deltaftc run` (DIR/recording.rrd)")
    p.add_argument("--no-spawn", action="store_true", help="only print how to open the file, even with a display")


def rerun_command() -> list[str]:
    """The rerun viewer that ships with rerun-sdk (the venv's `rerun`, else PATH, else `python -m rerun`)."""
    local = Path(sys.executable).parent / "rerun"
    if local.is_file() and os.access(local, os.X_OK):
        return [str(local)]
    found = shutil.which("rerun")
    if found:
        return [found]
    return [sys.executable, "-m", "rerun"]


def check_recording(path: Path) -> int:
    """Raise ConfigError unless ``path`` is a readable .rrd; returns the number of recordings in it."""
    if not path.exists():
        raise ConfigError(f"{path}: no such file (write one with `deltaftc run`, which saves DIR/recording.rrd)")
    if not path.is_file():
        raise ConfigError(f"{path}: not a file")
    try:
        with open(path, "rb") as fh:
            head = fh.read(4)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    if head[:3] != b"RRF":
        raise ConfigError(f"{path}: not a rerun recording (.rrd)")
    try:
        from rerun.chunk import RrdReader

        recs = RrdReader(path).recordings()
    except Exception as exc:
        raise ConfigError(f"{path}: not a valid rerun recording: {exc}") from None
    if not recs:
        raise ConfigError(f"{path}: the file holds no recording")
    return len(recs)


def run(args: argparse.Namespace) -> int:
    path = Path(args.file)
    check_recording(path)
    cmd = rerun_command()
    display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    if display and not args.no_spawn:
        print(f"opening {path} in the rerun viewer ({' '.join(cmd)})")
        try:
            return subprocess.call([*cmd, str(path)])
        except OSError as exc:
            raise ConfigError(f"cannot start the rerun viewer {cmd[0]}: {exc.strerror}") from None
    exe = " ".join(cmd)
    print(f"{path}: a rerun recording." + ("" if display else " No display here (DISPLAY/WAYLAND_DISPLAY unset)."))
    print("Open it with the viewer that ships with rerun-sdk:")
    print(f"    {exe} {path}")
    print("or in a browser (then open the printed http:// URL, forwarding the ports over ssh if remote):")
    print(f"    {exe} --serve-web {path}")
    return 0


def _timed_write(results: Mapping[str, EpisodeResult], sc: Any, path: Path, **kw: Any) -> float:
    """Seconds taken by write_recording (for benchmarks)."""
    t0 = time.perf_counter()
    write_recording(results, sc, path, **kw)
    return time.perf_counter() - t0
