"""Desired trajectory (paper §7, eqs 59-61): accuracy points P_i at T_i -> clamped cubic
splines x_d(t), y_d(t), z_d(t) (zero velocity at both ends) -> joint space through the
inverse kinematics, J and Jdot (qd_d = J^-1 pd_d, qdd_d = J^-1 (pdd_d - Jdot qd_d)).

Every control-rate sample is checked against the workspace, the slider range and a
singularity bound; a violation names the time and the point.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from deltaftc.errors import WorkspaceError
from deltaftc.memo import Identity, Memo
from deltaftc.model.kinematics import batch_workspace, joint_reference
from deltaftc.model.robot import DeltaRobot


@dataclass(frozen=True)
class Reference:
    """Desired motion sampled on the control grid: arrays of shape (n, 3)."""

    t: np.ndarray
    p: np.ndarray
    pd: np.ndarray
    pdd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


class Trajectory:
    """Clamped cubic splines through the accuracy points (eq 60): x_d(t), y_d(t), z_d(t).

    Zero velocity at both ends; before ``times[0]`` and after ``times[-1]`` the reference holds
    the first/last point at rest (no spline extrapolation).
    """

    def __init__(self, times: np.ndarray, points: np.ndarray):
        times = np.asarray(times, float)
        points = np.asarray(points, float)
        if times.ndim != 1 or points.ndim != 2 or points.shape[1] != 3 or len(times) != len(points) or len(times) < 2:
            raise ValueError("need n >= 2 accuracy points of shape (n, 3) with n times")
        if np.any(np.diff(times) <= 0):
            raise ValueError("accuracy-point times must increase strictly")
        self.times, self.points = times, points
        self.spline = CubicSpline(times, points, bc_type="clamped", axis=0)  # eq 60
        self._d1, self._d2 = self.spline.derivative(1), self.spline.derivative(2)

    @property
    def t0(self) -> float:
        """Time of the first accuracy point, s."""
        return float(self.times[0])

    @property
    def tf(self) -> float:
        """Time of the last accuracy point, s."""
        return float(self.times[-1])

    def _clamp(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, float)
        tc = np.clip(t, self.times[0], self.times[-1])
        inside = ((t >= self.times[0]) & (t <= self.times[-1]))[..., None]
        return tc, inside

    def position(self, t: np.ndarray) -> np.ndarray:
        """p_d at times t, shape t.shape + (3,)."""
        return self.spline(self._clamp(t)[0])

    def velocity(self, t: np.ndarray) -> np.ndarray:
        """pdot_d at times t (zero outside the spline's interval)."""
        tc, inside = self._clamp(t)
        return self._d1(tc) * inside

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        """pddot_d at times t (zero outside the spline's interval)."""
        tc, inside = self._clamp(t)
        return self._d2(tc) * inside

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p, pd, pdd) at times t (clamped to the spline's interval: rest before and after)."""
        tc, inside = self._clamp(t)
        return self.spline(tc), self._d1(tc) * inside, self._d2(tc) * inside

    def reference(self, robot: DeltaRobot, t: np.ndarray, cond_max: float = 20.0) -> Reference:
        """Joint-space reference on the grid t, checking every sample."""
        p, pd, pdd = self.sample(t)
        clear = _clearly_inside(robot, p, cond_max)
        for k in np.flatnonzero(~clear):  # the exact check (and its message) where the vectorised one has no margin
            why = robot.workspace_violation(p[k], cond_max)
            if why is not None:
                raise WorkspaceError(f"desired trajectory at t={t[k]:.3f} s: {why}")
        q, qd, qdd = joint_reference(robot, p, pd, pdd)
        return Reference(np.asarray(t, float), p, pd, pdd, q, qd, qdd)


def _clearly_inside(robot: DeltaRobot, p: np.ndarray, cond_max: float) -> np.ndarray:
    """Samples the vectorised workspace test passes with a margin (1 % on the condition numbers,
    1 um on the slider range): `robot.workspace_violation` cannot reject them, so the exact
    per-sample check (and its message) is only run on the others."""
    ok, kin = batch_workspace(robot, np.asarray(p, float), 0.99 * cond_max)
    P = robot.params
    q = np.where(ok[:, None], kin["q"], 0.0)
    return ok & np.all((q >= P.q_min + 1e-6) & (q <= P.q_max - 1e-6), axis=1)


def scenario_reference(scenario: Any, robot: DeltaRobot) -> Reference:
    """The reference of a scenario on its control grid t_k = k dt_control, k < duration / dt_control
    (the grid every episode of the scenario runs on)."""
    n = int(round(scenario.duration / scenario.dt_control))
    t = np.arange(n) * scenario.dt_control
    return Trajectory(scenario.traj_times, scenario.traj_points).reference(robot, t)


_REFERENCES: Memo[Reference] = Memo(maxsize=8)  # per process: the episodes of one trajectory share its reference


def shared_reference(scenario: Any, robot: DeltaRobot) -> Reference:
    """`scenario_reference`, made once per process for each trajectory (times, points), duration,
    control period and robot (held weakly) and shared by every caller: do not modify it."""
    key = (
        Identity(robot),
        json.dumps(
            [scenario.traj_times.tolist(), scenario.traj_points.tolist(), scenario.duration, scenario.dt_control]
        ),
    )
    return _REFERENCES.get_or_make(key, lambda: scenario_reference(scenario, robot))
