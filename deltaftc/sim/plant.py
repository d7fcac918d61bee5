"""The MuJoCo plant: named accessors over `MjModel`/`MjData` (in the spirit of dm_control's physics).

The plant is the truth.  Controllers and observers never touch this object; the episode
loop reads encoder *sensors* from it and writes actuator forces into it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from deltaftc._jit import jitable
from deltaftc.errors import WorkspaceError
from deltaftc.memo import Identity, Memo
from deltaftc.model.robot import DeltaRobot
from deltaftc.sim.mjcf import INVWEIGHT_SCALE, VARIANTS, model_path

# Largest Newton update (rad or m per coordinate) in `Plant.set_state`; undamped steps from the
# home pose failed on ~3 % of workspace points or converged to another assembly mode.
_MAX_NEWTON_STEP = 0.5
# Loop closures already solved (`Plant.set_state`): the episodes of a campaign or a study start the
# same model at the same state, once per controller.  Keyed by the model's identity (held weakly:
# a new model at a dead one's id is a miss), the parameters the solve reads and the seed state; the
# closed (qpos, qvel) and the residual are kept.
_CLOSED: Memo[tuple[np.ndarray, np.ndarray, float]] = Memo(maxsize=8)


def _kinematics_bytes(m: mujoco.MjModel) -> bytes:
    """What a loop closure reads from the model, bit for bit (in the cache key: a model edited in
    place solves again): the kinematic tree and sites, and the mass properties that place the
    centres of mass the site Jacobians are taken about (`mj_comPos`)."""
    arrays = (m.qpos0, m.body_pos, m.body_quat, m.jnt_pos, m.jnt_axis, m.site_pos, m.site_quat,
              m.body_mass, m.body_ipos, m.body_iquat, m.body_subtreemass)  # fmt: skip
    return b"".join(a.tobytes() for a in arrays)


@jitable
def loop_violation(site_xpos, ia, ib) -> float:  # arrays
    """Largest distance between the two sites of a loop-closing connect (m)."""
    worst = 0.0
    for k in range(len(ia)):
        a, b = ia[k], ib[k]
        dx, dy, dz = (
            site_xpos[a, 0] - site_xpos[b, 0],
            site_xpos[a, 1] - site_xpos[b, 1],
            site_xpos[a, 2] - site_xpos[b, 2],
        )
        v = math.sqrt(dx * dx + dy * dy + dz * dz)
        if v != v:  # NaN propagates, as np.max does
            return v
        if v > worst:
            worst = v
    return worst


@jitable
def tilt_angle(q0, qpos, adr: int) -> float:  # arrays
    """Rotation angle (rad) of the quaternion qpos[adr:adr+4] from q0: the relative rotation
    q0^-1 q (MuJoCo's mju_mulQuat order), angle 2 atan2(|v|, |w|), accurate for tiny tilts."""
    aw, ax, ay, az = q0[0], -q0[1], -q0[2], -q0[3]
    bw, bx, by, bz = qpos[adr], qpos[adr + 1], qpos[adr + 2], qpos[adr + 3]
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    return 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w))


