"""Generate the MJCF plant and its meshes from the parameter file (run by `tools/gen_model.py`).

The plant has 21 degrees of freedom: 3 slide joints (the actuated sliders, encoders),
6 rods each hanging from its slider by a universal joint (two hinges), and the
free-floating platform.  Six site-based ``connect`` equality constraints (the spherical
joints at the platform end) close the three parallelogram loops, leaving 3 DoF.  The
platform's orientation is constant only because of the loops.

Two variants come from the same source:

* ``ideal`` -- the paper's assumptions: each rod's mass as two point masses at its ends
  (mass m at mid-rod, transverse inertia m l^2/4, which is exactly two m/2 points at the
  ends), no friction, no armature.  Its dynamics equal the lumped model of eqs 20-27.
* ``realistic`` -- distributed rod inertia (uniform rod, m l^2/12), slider viscous and
  dry friction, actuator armature, hinge damping and a payload on the platform.

`generate` writes the shipped files from the parameter file; `build_model` compiles the model
of a variant with other plant parameters (`deltaftc.sim.plant_params.PlantParams`, a scenario's
``[plant]``), cached per process.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import mujoco
import numpy as np

from deltaftc.memo import Memo
from deltaftc.model.robot import DeltaRobot, load_params
from deltaftc.resources import MODEL_DIR, PARAMS_FILE
from deltaftc.sim.plant_params import PlantParams

VARIANTS = ("ideal", "realistic")

# Simulation settings (why: models/delta3p2us/README.md)
TIMESTEP = 0.0005
EQ_SOLREF = (0.001, 1.0)  # = 2 timesteps, the smallest MuJoCo accepts with refsafe on
EQ_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
ROD_RADIUS = 0.004
# MuJoCo caps solimp's impedance at 0.9999, so the loop constraints keep a regularisation
# R = (1-d)/d * invweight that alone makes the ideal plant's accelerations differ from the
# rigid model by ~1.2e-3 (median) at +-100 N.  The Plant scales the bodies' invweight0 (the
# input of MuJoCo's diagonal approximation) by this factor: R is 10x smaller (d_eff = 1-1e-5),
# the mismatch drops to ~1.2e-4.  See models/delta3p2us/README.md.
INVWEIGHT_SCALE = 0.1


def model_path(variant: str, scene: bool = True) -> Path:
    """Path of the generated XML: ``scene_<variant>.xml`` (with floor, lights, cameras) or ``delta_<variant>.xml``."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown plant variant {variant!r}; expected one of {VARIANTS}")
    return MODEL_DIR / (f"scene_{variant}.xml" if scene else f"delta_{variant}.xml")


def _v(x: np.ndarray | tuple | list) -> str:
    return " ".join(_num(float(c)) for c in x)


def _num(c: float) -> str:
    s = f"{c:.9g}"
    return "0" if s in ("-0", "0") else s


