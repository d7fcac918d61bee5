"""Feasibility of a planned trajectory: a dense check of the clamped spline against the usable
workspace, the working plane, the obstacles' safety margin and the actuator force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deltaftc.errors import PlanningError, WorkspaceError
from deltaftc.model.kinematics import batch_workspace, inverse_dynamics
from deltaftc.model.robot import DeltaRobot
from deltaftc.scenario.obstacles import Obstacle, clearance
from deltaftc.scenario.trajectory import Trajectory

FORCE_LIMIT = 100.0  # N, actuator saturation (the MJCF motors' ctrlrange is +-100 N)
CLEARANCE_TOL = 1e-9  # m, floating-point slack of the clearance check


@dataclass
class FeasibilityReport:
    """Result of `check_feasibility` on ``n_samples`` times of the spline (all limits held)."""

    n_samples: int
    t_span: tuple[float, float]
    margin: float
    min_clearance: float  # m, to the nearest (ungrown) obstacle; inf without obstacles
    min_clearance_time: float
    min_clearance_point: np.ndarray
    max_force: float  # N, max |tau_i| by inverse dynamics
    max_force_time: float
    force_allowed: float  # N, force_limit * (1 - headroom)
    force_limit: float  # N, the actuator saturation
    max_cond: float  # max of cond J_p, cond J_q
    cond_max: float
    q_range: tuple[float, float]  # min and max slider position, m
    max_speed: float  # m/s
    max_accel: float  # m/s^2
    spline_length: float  # m, length of the sampled spline

    def to_dict(self) -> dict:
        return {
            "n_samples": self.n_samples,
            "t_span": list(self.t_span),
            "margin": self.margin,
            "min_clearance": self.min_clearance if math.isfinite(self.min_clearance) else None,
            "min_clearance_time": self.min_clearance_time,
            "min_clearance_point": self.min_clearance_point.tolist(),
            "max_force": self.max_force,
            "max_force_time": self.max_force_time,
            "force_allowed": self.force_allowed,
            "force_limit": self.force_limit,
            "max_cond": self.max_cond,
            "cond_max": self.cond_max,
            "q_range": list(self.q_range),
            "max_speed": self.max_speed,
            "max_accel": self.max_accel,
            "spline_length": self.spline_length,
        }


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:.4f}" for x in np.asarray(v, float).ravel()) + ")"


def check_feasibility(
    times: np.ndarray,
    points: np.ndarray,
    robot: DeltaRobot,
    obstacles: list[Obstacle],
    margin: float,
    z0: float,
    cond_max: float = 20.0,
    force_headroom: float = 0.1,
    n_samples: int = 10000,
    force_limit: float = FORCE_LIMIT,
) -> FeasibilityReport:
    """Check the clamped spline through (times, points) on ``n_samples`` equally spaced times.

    Every sample must be a usable pose (reachable, sliders in [q_min, q_max], cond J_p and
    cond J_q <= cond_max: WorkspaceError), lie in the plane z = z0 and keep a clearance >= margin
    from every obstacle (PlanningError), and need slider forces |tau_i| <= force_limit (1 - headroom)
    by inverse dynamics of the analytical model (PlanningError).  Messages name the time, point
    and limit.
    """
    if not 0.0 <= force_headroom < 1.0:
        raise PlanningError(f"force_headroom must be in [0, 1), got {force_headroom!r}")
    traj = Trajectory(times, points)
    t = np.linspace(traj.t0, traj.tf, int(n_samples))
    p, pd, pdd = traj.sample(t)

    ok, kin = batch_workspace(robot, p, cond_max)
    if not np.all(ok):
        k = int(np.argmin(ok))
        why = robot.workspace_violation(p[k], cond_max) or f"point {_fmt(p[k])} m fails the workspace test"
        raise WorkspaceError(f"trajectory leaves the usable workspace at t={t[k]:.3f} s: {why}")
    dz = np.abs(p[:, 2] - z0)
    if dz.max() > 1e-9:
        k = int(np.argmax(dz))
        raise PlanningError(f"trajectory leaves the working plane z0={z0} m at t={t[k]:.3f} s: point {_fmt(p[k])} m")

    cl = clearance(p[:, :2], list(obstacles))
    if cl.shape[1]:
        kmin, jmin = np.unravel_index(int(np.argmin(cl)), cl.shape)
        min_cl = float(cl[kmin, jmin])
        if min_cl < margin - CLEARANCE_TOL:
            raise PlanningError(
                f"trajectory violates the safety margin at t={t[kmin]:.3f} s: point {_fmt(p[kmin])} m is "
                f"{min_cl * 1e3:.3f} mm from obstacle {jmin + 1} ({obstacles[jmin].describe()}), "
                f"below the margin {margin * 1e3:.3f} mm"
            )
    else:
        kmin, min_cl = 0, math.inf

    tau, q, _, _ = inverse_dynamics(robot, p, pd, pdd)
    _crosscheck(robot, p, pd, pdd, tau, [int(np.argmax(np.abs(tau).max(axis=1))), 0, len(t) // 2, len(t) - 1])
    allowed = force_limit * (1.0 - force_headroom)
    ft = np.abs(tau).max(axis=1)
    kf = int(np.argmax(ft))
    if ft[kf] > allowed:
        i = int(np.argmax(np.abs(tau[kf])))
        raise PlanningError(
            f"trajectory needs too much actuator force at t={t[kf]:.3f} s, point {_fmt(p[kf])} m: "
            f"|tau_{i + 1}| = {ft[kf]:.2f} N > {allowed:.1f} N (saturation {force_limit:g} N with "
            f"{force_headroom:.0%} headroom); slow down (longer duration or lower v_max/a_max)"
        )
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    return FeasibilityReport(
        n_samples=len(t),
        t_span=(traj.t0, traj.tf),
        margin=float(margin),
        min_clearance=min_cl,
        min_clearance_time=float(t[kmin]),
        min_clearance_point=p[kmin].copy(),
        max_force=float(ft[kf]),
        max_force_time=float(t[kf]),
        force_allowed=allowed,
        force_limit=float(force_limit),
        max_cond=float(kin["cond"].max()),
        cond_max=float(cond_max),
        q_range=(float(q.min()), float(q.max())),
        max_speed=float(np.linalg.norm(pd, axis=1).max()),
        max_accel=float(np.linalg.norm(pdd, axis=1).max()),
        spline_length=float(seg.sum()),
    )


def _crosscheck(robot: DeltaRobot, p, pd, pdd, tau, ks: list[int]) -> None:
    """Guard the vectorised inverse dynamics against robot.py's own methods at a few samples."""
    for k in ks:
        q = robot.inverse_kinematics(p[k])
        J = robot.jacobian(q, p[k])
        qd = np.linalg.solve(J, pd[k])
        Jd = robot.jacobian_dot(q, qd, p[k])
        qdd = np.linalg.solve(J, pdd[k] - Jd @ qd)
        M, C, G = robot.dynamics(q, qd)
        ref = M @ qdd + C @ qd + G
        if not np.allclose(ref, tau[k], rtol=1e-6, atol=1e-6):
            raise RuntimeError(f"vectorised inverse dynamics disagrees with DeltaRobot.dynamics: {tau[k]} vs {ref}")