def load_model(variant: str = "ideal", model_dir: str | Path | None = None) -> mujoco.MjModel:
    """Load ``scene_<variant>.xml`` (from the shipped model directory, or ``model_dir`` holding files
    written by ``mjcf.generate``) with the invweight scaling the plant relies on (mjcf.INVWEIGHT_SCALE)."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown plant variant {variant!r}; expected one of {VARIANTS}")
    path = model_path(variant) if model_dir is None else Path(model_dir) / f"scene_{variant}.xml"
    model = mujoco.MjModel.from_xml_path(str(path))
    model.body_invweight0[:] *= INVWEIGHT_SCALE  # stiffer loop closure, see mjcf.INVWEIGHT_SCALE
    return model


@dataclass(frozen=True)
class PlantHealth:
    """Integrity of the simulated mechanism at one instant."""

    constraint_violation_m: float  # max distance between the two sites of any loop-closing connect
    tilt_rad: float  # rotation angle of the platform from its initial orientation
    warnings: int  # MuJoCo warnings raised so far


class PlantLayout(NamedTuple):
    """Addresses into a plant's MjData arrays (`Plant.layout`), as the compiled engine reads them."""

    slider_qpos: np.ndarray  # qpos address of each slider joint
    slider_dof: np.ndarray  # dof address of each slider joint
    encoder_adr: np.ndarray  # sensordata address of each encoder
    platform_body: int  # body id of the platform (xpos row)
    platform_dof: int  # first dof of the platform's free joint
    quat_adr: int  # qpos address of the platform's orientation quaternion
    substeps: int  # MuJoCo steps per control period
    loop_site_a: np.ndarray  # first site of each loop-closing connect
    loop_site_b: np.ndarray  # second site
    quat0: np.ndarray  # the platform's initial orientation (tilt reference)
    lock_stiffness: np.ndarray  # N/m, per slider: the lock's k (`lock_gains`)
    lock_damping: np.ndarray  # N s/m, per slider: the lock's b


@jitable
def lock_force(q: float, qd: float, held: float, k: float, b: float) -> float:
    """The force (N) a slider lock applies: a stiff spring-damper to the held position."""
    return -k * (q - held) - b * qd


@jitable
def apply_locks(qpos, qvel, qfrc, sq, sd, base, held, k, b) -> None:
    """Before one MuJoCo step: on each locked slider (held not NaN), the generalized force is the
    period's extra force `base` plus the lock's force at the current state (free sliders: untouched)."""
    for i in range(3):
        if not math.isnan(held[i]):
            qfrc[sd[i]] = base[i] + lock_force(qpos[sq[i]], qvel[sd[i]], held[i], k[i], b[i])


