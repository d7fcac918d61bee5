"""The stage of a render job: the MuJoCo model and data, one mujoco.Renderer (one GL context),
the camera and the background plate; and the cameras a video can use."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

from deltaftc.errors import ConfigError
from deltaftc.sim.plant import load_model
from deltaftc.viz.video.gl import make_renderer
from deltaftc.viz.video.settings import FREE_CAMERAS, RenderSettings


class Stage:
    """What the episodes of one render job share: the MuJoCo model, an MjData, one
    mujoco.Renderer (one GL context: creating one costs ~0.6 s on llvmpipe), the camera and the
    background plate.

    Cost on llvmpipe: the floor and the sky are static for a fixed camera, so (without real
    shadows) they are rendered once into the *plate*; each frame renders only the robot and the
    decorations over MuJoCo's black clear colour, and the plate fills the black pixels (every lit
    surface has ambient light, so it is never exactly black).
    """

    def __init__(
        self,
        plant: str,
        settings: RenderSettings,
        p_ref: np.ndarray,
        max_geom: int = 4000,
        keep_visible: Sequence[int] = (),
    ):
        """keep_visible: slider channels (faulty encoders) the ``auto`` camera must not have
        behind the base."""
        self.s = s = settings
        self.model = m = load_model(plant)
        self.plant = plant
        m.vis.quality.shadowsize = int(s.shadowsize) if s.shadows else 64
        m.vis.quality.offsamples = int(s.offsamples)
        # an offscreen buffer of exactly the frame size: the model's 1920x1080 doubles the cost
        m.vis.global_.offwidth, m.vis.global_.offheight = s.width, s.height
        self.data = mujoco.MjData(m)
        self.camera = self._camera(s.camera, np.asarray(p_ref, float), set(keep_visible))
        self.renderer = make_renderer(m, s.width, s.height, max_geom=m.ngeom + m.nsite + max_geom)
        scn = self.renderer.scene
        self.geoms = scn.geoms
        F = mujoco.mjtRndFlag
        self.use_plate = s.plate and not (s.shadows or s.reflection)
        scn.flags[F.mjRND_SHADOW] = bool(s.shadows)
        scn.flags[F.mjRND_REFLECTION] = bool(s.reflection)
        scn.flags[F.mjRND_SKYBOX] = not self.use_plate
        self.opt = mujoco.MjvOption()
        if self.use_plate:
            self.opt.geomgroup[0] = 0  # the floor is in the plate
        fl = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self.floor_z = float(m.geom_pos[fl][2]) if fl >= 0 else None
        self.platform_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "platform")
        mujoco.mj_forward(m, self.data)
        self.update()
        self.n_model = int(scn.ngeom)  # the model's geoms come first; user geoms after them
        self.owner: Any = None  # the EpisodeView whose user geoms fill the slots after n_model
        self.plate = self.floor_xy = None
        self.proj = self._projection()
        if self.use_plate:
            self._render_plate()

    def _auto_azimuth(self, keep_visible: set[int]) -> float:
        """125 deg (the front-right view), or that view turned by 120 deg steps so that the
        slider farthest from the camera, hidden behind the base, is none of keep_visible."""
        m = self.model
        xy = {}
        for c in (1, 2, 3):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"slider{c}")
            if b >= 0:
                xy[c] = np.asarray(m.body_pos[b][:2], float)  # top-level bodies: home position
        for az in (125.0, 245.0, 5.0):
            if not keep_visible or not xy:
                return az
            f = np.array([math.cos(math.radians(az)), math.sin(math.radians(az))])
            back = max(xy, key=lambda c: float(xy[c] @ f))
            if back not in keep_visible:
                return az
        return 125.0

    def _camera(self, name: str, p_ref: np.ndarray, keep_visible: set[int] | None = None):
        m = self.model
        if name in FREE_CAMERAS:
            cam = mujoco.MjvCamera()
            mujoco.mjv_defaultFreeCamera(m, cam)
            z0 = float(p_ref[0][2])
            if name == "auto":  # the whole robot and its working plane, from the front-right
                cam.lookat[:] = (0.0, 0.0, 0.6 * z0)
                cam.distance, cam.elevation = 0.95, -28.0
                cam.azimuth = self._auto_azimuth(keep_visible or set())
            elif name == "closeup":  # the working plane: path, trail and platform
                c = np.nanmean(p_ref, axis=0)
                cam.lookat[:] = (c[0], c[1], z0 + 0.02)
                cam.distance, cam.azimuth, cam.elevation = 0.5, 125.0, -35.0
            return cam
        cid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if cid < 0:
            raise ConfigError(f"--camera: unknown camera {name!r} (expected one of {camera_names(m)})")
        return cid

    def update(self) -> None:
        self.renderer.update_scene(self.data, camera=self.camera, scene_option=self.opt)

    def _render_plate(self) -> None:
        """Floor and sky alone (no robot), once: the background of every frame."""
        scn = self.renderer.scene
        opt = mujoco.MjvOption()
        for i in range(len(opt.geomgroup)):
            opt.geomgroup[i] = 1 if i == 0 else 0
        for i in range(len(opt.sitegroup)):
            opt.sitegroup[i] = 0
        self.renderer.update_scene(self.data, camera=self.camera, scene_option=opt)
        scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = True
        self.plate = self.renderer.render().copy()
        self.plate_v = self.plate.reshape(-1).view("V3").reshape(self.plate.shape[:2])
        scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        h, w = self.plate.shape[:2]
        self.u32 = np.empty(h * w, np.uint32)
        self.mb = np.empty((h, w), bool)
        if self.floor_z is not None:
            self.floor_xy = self._floor_coordinates(h, w)
        self.owner = None  # the plate's update_scene dropped the user geoms' slots count

    def _projection(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """Camera (pos, right, up, forward, focal length in px) of the last update_scene."""
        cam = self.renderer.scene.camera[0]
        pos = np.array(cam.pos, float)
        fwd = np.array(cam.forward, float)
        up = np.array(cam.up, float)
        right = np.cross(fwd, up)
        # MuJoCo's frustum: top/bottom at the near plane give the vertical field of view
        f = (self.s.height / 2) * cam.frustum_near / (0.5 * (cam.frustum_top - cam.frustum_bottom))
        return pos, right, up, fwd, float(f)

    def project(self, P: np.ndarray) -> np.ndarray:
        """Pixel coordinates (u right, v down) of world points P (n, 3)."""
        pos, right, up, fwd, f = self.proj
        d = np.atleast_2d(P) - pos
        z = d @ fwd
        return np.c_[self.s.width / 2 + f * (d @ right) / z, self.s.height / 2 - f * (d @ up) / z]

    def _floor_coordinates(self, h: int, w: int) -> np.ndarray:
        """World (x, y) on the floor plane seen through each pixel (far away: 1e9)."""
        pos, right, up, fwd, f = self.proj
        u = ((np.arange(w) + 0.5 - w / 2) / f).astype(np.float32)
        v = ((np.arange(h) + 0.5 - h / 2) / f).astype(np.float32)
        dirs = (fwd + u[None, :, None] * right - v[:, None, None] * up).astype(np.float32)
        dz = dirs[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(dz < -1e-9, (self.floor_z - pos[2]) / dz, np.inf)
        xy = pos[None, None, :2] + t[..., None] * dirs[..., :2]
        return np.where(np.isfinite(xy), xy, 1e9).astype(np.float32)

    def close(self) -> None:
        self.renderer.close()


def camera_names(model: mujoco.MjModel) -> list[str]:
    """The cameras a video can use: the free ones (auto, closeup, free) and the model's."""
    return list(FREE_CAMERAS) + [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]


def check_camera(plant: str, camera: str) -> None:
    """ConfigError unless `camera` is a free camera or one of the plant model's."""
    if camera in FREE_CAMERAS:
        return
    m = load_model(plant)
    if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
        raise ConfigError(f"--camera: unknown camera {camera!r} (expected one of {camera_names(m)})")
