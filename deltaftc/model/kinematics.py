"""The analytical model's inverse kinematics and inverse dynamics, vectorised over N points.

The same formulas as `deltaftc.model.robot.DeltaRobot` (working branch of the IK, M, C, G of the
reduced Lagrangian model), evaluated on arrays (N, 3) at once for the dense checks of a
trajectory and the workspace slices of the plots.
"""

from __future__ import annotations

import math

import numpy as np

from deltaftc.errors import WorkspaceError
from deltaftc.model.robot import DeltaRobot


def batch_kinematics(robot: DeltaRobot, p: np.ndarray) -> dict[str, np.ndarray]:
    """Vectorised IK of robot.py for points (N,3): q (NaN where unreachable), rod vectors s, s.n."""
    P = robot.params
    d0 = P.r * robot.u - robot.A  # (r - R) u_i
    d = p[:, None, :] + d0[None, :, :]
    dn = np.einsum("kij,ij->ki", d, robot.n)
    disc = dn * dn - np.einsum("kij,kij->ki", d, d) + P.l**2
    ok = np.all(disc >= 0, axis=1) & np.all(np.isfinite(disc), axis=1)
    q = -dn - np.sqrt(np.where(disc >= 0, disc, np.nan))
    s = d + q[:, :, None] * robot.n[None, :, :]
    sn = np.einsum("kij,ij->ki", s, robot.n)
    return {"q": q, "s": s, "sn": sn, "reach": ok}


def batch_workspace(robot: DeltaRobot, p: np.ndarray, cond_max: float) -> tuple[np.ndarray, dict]:
    """Vectorised `robot.workspace_violation(p) is None` for points (N,3); also returns the kinematics."""
    kin = batch_kinematics(robot, p)
    P = robot.params
    ok = kin["reach"].copy()
    q = np.where(ok[:, None], kin["q"], 0.0)
    ok &= np.all((q >= P.q_min) & (q <= P.q_max), axis=1)
    s = np.where(ok[:, None, None], kin["s"], np.eye(3)[None])
    cp = np.linalg.cond(s / P.l)
    adq = np.abs(np.where(ok[:, None], kin["sn"], 1.0)) / P.l
    cq = np.where(adq.min(axis=1) > 0, adq.max(axis=1) / np.maximum(adq.min(axis=1), 1e-300), np.inf)
    cond = np.maximum(cp, cq)
    kin["cond"] = np.where(ok, cond, np.inf)
    ok &= (cp <= cond_max) & (cq <= cond_max)
    return ok, kin


def batch_jacobian(kin: dict[str, np.ndarray]) -> np.ndarray:
    """J (N, 3, 3) with pdot = J qdot at the points of `batch_kinematics`: J = -J_p^{-1} diag(s.n) (eq 11)."""
    return -np.linalg.solve(kin["s"], kin["sn"][:, :, None] * np.eye(3)[None])


def _rows_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products over the last axis of `a` (..., 3, 3) with `b` (broadcast), through
    the same 3-term einsum kernel as robot.py's per-point ``einsum("ij,ij->i")`` (bit-identical)."""
    a2 = np.ascontiguousarray(a).reshape(-1, 3)
    b2 = np.broadcast_to(b, a.shape).reshape(-1, 3)
    return np.einsum("ij,ij->i", a2, b2).reshape(a.shape[:-1])


def _diag(v: np.ndarray) -> np.ndarray:
    """diag(v_k) for rows v (N, 3): (N, 3, 3)."""
    out = np.zeros(v.shape + (3,))
    out[:, [0, 1, 2], [0, 1, 2]] = v
    return out


def _ik(robot: DeltaRobot, p: np.ndarray) -> np.ndarray:
    """q = IK(p) for samples (N, 3), NaN where a limb cannot reach (eqs 8, 13): robot.py's
    `inverse_kinematics` operation for operation."""
    n = robot.n
    d = p[:, None, :] + robot._d0[None]  # s_i = d_i + q_i n_i
    dn = _rows_dot(d, n)
    disc = dn * dn - _rows_dot(d, d) + robot.params.l**2
    return -dn - np.sqrt(np.where(disc >= 0, disc, np.nan))


def _motion(
    robot: DeltaRobot, p: np.ndarray, q: np.ndarray, pd: np.ndarray, pdd: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(J, Jdot, qd, qdd) at reachable samples: qd = J^-1 pd (eq 11), qdd = J^-1 (pdd - Jdot qd)
    (eq 16) -- robot.py's `jacobian` and `jacobian_dot` operation for operation."""
    n = robot.n
    s = p[:, None, :] + robot._d0[None] + q[:, :, None] * n[None]  # rod vectors, rows of J_p
    J = -np.linalg.solve(s, _diag(_rows_dot(s, n)))
    qd = np.linalg.solve(J, pd[:, :, None])[:, :, 0]
    sd = np.matmul(J, qd[:, :, None])[:, None, :, 0] + qd[:, :, None] * n[None]
    Jd = -np.linalg.solve(s, np.matmul(sd, J) + _diag(_rows_dot(sd, n)))
    qdd = np.linalg.solve(J, (pdd - np.matmul(Jd, qd[:, :, None])[:, :, 0])[:, :, None])[:, :, 0]
    return J, Jd, qd, qdd


def joint_reference(
    robot: DeltaRobot, p: np.ndarray, pd: np.ndarray, pdd: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, qd, qdd) for task-space samples (N, 3): q = IK(p), qd = J^-1 pd, qdd = J^-1 (pdd - Jdot qd)
    -- robot.py's `inverse_kinematics`, `jacobian` and `jacobian_dot` operation for operation on all
    samples at once, so the numbers are the per-point ones bit for bit (tested).  The samples must
    be reachable (`batch_workspace`)."""
    q = _ik(robot, p)
    _J, _Jd, qd, qdd = _motion(robot, p, q, pd, pdd)
    return q, qd, qdd


def reachable(robot: DeltaRobot, points: np.ndarray, cond_max: float = 20.0) -> np.ndarray:
    """Boolean mask of points (N,3) that are usable poses (same test as robot.workspace_violation)."""
    return batch_workspace(robot, np.atleast_2d(np.asarray(points, float)), cond_max)[0]


def inverse_dynamics(
    robot: DeltaRobot, p: np.ndarray, pd: np.ndarray, pdd: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Slider forces along Cartesian trajectories, vectorised over N samples (arrays (N,3)).

    q = IK(p), qd = J^{-1} pd, qdd = J^{-1}(pdd - Jdot qd) (`joint_reference`'s), tau = M(q) qdd +
    C(q,qd) qd + G(q) with the analytical model of robot.py (M = m_q I + m_p J^T J, C = m_p J^T Jdot,
    G = -m_q g sin(beta) 1 + m_p g J^T e_z).  Returns (tau, q, qd, qdd).
    """
    P = robot.params
    q = _ik(robot, p)
    reach = np.all(np.isfinite(q), axis=1)
    if not np.all(reach):
        k = int(np.argmin(reach))
        raise WorkspaceError(robot.workspace_violation(p[k]) or f"point {p[k]} is unreachable")
    J, Jd, qd, qdd = _motion(robot, p, q, pd, pdd)
    eye = np.eye(3)[None]
    JT = np.swapaxes(J, 1, 2)
    M = P.m_q * eye + P.m_p * JT @ J
    C = P.m_p * JT @ Jd
    G = -P.m_q * P.g * math.sin(P.beta) + P.m_p * P.g * J[:, 2, :]
    tau = (M @ qdd[:, :, None])[:, :, 0] + (C @ qd[:, :, None])[:, :, 0] + G
    return tau, q, qd, qdd
