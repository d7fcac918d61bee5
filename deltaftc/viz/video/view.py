"""Frames of one episode: the recorded state on a Stage, the scene's decorations (desired path,
trail, obstacles, blob shadow, faulty actuator highlight, faulty encoder boxes) and the overlay."""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from deltaftc.analysis.sensor_story import SensorStory, sensor_channels
from deltaftc.analysis.timeline import Timeline
from deltaftc.errors import ConfigError
from deltaftc.record import EpisodeResult
from deltaftc.viz import style
from deltaftc.viz.video.overlay import Overlay
from deltaftc.viz.video.scene import EYE, geoms_needed, init_geom, line_geom, obstacle_shapes, rotz, simplify_polyline
from deltaftc.viz.video.settings import (
    COLOR_SHADOW,
    HIGHLIGHT_EMISSION,
    OBSTACLE_DEPTH,
    OBSTACLE_GAP,
    PATH_TOLERANCE,
    PATH_WIDTH,
    RAIL_TINT,
    SENSOR_BOX_MARGIN,
    SENSOR_BOX_WIDTH,
    SHADOW_SIGMA,
    SHADOW_STRENGTH,
    TRAIL_WIDTH,
    RenderSettings,
)
from deltaftc.viz.video.stage import Stage

_TRAIL_RGBA = np.asarray(style.TRAIL, np.float32)


