"""The robot in a recording: the MJCF's mesh geoms (static, once) and the MuJoCo body poses
of every recorded step (one column per body)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from deltaftc.memo import memo
from deltaftc.record import EpisodeResult
from deltaftc.sim.mjcf import model_path
from deltaftc.sim.plant import load_model
from deltaftc.viz.recording.columns import ColumnWriter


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
    files go through ``trimesh.load``."""
    data = Path(path).read_bytes()
    if len(data) >= 84:
        k = int(np.frombuffer(data, "<u4", 1, 80)[0])
        if len(data) == 84 + 50 * k:
            rec = np.frombuffer(data, np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]), k, 84)
            return rec["v"].astype(float)
    import trimesh

    tm = trimesh.load(str(path), file_type="stl", force="mesh", process=False)
    return np.asarray(tm.vertices, float)[np.asarray(tm.faces)]


@memo(maxsize=4)
def robot_visuals(variant: str) -> tuple[GeomVisual, ...]:
    """The mesh geoms of ``delta_<variant>.xml``: STL files through trimesh, poses as authored (MjSpec)."""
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
                rgba=rgba,
            )
        )
    return tuple(out)


@memo(maxsize=4)
def _model(variant: str) -> mujoco.MjModel:
    return load_model(variant)


def body_poses(variant: str, qpos: np.ndarray) -> tuple[list[str], np.ndarray, np.ndarray]:
    """World poses of the MuJoCo bodies for each recorded qpos row (mj_kinematics).

    Returns (body names, positions (n, nbody, 3), quaternions (n, nbody, 4) in MuJoCo's wxyz)."""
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


def log_robot(w: ColumnWriter, root: str, r: EpisodeResult) -> None:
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
