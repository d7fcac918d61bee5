"""Plant-mismatch validation of the MuJoCo plant against the analytical model (``deltaftc validate``,
whose command line, table and files are in `deltaftc.cli.validate`; its figure in
`deltaftc.viz.figures.validation`).

For each plant variant asked for, on one deterministic sample of the workspace (``--seed``):

* kinematics -- MuJoCo's platform position (loops closed by MuJoCo's own kinematics,
  :meth:`Plant.set_state`) vs ``DeltaRobot.forward_kinematics(q)`` at every sample, and along a
  trajectory stepped under random bounded forces (gravity compensation + uniform noise);
* dynamics -- ``DeltaRobot.forward_dynamics(q, qd, tau)`` vs ``Plant.accel_for(tau)`` at the same
  state, slider speeds ``||qd|| <= 1 m/s``, forces ``|tau_i| <= 100 N``; relative error
  ``||dqdd|| / max(||qdd_mj||, 1 m/s^2)``; and a gravity check (``tau = G(q)`` at rest);
* the implied bound on the lumped model uncertainty in acceleration units
  (``uncertainty_bound`` = max over samples and channels of ``|qdd_mj - qdd_model|``, m/s^2),
  the ``f+`` the fault observer needs.

`validate` computes the results (nothing is written).  The ideal plant passes when it meets
:data:`IDEAL_TARGETS`; the realistic plant's dynamic mismatch is by design and never gates.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from deltaftc.errors import DeltaFTCError, WorkspaceError
from deltaftc.model.kinematics import batch_kinematics
from deltaftc.model.robot import DeltaRobot
from deltaftc.resources import PARAMS_FILE
from deltaftc.sim import mjcf
from deltaftc.sim.plant import Plant, load_model

PLANTS = ("ideal", "realistic")
IDEAL_TARGETS = {"kinematics_max_error_m": 1e-5, "accel_rel_error_median": 1e-3, "accel_rel_error_p95": 1e-2}
V_MAX = 1.0  # m/s, largest slider speed norm sampled
TAU_MAX = 100.0  # N, actuator force bound (the motors' ctrlrange)
NOISE = 30.0  # N, random force added to gravity compensation on the stepped trajectory
HOLD = 20  # control periods each random force is held
KD = 15.0  # N s/m, velocity damping on the stepped trajectory
LIMIT_MARGIN = 0.01  # m: reset to home when a slider comes this close to its range limit


# -- sampling -------------------------------------------------------------------------------
@dataclass
class Samples:
    p: np.ndarray  # (N, 3) platform positions in the workspace, m
    q: np.ndarray  # (N, 3) = IK(p), m
    qd: np.ndarray  # (N, 3) slider velocities, m/s
    tau: np.ndarray  # (N, 3) motor forces, N


def workspace_box(robot: DeltaRobot) -> tuple[np.ndarray, np.ndarray]:
    """An axis-aligned box containing every reachable platform position.

    Limb i can reach p only if p + r u_i lies within l of its rail segment C_i(q), q in
    [q_min, q_max]; the box is the intersection of the three segments' bounding boxes grown by l.
    """
    P = robot.params
    lo, hi = np.full(3, -np.inf), np.full(3, np.inf)
    for i in range(3):
        ends = np.array([robot.A[i] + q * robot.rail[i] - P.r * robot.u[i] for q in (P.q_min, P.q_max)])
        lo = np.maximum(lo, ends.min(axis=0) - P.l)
        hi = np.minimum(hi, ends.max(axis=0) + P.l)
    return lo, hi


def _reachable(robot: DeltaRobot, p: np.ndarray) -> np.ndarray:
    """Vectorised pre-filter for (K, 3) points: IK exists and every slider is within its range."""
    P = robot.params
    with np.errstate(invalid="ignore"):
        q = batch_kinematics(robot, p)["q"]
        return np.all((q >= P.q_min) & (q <= P.q_max), axis=1)


def sample_workspace(robot: DeltaRobot, n: int, rng: np.random.Generator) -> Samples:
    """n points uniformly distributed over the usable workspace (`DeltaRobot.in_workspace`)."""
    lo, hi = workspace_box(robot)
    pts: list[np.ndarray] = []
    tries = 0
    while len(pts) < n:
        if tries > 1000 * n + 1_000_000:
            src = robot.source or PARAMS_FILE
            raise DeltaFTCError(f"{src}: only {len(pts)} of {tries} random points lie in the usable workspace")
        batch = rng.uniform(lo, hi, size=(4096, 3))
        tries += len(batch)
        for p in batch[_reachable(robot, batch)]:
            if robot.in_workspace(p):
                pts.append(p)
                if len(pts) == n:
                    break
    p = np.array(pts)
    q = np.array([robot.inverse_kinematics(x) for x in p])
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    qd = d * (V_MAX * rng.uniform(0.0, 1.0, size=(n, 1)))
    tau = rng.uniform(-TAU_MAX, TAU_MAX, size=(n, 3))
    return Samples(p, q, qd, tau)


# -- one plant --------------------------------------------------------------------------------
def _stats(x: np.ndarray) -> dict[str, float]:
    return {"median": float(np.median(x)), "p95": float(np.percentile(x, 95)), "max": float(np.max(x))}


def validate_plant(
    robot: DeltaRobot, variant: str, s: Samples, seed: int, duration: float, model_dir: Path | None
) -> tuple[dict, np.ndarray]:
    """Metrics of one plant (the JSON entry) and the per-sample accel relative errors (for the plot)."""
    plant = Plant(variant, model=_load(variant, model_dir, robot))
    n = len(s.p)
    kin = np.empty(n)
    vel = np.empty(n)
    rel = np.empty(n)
    absmax = hold = tilt_static = 0.0
    for k in range(n):
        q, qd = s.q[k], s.qd[k]
        plant.set_state(q, qd, robot)
        p_fk = robot.forward_kinematics(q)
        kin[k] = np.linalg.norm(plant.platform_pos - p_fk)
        vel[k] = np.linalg.norm(plant.platform_vel - robot.jacobian(q, p_fk) @ qd)
        tilt_static = max(tilt_static, plant.health().tilt_rad)
        a_mj = plant.accel_for(s.tau[k])
        a_model = robot.forward_dynamics(q, qd, s.tau[k])
        err = a_mj - a_model
        rel[k] = np.linalg.norm(err) / max(float(np.linalg.norm(a_mj)), 1.0)
        absmax = max(absmax, float(np.max(np.abs(err))))
        # gravity: tau = G(q) at rest (same pose, every velocity zero) must hold the mechanism still
        plant.data.qvel[:] = 0.0
        _, _, G = robot.dynamics(q, np.zeros(3))
        hold = max(hold, float(np.max(np.abs(plant.accel_for(G)))))

    traj = _trajectory(robot, plant, seed, duration)
    kin_max = max(float(kin.max()), traj["kinematics_max_error_m"])
    out: dict = {
        "kinematics_max_error_m": kin_max,
        "accel_rel_error": _stats(rel),
        "constraint_violation_max_m": traj["constraint_violation_max_m"],
        "uncertainty_bound": absmax,
        "kinematics_static_max_error_m": float(kin.max()),
        "kinematics_trajectory_max_error_m": traj["kinematics_max_error_m"],
        "velocity_max_error_m_s": float(vel.max()),
        "gravity_hold_max_qdd": hold,
        "tilt_max_rad": max(traj["tilt_max_rad"], tilt_static),
        "mujoco_warnings": traj["warnings"],
        "samples": n,
        "trajectory": {
            "duration_s": duration,
            "steps": traj["steps"],
            "resets": traj["resets"],
            "speed_max_m_s": traj["speed_max_m_s"],
        },
        "timestep_s": float(plant.model.opt.timestep),
    }
    if variant == "ideal":
        out["targets"] = dict(IDEAL_TARGETS)
        out["passed"] = bool(
            kin_max <= IDEAL_TARGETS["kinematics_max_error_m"]
            and out["accel_rel_error"]["median"] <= IDEAL_TARGETS["accel_rel_error_median"]
            and out["accel_rel_error"]["p95"] <= IDEAL_TARGETS["accel_rel_error_p95"]
        )
    return out, rel


def _load(variant: str, model_dir: Path | None, robot: DeltaRobot) -> mujoco.MjModel:
    try:
        return load_model(variant, model_dir)
    except ValueError as exc:  # MuJoCo's compile errors
        where = robot.source or PARAMS_FILE
        raise DeltaFTCError(f"{where}: MuJoCo could not load the generated {variant} model: {exc}") from None


def _trajectory(robot: DeltaRobot, plant: Plant, seed: int, duration: float) -> dict:
    """Step the plant from home under random bounded forces: gravity compensation, light velocity
    damping (keeps ||qd|| around the 1 m/s of the dynamics samples) and uniform noise held for
    HOLD periods.  Back to home when a slider nears its range limit or the pose leaves the
    usable workspace.  Tracks |platform - FK(q)|, loop violation and tilt at every period."""
    rng = np.random.default_rng([seed, 1])
    P = robot.params
    zero = np.zeros(3)
    plant.set_state(robot.q0, zero, robot)
    steps = max(1, round(duration / plant.dt))
    kin = viol = tilt = speed = 0.0
    warnings = resets = 0
    noise = zero
    for k in range(steps + 1):
        q, qd = plant.q, plant.qd
        try:
            p_fk = robot.forward_kinematics(q)
            kin = max(kin, float(np.linalg.norm(plant.platform_pos - p_fk)))
        except WorkspaceError:
            kin, p_fk = math.inf, None
        h = plant.health()
        viol = max(viol, h.constraint_violation_m)
        tilt = max(tilt, h.tilt_rad)
        speed = max(speed, float(np.linalg.norm(qd)))
        if k == steps:
            break
        near = np.any(q < P.q_min + LIMIT_MARGIN) or np.any(q > P.q_max - LIMIT_MARGIN)
        if near or p_fk is None or (k % 5 == 0 and not robot.in_workspace(p_fk)):
            warnings += h.warnings  # set_state resets MuJoCo's warning counters
            plant.set_state(robot.q0, zero, robot)
            resets += 1
            q, qd = plant.q, plant.qd
        if k % HOLD == 0:
            noise = rng.uniform(-NOISE, NOISE, 3)
        _, _, G = robot.dynamics(q, qd)
        plant.step(np.clip(G - KD * qd + noise, -TAU_MAX, TAU_MAX))
    warnings += plant.health().warnings
    return {
        "kinematics_max_error_m": kin,
        "constraint_violation_max_m": viol,
        "tilt_max_rad": tilt,
        "warnings": warnings,
        "steps": steps,
        "resets": resets,
        "speed_max_m_s": speed,
    }


# -- entry point ------------------------------------------------------------------------------
def validate(
    plants: tuple[str, ...] = PLANTS,
    samples: int = 300,
    seed: int = 0,
    duration: float = 3.0,
    params: Path | None = None,
) -> tuple[dict, dict[str, np.ndarray], Samples]:
    """Compute the validation results (nothing is written)."""
    if params is None:
        robot = DeltaRobot.default()
        return _run(robot, plants, samples, seed, duration, None)
    robot = DeltaRobot.from_file(params)  # ConfigError names file and key / unassemblable geometry
    with tempfile.TemporaryDirectory(prefix="deltaftc-validate-") as tmp:
        try:
            mjcf.write(mjcf.generate(out_dir=Path(tmp), params_file=Path(params)))
        except WorkspaceError as exc:
            raise DeltaFTCError(f"{params}: cannot generate the MuJoCo model: {exc}") from None
        return _run(robot, plants, samples, seed, duration, Path(tmp))


def _run(
    robot: DeltaRobot, plants: tuple[str, ...], samples: int, seed: int, duration: float, model_dir: Path | None
) -> tuple[dict, dict[str, np.ndarray], Samples]:
    rng = np.random.default_rng(seed)
    s = sample_workspace(robot, samples, rng)
    results: dict = {}
    rel: dict[str, np.ndarray] = {}
    for v in plants:
        results[v], rel[v] = validate_plant(robot, v, s, seed, duration, model_dir)
    return results, rel, s