def _quat_z_to(d: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) rotating +z onto unit vector d."""
    d = d / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ d)
    if c < -1 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])
    axis = np.cross(z, d)
    q = np.array([1.0 + c, *axis])
    return q / np.linalg.norm(q)


def build_meshes(robot: DeltaRobot) -> dict[str, bytes]:
    """Binary STL meshes (trimesh) sized from the parameters; frames as used in the MJCF."""
    import trimesh

    P = robot.params
    rail_len = P.q_max + 0.04
    meshes = {
        "base": trimesh.creation.cylinder(radius=P.R + 0.04, height=0.02, sections=48),
        "rail": trimesh.creation.box(extents=(0.02, 0.03, rail_len)),
        "slider": trimesh.creation.box(extents=(0.05, P.w + 0.03, 0.035)),
        "rod": trimesh.creation.cylinder(radius=ROD_RADIUS, height=P.l, sections=16),
        "platform": trimesh.creation.cylinder(radius=P.r + 0.015, height=0.012, sections=36),
    }
    meshes["rail"].apply_translation((0, 0, -rail_len / 2 + 0.02))
    out = {}
    for name, m in meshes.items():
        out[name] = m.export(file_type="stl")
    return out


def build_robot_xml(robot: DeltaRobot, variant: str, meshdir: str = "assets") -> str:
    """The robot MJCF (``delta_<variant>.xml``) at the home pose: all joint values = home.

    `meshdir`: where the meshes are, relative to the XML (an absolute path for a model
    written elsewhere, e.g. a perturbed copy in a temporary directory)."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown plant variant {variant!r}")
    P = robot.params
    RP = P.realistic
    real = variant == "realistic"
    q0 = robot.q0
    p0 = np.asarray(P.p0, float)
    C0 = robot.slider_points(q0)
    S0 = robot.rod_vectors(q0, p0)
    m_rod = P.m_II / 2.0
    if real:
        i_perp, i_ax = m_rod * P.l**2 / 12.0, 0.5 * m_rod * ROD_RADIUS**2
    else:
        i_perp, i_ax = m_rod * (P.l / 2.0) ** 2, 1e-9  # two m/2 point masses at the rod ends
    m_plat = P.m_e + (RP.payload if real else 0.0)
    # platform: a solid disc of radius r + 15 mm and thickness 12 mm (as its mesh)
    r_plat, h_plat = P.r + 0.015, 0.012
    i_plat_z = 0.5 * m_plat * r_plat**2
    i_plat_xy = m_plat * (3 * r_plat**2 + h_plat**2) / 12.0

    L: list[str] = []
    a = L.append
    a(f'<mujoco model="delta3p2us_{variant}">')
    a("  <!-- GENERATED by tools/gen_model.py from params.toml: do not edit by hand. -->")
    a(f'  <compiler angle="radian" inertiafromgeom="false" autolimits="true" meshdir="{meshdir}"/>')
    a(
        f'  <option timestep="{_num(TIMESTEP)}" integrator="implicitfast" solver="Newton" iterations="100" tolerance="1e-12">'
    )
    a('    <flag contact="disable"/>')
    a("  </option>")
    a("  <default>")
    a('    <geom contype="0" conaffinity="0" group="1"/>')
    a(f'    <equality solref="{_v(EQ_SOLREF)}" solimp="{_v(EQ_SOLIMP)}"/>')
    a("  </default>")
    a("  <asset>")
    for name in ("base", "rail", "slider", "rod", "platform"):
        a(f'    <mesh name="{name}" file="{name}.stl"/>')
    a('    <material name="frame" rgba="0.35 0.37 0.40 1"/>')
    a('    <material name="rail" rgba="0.55 0.57 0.60 1"/>')
    for i in range(3):
        a(f'    <material name="slider{i + 1}" rgba="0.15 0.45 0.80 1"/>')
    a('    <material name="rod" rgba="0.80 0.80 0.78 1"/>')
    a('    <material name="platform" rgba="0.90 0.55 0.10 1"/>')
    a("  </asset>")
    a("  <worldbody>")
    a('    <body name="base">')
    a('      <geom name="base" type="mesh" mesh="base" material="frame" pos="0 0 0.03"/>')
    for i in range(3):
        qr = _quat_z_to(-robot.rail[i])
        a(
            f'      <geom name="rail{i + 1}" type="mesh" mesh="rail" material="rail" pos="{_v(robot.A[i])}" quat="{_v(qr)}"/>'
        )
    a("    </body>")
    for i in range(3):
        k = i + 1
        qr = _quat_z_to(-robot.rail[i])
        a(f'    <body name="slider{k}" pos="{_v(C0[i])}">')
        jattr = ""
        if real:
            jattr = (
                f' damping="{_num(RP.slider_damping)}" frictionloss="{_num(RP.slider_frictionloss)}"'
                f' armature="{_num(RP.slider_armature)}"'
            )
        a(
            f'      <joint name="q{k}" type="slide" axis="{_v(robot.rail[i])}" ref="{_num(q0[i])}"'
            f' range="{_num(P.q_min)} {_num(P.q_max)}"{jattr}/>'
        )
        a(f'      <inertial pos="0 0 0" mass="{_num(P.m_a)}" diaginertia="1e-3 1e-3 1e-3"/>')
        a(f'      <geom name="slider{k}" type="mesh" mesh="slider" material="slider{k}" quat="{_v(qr)}"/>')
        s = S0[i]
        sdir = s / np.linalg.norm(s)
        ax2 = np.cross(sdir, robot.t[i])
        ax2 /= np.linalg.norm(ax2)
        qrod = _quat_z_to(sdir)
        for side, sign in (("a", 1.0), ("b", -1.0)):
            off = sign * P.w / 2.0 * robot.t[i]
            hd = f' damping="{_num(RP.hinge_damping)}"' if real else ""
            a(f'      <body name="rod{k}{side}" pos="{_v(off)}">')
            a(f'        <joint name="u{k}{side}1" type="hinge" axis="{_v(robot.t[i])}"{hd}/>')
            a(f'        <joint name="u{k}{side}2" type="hinge" axis="{_v(ax2)}"{hd}/>')
            a(
                f'        <inertial pos="{_v(s / 2)}" quat="{_v(qrod)}" mass="{_num(m_rod)}"'
                f' diaginertia="{_num(i_perp)} {_num(i_perp)} {_num(i_ax)}"/>'
            )
            a(
                f'        <geom name="rod{k}{side}" type="mesh" mesh="rod" material="rod" pos="{_v(s / 2)}" quat="{_v(qrod)}"/>'
            )
            a(f'        <site name="rod{k}{side}_end" pos="{_v(s)}" size="0.005"/>')
            a("      </body>")
        a("    </body>")
    a(f'    <body name="platform" pos="{_v(p0)}">')
    a('      <freejoint name="platform"/>')
    a(
        f'      <inertial pos="0 0 0" mass="{_num(m_plat)}" diaginertia="{_num(i_plat_xy)} {_num(i_plat_xy)} {_num(i_plat_z)}"/>'
    )
    a('      <geom name="platform" type="mesh" mesh="platform" material="platform"/>')
    a('      <site name="ee" pos="0 0 0" size="0.006" rgba="1 0 0 1"/>')
    for i in range(3):
        k = i + 1
        for side, sign in (("a", 1.0), ("b", -1.0)):
            pos = P.r * robot.u[i] + sign * P.w / 2.0 * robot.t[i]
            a(f'      <site name="plat{k}{side}" pos="{_v(pos)}" size="0.005"/>')
    a("    </body>")
    a("  </worldbody>")
    a("  <equality>")
    for k in (1, 2, 3):
        for side in "ab":
            a(f'    <connect name="loop{k}{side}" site1="rod{k}{side}_end" site2="plat{k}{side}"/>')
    a("  </equality>")
    a("  <actuator>")
    for k in (1, 2, 3):
        a(f'    <motor name="m{k}" joint="q{k}" gear="1" ctrlrange="-100 100"/>')
    a("  </actuator>")
    a("  <sensor>")
    for k in (1, 2, 3):
        a(f'    <jointpos name="enc{k}" joint="q{k}"/>')
    a('    <framepos name="platform_pos" objtype="site" objname="ee"/>')
    a('    <framequat name="platform_quat" objtype="site" objname="ee"/>')
    a("  </sensor>")
    a("</mujoco>")
    return "\n".join(L) + "\n"