def lock_gains(model: mujoco.MjModel, slider_dof: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The slider lock's stiffness k = m / h^2 and damping b = m / h per slider (h: the MuJoCo
    timestep, m: the slider joint's own inertia `dof_M0`): a dead-beat discrete spring-damper on
    the slider's mass, stable at the step and holding 0.1 mm against several hundred N."""
    h = float(model.opt.timestep)
    m = np.asarray(model.dof_M0[slider_dof], float)
    return m / h**2, m / h


class Plant:
    """One MuJoCo delta plant (variant ``ideal`` or ``realistic``).

    Parameters
    ----------
    variant: ``"ideal"`` or ``"realistic"``.
    substeps: MuJoCo steps per call of :meth:`step` (the control period is ``substeps * timestep``).
    """

    def __init__(self, variant: str = "ideal", substeps: int = 2, model: mujoco.MjModel | None = None):
        if variant not in VARIANTS:
            raise ValueError(f"unknown plant variant {variant!r}; expected one of {VARIANTS}")
        self.variant = variant
        if model is None:
            model = load_model(variant)
        self.model = model
        self.data = mujoco.MjData(self.model)
        self.substeps = int(substeps)
        m = self.model
        jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"q{k}") for k in (1, 2, 3)]
        self.slider_qpos = np.array([m.jnt_qposadr[j] for j in jid])
        self.slider_dof = np.array([m.jnt_dofadr[j] for j in jid])
        self.other_dof = np.array([i for i in range(m.nv) if i not in set(self.slider_dof)])
        pj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "platform")
        self.platform_qpos = int(m.jnt_qposadr[pj])
        self.platform_dof = int(m.jnt_dofadr[pj])
        self.platform_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "platform")
        self.ee_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ee")
        self.loops = []
        for k in (1, 2, 3):
            for s in "ab":
                a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"rod{k}{s}_end")
                b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"plat{k}{s}")
                self.loops.append((a, b))
        self.loop_site_a = np.array([a for a, _ in self.loops], np.int64)  # the two sites of each loop closure
        self.loop_site_b = np.array([b for _, b in self.loops], np.int64)
        adr = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SENSOR, i): m.sensor_adr[i] for i in range(m.nsensor)}
        self.encoder_adr = np.array([adr[f"enc{k}"] for k in (1, 2, 3)])
        self.platform_pos_adr = int(adr["platform_pos"])
        self.platform_quat0 = self.data.qpos[self.platform_qpos + 3 : self.platform_qpos + 7].copy()  # tilt reference
        mujoco.mj_forward(self.model, self.data)

    # -- named accessors (truth) --------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def dt(self) -> float:
        """Control period: MuJoCo steps per call times the timestep."""
        return self.substeps * float(self.model.opt.timestep)

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos[self.slider_qpos].copy()

    @property
    def qd(self) -> np.ndarray:
        return self.data.qvel[self.slider_dof].copy()

    @property
    def qdd(self) -> np.ndarray:
        return self.data.qacc[self.slider_dof].copy()

    @property
    def platform_pos(self) -> np.ndarray:
        return self.data.xpos[self.platform_body].copy()

    @property
    def platform_vel(self) -> np.ndarray:
        return self.data.qvel[self.platform_dof : self.platform_dof + 3].copy()

    def encoders(self) -> np.ndarray:
        """Noise-free encoder readings (MuJoCo `jointpos` sensors); noise is added by the sensor model."""
        return self.data.sensordata[self.encoder_adr].copy()

    def platform_sensor(self) -> np.ndarray:
        return self.data.sensordata[self.platform_pos_adr : self.platform_pos_adr + 3].copy()

    def health(self) -> PlantHealth:
        d = self.data
        viol = loop_violation(d.site_xpos, self.loop_site_a, self.loop_site_b)
        tilt = tilt_angle(self.platform_quat0, d.qpos, self.platform_qpos + 3)
        nwarn = int(d.warning.number.sum())
        return PlantHealth(viol, tilt, nwarn)

    def addresses(self) -> tuple[int, int]:
        """Addresses of the MjModel and MjData structs (for compiled code calling MuJoCo's C functions)."""
        return self.model._address, self.data._address

    def layout(self) -> PlantLayout:
        """Where the compiled engine reads and writes this plant's MjData arrays."""
        i = lambda a: np.ascontiguousarray(a, np.int64)  # noqa: E731
        return PlantLayout(
            i(self.slider_qpos), i(self.slider_dof), i(self.encoder_adr), int(self.platform_body),
            int(self.platform_dof), int(self.platform_qpos + 3), int(self.substeps), i(self.loop_site_a),
            i(self.loop_site_b), self.platform_quat0.copy(), *lock_gains(self.model, self.slider_dof),
        )  # fmt: skip

    # -- stepping --------------------------------------------------------------------------
    def step(self, ctrl: np.ndarray, joint_force: np.ndarray | None = None, held: np.ndarray | None = None) -> None:
        """Advance one control period with motor commands ``ctrl`` (N, clamped by ctrlrange ±100 N)
        and extra generalized forces on the sliders (actuator fault + disturbance), held over the
        period; `held`: the positions locked sliders hold (NaN: free; `apply_locks` at every step)."""
        d = self.data
        d.ctrl[:] = ctrl
        if joint_force is not None:
            d.qfrc_applied[self.slider_dof] = joint_force
        locks = held is not None and not np.isnan(held).all()
        if locks:
            lay = self.layout()
            base = np.zeros(3) if joint_force is None else np.asarray(joint_force, float)
        # mj_step2 then mj_step1: the position/velocity stage (and so the sensors) is always
        # evaluated at the state the step ends in, so readings are not one timestep stale.
        m = self.model
        for _ in range(self.substeps):
            if locks:
                apply_locks(d.qpos, d.qvel, d.qfrc_applied, lay.slider_qpos, lay.slider_dof, base, held,
                            lay.lock_stiffness, lay.lock_damping)  # fmt: skip
            mujoco.mj_step2(m, d)
            mujoco.mj_step1(m, d)

    # -- state assignment ------------------------------------------------------------------
    def _loop_residual(self) -> tuple[np.ndarray, np.ndarray]:
        """Stacked loop-closure residuals (18,) and their Jacobian (18, nv) at the current qpos."""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        res = np.empty(3 * len(self.loops))
        jac = np.empty((3 * len(self.loops), m.nv))
        ja = np.empty((3, m.nv))
        jb = np.empty((3, m.nv))
        for k, (a, b) in enumerate(self.loops):
            res[3 * k : 3 * k + 3] = d.site_xpos[a] - d.site_xpos[b]
            mujoco.mj_jacSite(m, d, ja, None, a)
            mujoco.mj_jacSite(m, d, jb, None, b)
            jac[3 * k : 3 * k + 3] = ja - jb
        return res, jac

    def set_state(self, q: np.ndarray, qd: np.ndarray | None = None, robot: DeltaRobot | None = None) -> float:
        """Put the mechanism at slider positions q and velocities qd, closing the loops with
        MuJoCo's own kinematics (Newton on the connect residuals).  Returns the residual (m).

        The platform is seeded at the analytic FK solution when `robot` is given, otherwise at
        its current position; MuJoCo's loop closure then decides where it really is.
        """
        m, d = self.model, self.data
        q = np.asarray(q, float)
        mujoco.mj_resetData(m, d)
        d.qpos[self.slider_qpos] = q
        if robot is not None:
            d.qpos[self.platform_qpos : self.platform_qpos + 3] = robot.forward_kinematics(q)
        key = (
            Identity(m),
            _kinematics_bytes(m) + d.qpos.tobytes(),
            b"" if qd is None else np.asarray(qd, float).tobytes(),
        )
        hit = _CLOSED.get(key)
        if hit is not None:  # solved before: the same state, without the Newton loop
            d.qpos[:], d.qvel[:] = hit[0], hit[1]
            mujoco.mj_forward(m, d)
            return hit[2]
        res_norm = self._close_loops(q, qd)
        _CLOSED.put(key, (d.qpos.copy(), d.qvel.copy(), res_norm))
        return res_norm

    def _close_loops(self, q: np.ndarray, qd: np.ndarray | None) -> float:
        """`set_state`'s Newton loop from the seeded qpos; leaves the closed state, forwarded."""
        m, d = self.model, self.data
        dq = np.zeros(m.nv)
        res_norm = np.inf
        for _ in range(50):
            res, jac = self._loop_residual()
            res_norm = float(np.max(np.abs(res)))
            if res_norm < 1e-13:
                break
            step, *_ = np.linalg.lstsq(jac[:, self.other_dof], -res, rcond=None)
            big = float(np.max(np.abs(step)))
            if big > _MAX_NEWTON_STEP:  # damped: full steps from home diverge or flip the assembly
                step *= _MAX_NEWTON_STEP / big
            dq[:] = 0.0
            dq[self.other_dof] = step
            mujoco.mj_integratePos(m, d.qpos, dq, 1.0)
        if res_norm > 1e-9:
            raise WorkspaceError(f"MuJoCo loop closure failed at q={q} (residual {res_norm:.2e} m)")
        d.qvel[:] = 0.0
        if qd is not None:
            qd = np.asarray(qd, float)
            _, jac = self._loop_residual()
            v, *_ = np.linalg.lstsq(jac[:, self.other_dof], -jac[:, self.slider_dof] @ qd, rcond=None)
            d.qvel[self.slider_dof] = qd
            d.qvel[self.other_dof] = v
        d.ctrl[:] = 0.0
        d.qfrc_applied[:] = 0.0
        mujoco.mj_forward(m, d)
        return res_norm

    def accel_for(self, tau: np.ndarray) -> np.ndarray:
        """MuJoCo's slider accelerations for motor forces tau at the current state (no stepping)."""
        self.data.ctrl[:] = tau
        mujoco.mj_forward(self.model, self.data)
        return self.qdd