class EpisodeView:
    """Renders frames of one episode on a Stage: the MjData is set to the recorded qpos
    (mj_forward), the scene gets the decorations and the frame the overlay.

    User geoms: the desired path and the obstacles are laid out in the scene slots after the
    model's geoms, which mjv_updateScene leaves alone, so they are written only when this view
    takes the stage over from another; the trail (a prefix of one simplified polyline) grows
    by the segments that are new since the last frame.
    """

    def __init__(
        self, result: EpisodeResult, sc: Any = None, settings: RenderSettings | None = None, stage: Stage | None = None
    ):
        if result.n == 0:
            raise ConfigError(f"episode {result.controller!r} has no recorded steps")
        self.r = r = result
        self.s = s = settings or RenderSettings()
        self.sc = sc
        self.path_idx = simplify_polyline(r["p_d"], PATH_TOLERANCE)
        self.trail_idx = simplify_polyline(r["p"], PATH_TOLERANCE)
        shapes, self.z0 = obstacle_shapes(sc)
        self.shapes = shapes if self.z0 is not None else []
        self.own_stage = stage is None
        self.timeline = Timeline.from_result(r)
        self.sensors = SensorStory(r, self.timeline)
        enc = sensor_channels(r)
        if stage is None:
            need = geoms_needed(r, sc, (self.path_idx, self.trail_idx))
            stage = Stage(r.plant, s, r["p_d"], max_geom=need, keep_visible=sorted(enc))
        elif stage.plant != r.plant:
            raise ValueError(f"episode {r.controller!r} ran on plant {r.plant!r}, the stage has {stage.plant!r}")
        self.stage = st = stage
        m = st.model
        gid = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
        chans = [c for c in r.faulty_channels if 1 <= c <= 3]
        self.hl_full = {gid(f"slider{c}") for c in chans} - {-1}
        self.hl_tint = {gid(f"rail{c}") for c in chans} - {-1}
        self.enc_geom = {c: g for c in enc if (g := gid(f"slider{c}")) >= 0}  # faulty encoders' sliders
        self.px = s.height / 480.0
        self.static_end = self.trail_start = st.n_model
        self.trail_done = 0
        self.overlay = Overlay(self) if s.overlay else None

    # -- user geoms ----------------------------------------------------------------------------
    def _alloc(self) -> Any:
        i = self.static_end
        if i >= self.stage.renderer.scene.maxgeom - 4:
            return None
        self.static_end += 1
        return self.stage.geoms[i]

    def _layout_static(self) -> None:
        """Desired path and obstacles in the slots after the model's geoms."""
        self.static_end = self.stage.n_model
        pd = self.r["p_d"]
        w = PATH_WIDTH * self.px
        rgba = np.asarray(style.PATH, np.float32)
        for a, b in zip(self.path_idx[:-1], self.path_idx[1:], strict=True):
            g = self._alloc()
            if g is None:
                break
            line_geom(g, pd[a], pd[b], rgba, w)
        self._layout_obstacles()
        self.trail_start = self.static_end
        self.trail_done = 0

    def _layout_obstacles(self) -> None:
        if not self.shapes:
            return
        h = (OBSTACLE_DEPTH - OBSTACLE_GAP) / 2
        z0 = self.z0 - OBSTACLE_GAP - h  # the prisms' mid-plane
        edge_rgba = np.asarray((*style.OBSTACLE[:3], 1.0), np.float32)
        for sh in self.shapes:
            if sh[0] == "circle":
                c, rad = sh[1], sh[2]
                g = self._alloc()
                if g is None:
                    return
                init_geom(g, mujoco.mjtGeom.mjGEOM_CYLINDER, (rad, h, 0), (c[0], c[1], z0), EYE, style.OBSTACLE)
            else:
                v = sh[1]
                ring = np.vstack([v, v[:1]])
                for a, b in zip(ring[:-1], ring[1:], strict=True):
                    d = b - a
                    L = float(np.hypot(d[0], d[1]))
                    if L == 0:
                        continue
                    g = self._alloc()
                    if g is None:
                        return
                    mid = (a + b) / 2
                    rot = rotz(math.atan2(d[1], d[0]))
                    init_geom(
                        g, mujoco.mjtGeom.mjGEOM_BOX, (L / 2, 0.001, h), (mid[0], mid[1], z0), rot, style.OBSTACLE
                    )
                zz = z0 + h  # the top edges (a cylinder's shading shows its own)
                for a, b in zip(ring[:-1], ring[1:], strict=True):
                    g = self._alloc()
                    if g is None:
                        return
                    line_geom(g, np.array([a[0], a[1], zz]), np.array([b[0], b[1], zz]), edge_rgba, 1.5 * self.px)

    def _trail(self, k: int) -> None:
        """Segments of the simplified trail up to step k (kept from frame to frame), a head
        segment to step k, and (without a plate) a blob shadow geom; sets scene.ngeom."""
        st = self.stage
        p = self.r["p"]
        idx = self.trail_idx
        scn = st.renderer.scene
        nfix = int(np.searchsorted(idx, k, side="right")) - 1  # kept vertices <= k: idx[0..nfix]
        nfix = max(0, min(nfix, scn.maxgeom - 3 - self.trail_start))
        if nfix < self.trail_done:
            self.trail_done = nfix
        w = TRAIL_WIDTH * self.px
        rgba = _TRAIL_RGBA
        for j in range(self.trail_done, nfix):
            line_geom(st.geoms[self.trail_start + j], p[idx[j]], p[idx[j + 1]], rgba, w)
        self.trail_done = nfix
        n = self.trail_start + nfix
        if idx[nfix] != k:
            line_geom(st.geoms[n], p[idx[nfix]], p[k], rgba, w)
            n += 1
        if not st.use_plate and st.floor_z is not None:
            c = st.data.xpos[st.platform_body]
            pos = (c[0], c[1], st.floor_z + 0.001)
            init_geom(st.geoms[n], mujoco.mjtGeom.mjGEOM_CYLINDER, (SHADOW_SIGMA, 0.0005, 0), pos, EYE, COLOR_SHADOW)
            n += 1
        scn.ngeom = n

    def _highlight(self, state: str) -> None:
        if state not in ("active", "detected") or not (self.hl_full or self.hl_tint):
            return
        col = np.asarray((*(style.FAULT_ACTIVE if state == "active" else style.FAULT_DETECTED), 1.0), np.float32)
        geom_t = mujoco.mjtObj.mjOBJ_GEOM
        geoms = self.stage.geoms
        for i in range(self.stage.n_model):
            g = geoms[i]
            if g.objtype != geom_t:
                continue
            if g.objid in self.hl_full:
                g.rgba[:] = col
                g.emission = HIGHLIGHT_EMISSION
            elif g.objid in self.hl_tint:
                g.rgba[:3] = RAIL_TINT * col[:3] + (1 - RAIL_TINT) * g.rgba[:3]
                g.emission = 0.3

    _BOX_EDGES = tuple(
        (a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1
    )  # the 12 edges of a box whose corners are numbered by their (x, y, z) sign bits

    def _sensor_boxes(self, t: float) -> None:
        """A wire box around each faulty encoder's slider (after the geoms _trail laid out):
        magenta while its fault is active and undiagnosed, green once diagnosed."""
        st = self.stage
        scn = st.renderer.scene
        n = int(scn.ngeom)
        w = SENSOR_BOX_WIDTH * self.px
        signs = np.array([[(i >> j & 1) * 2 - 1 for j in range(3)] for i in range(8)], float)
        for c, state in self.sensors.channel_states(t).items():
            g = self.enc_geom.get(c)
            if g is None or n + 12 > scn.maxgeom:
                continue
            aabb = st.model.geom_aabb[g]
            local = aabb[:3] + signs * (aabb[3:] + SENSOR_BOX_MARGIN)
            corners = st.data.geom_xpos[g] + local @ st.data.geom_xmat[g].reshape(3, 3).T
            rgba = self._sensor_rgba[state]
            for a, b in self._BOX_EDGES:
                line_geom(st.geoms[n], corners[a], corners[b], rgba, w)
                n += 1
        scn.ngeom = n

    _sensor_rgba = {
        "active": np.asarray((*style.SENSOR_ACTIVE, 1.0), np.float32),
        "diagnosed": np.asarray((*style.SENSOR_DIAGNOSED, 1.0), np.float32),
    }

    # -- frames --------------------------------------------------------------------------------
    def fault_state(self, t: float) -> str:
        """'none' (no actuator fault in the scenario), 'healthy', 'active' or 'detected' at time t."""
        return self.timeline.actuator_state(t)

    def step_index(self, t: float) -> int:
        """Nearest recorded control step to time t (clamped to the record)."""
        return int(min(max(round(t / self.r.dt), 0), self.r.n - 1))

    def render(self, k: int, t: float | None = None) -> np.ndarray:
        """The RGB frame (H, W, 3) uint8 of control step k, as it goes to the encoder.

        t: the frame's time, when it is past the record (diverged episode: the last state is held)."""
        s, st = self.s, self.stage
        k = int(min(max(k, 0), self.r.n - 1))
        tk = float(self.r.t[k])
        t = tk if t is None else max(float(t), tk)
        st.data.qpos[:] = self.r.qpos[k]
        mujoco.mj_forward(st.model, st.data)
        st.update()
        state = self.fault_state(tk)
        if s.decorations:
            if st.owner is not self:
                self._layout_static()
                st.owner = self
            self._highlight(state)
            self._trail(k)
            if self.enc_geom:
                self._sensor_boxes(tk)
        else:
            st.owner = None
        h, w = s.height, s.width
        buf = np.empty(h * w * 3 + 1, np.uint8)  # one spare byte: see _composite
        frame = st.renderer.render(out=buf[:-1].reshape(h, w, 3))
        if st.plate is not None:
            self._composite(buf, frame)
        if self.overlay is not None:
            self.overlay.draw(frame, k, t, state)
        return frame

    def _composite(self, buf: np.ndarray, f: np.ndarray) -> None:
        """Fill the black (background) pixels of frame f from the plate, with the platform's blob
        shadow.  The black test reads each pixel as an unaligned little-endian uint32 (stride 3
        bytes, hence the spare byte at the end of buf) masked to its 3 bytes."""
        st = self.stage
        h, w = f.shape[:2]
        u = np.ndarray((h * w,), "<u4", buffer=buf, strides=(3,))
        np.bitwise_and(u, 0xFFFFFF, out=st.u32)
        np.equal(st.u32, 0, out=st.mb.reshape(-1))
        # whole pixels as 3-byte void scalars: one masked copy per pixel, not per channel
        np.copyto(f.reshape(-1).view("V3").reshape(h, w), st.plate_v, where=st.mb)
        if self.s.decorations and st.floor_xy is not None:
            self._blob(f, st.mb[:, :, None])

    def _blob(self, f: np.ndarray, mask3: np.ndarray) -> None:
        """A soft shadow on the floor below the platform (where the floor is visible)."""
        st = self.stage
        c = st.data.xpos[st.platform_body]
        R = 2.5 * SHADOW_SIGMA
        ang = np.linspace(0, 2 * np.pi, 9)
        ring = np.c_[c[0] + R * np.cos(ang), c[1] + R * np.sin(ang), np.full(9, st.floor_z)]
        uv = st.project(ring)
        h, w = f.shape[:2]
        u0, v0 = np.floor(uv.min(axis=0)).astype(int)
        u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + 1
        u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
        if u1 <= u0 or v1 <= v0:
            return
        xy = st.floor_xy[v0:v1, u0:u1]
        d2 = (xy[..., 0] - c[0]) ** 2 + (xy[..., 1] - c[1]) ** 2
        shade = 1.0 - SHADOW_STRENGTH * np.exp(-d2 / (SHADOW_SIGMA**2))
        dark = (st.plate[v0:v1, u0:u1] * shade[..., None]).astype(np.uint8)
        np.copyto(f[v0:v1, u0:u1], dark, where=mask3[v0:v1, u0:u1])

    def close(self) -> None:
        if self.own_stage:
            self.stage.close()