def build_scene_xml(robot: DeltaRobot, variant: str) -> str:
    """``scene_<variant>.xml``: includes the robot, adds floor, lights, sky and cameras."""
    zf = float(robot.params.p0[2]) - 0.25
    return f"""<mujoco model="delta3p2us_{variant}_scene">
  <!-- GENERATED by tools/gen_model.py from params.toml: do not edit by hand. -->
  <include file="delta_{variant}.xml"/>
  <statistic center="0 0 {_num(zf / 2 + 0.05)}" extent="0.8"/>
  <visual>
    <headlight diffuse="0.5 0.5 0.5" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-25" offwidth="1920" offheight="1080"/>
    <quality shadowsize="1024" offsamples="0"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.85 0.88 0.92" rgb2="0.55 0.60 0.68" width="256" height="256"/>
    <texture type="2d" name="grid" builtin="checker" mark="edge" rgb1="0.30 0.33 0.36" rgb2="0.26 0.29 0.32" markrgb="0.6 0.6 0.6" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.05"/>
  </asset>
  <worldbody>
    <light name="key" pos="0.6 -0.8 1.2" dir="-0.5 0.6 -1" directional="true" castshadow="true"/>
    <geom name="floor" type="plane" size="1 1 0.05" pos="0 0 {_num(zf)}" material="floor" group="0"/>
    <camera name="iso" pos="0.75 -0.75 0.25" xyaxes="0.707 0.707 0 -0.3 0.3 0.905"/>
    <camera name="front" pos="0 -1.0 -0.2" xyaxes="1 0 0 0 0.2 1"/>
    <camera name="top" pos="0 0 0.5" xyaxes="1 0 0 0 1 0"/>
  </worldbody>
</mujoco>
"""


def generate(out_dir: Path = MODEL_DIR, params_file: Path = PARAMS_FILE) -> dict[Path, bytes]:
    """All generated files (path -> bytes) for the parameter file; written by `write`."""
    robot = DeltaRobot.from_file(params_file)
    files: dict[Path, bytes] = {}
    for name, data in build_meshes(robot).items():
        files[out_dir / "assets" / f"{name}.stl"] = data
    for v in VARIANTS:
        files[out_dir / f"delta_{v}.xml"] = build_robot_xml(robot, v).encode()
        files[out_dir / f"scene_{v}.xml"] = build_scene_xml(robot, v).encode()
    return files


def write(files: dict[Path, bytes]) -> None:
    for path, data in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)


def stale_files(out_dir: Path = MODEL_DIR) -> list[Path]:
    """Generated files that differ from what the parameter file produces now."""
    return [p for p, data in generate(out_dir).items() if not p.exists() or p.read_bytes() != data]


_MODELS: Memo[mujoco.MjModel] = Memo(maxsize=8)  # per process, see build_model


def build_model(variant: str, params: PlantParams | None = None) -> mujoco.MjModel:
    """The MjModel of plant ``variant`` with the plant parameters ``params`` (default: the nominal
    ones, i.e. the shipped ``scene_<variant>.xml``), with the invweight scaling of `INVWEIGHT_SCALE`.

    Parameters that differ from the nominal ones give an MJCF generated into a temporary folder
    (meshes from the shipped model folder).  Models are cached per process (the last few
    variants/parameters): the same MjModel object is returned again, so do not modify it.
    """
    if variant not in VARIANTS:
        raise ValueError(f"unknown plant variant {variant!r}; expected one of {VARIANTS}")
    params = params or PlantParams.nominal()
    return _MODELS.get_or_make((variant, tuple(params.as_dict().values())), lambda: _make_model(variant, params))


def _make_model(variant: str, params: PlantParams) -> mujoco.MjModel:
    """`build_model`'s model, made anew."""
    if not params.changed():
        model = mujoco.MjModel.from_xml_path(str(model_path(variant)))
    else:
        robot = DeltaRobot(params.robot_params(load_params(PARAMS_FILE)))
        with tempfile.TemporaryDirectory(prefix="deltaftc-plant-") as tmp:
            d = Path(tmp)
            (d / f"delta_{variant}.xml").write_text(build_robot_xml(robot, variant, meshdir=str(MODEL_DIR / "assets")))
            (d / f"scene_{variant}.xml").write_text(build_scene_xml(robot, variant))
            model = mujoco.MjModel.from_xml_path(str(d / f"scene_{variant}.xml"))
    model.body_invweight0[:] *= INVWEIGHT_SCALE  # stiffer loop closure, see INVWEIGHT_SCALE
    return model
