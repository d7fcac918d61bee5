"""The planner of a scenario's ``[trajectory]`` table (paper §7, eqs 59-61).

Pipeline::

    obstacles (circles, convex polygons)  --grow by margin-->  rounded convex obstacles  (obstacles.py)
    plan_path        exact shortest path: tangent segments + boundary arcs               (shortest_path.py)
    make_trajectory  accuracy points P_i @ T_i along the path (eq 59), quintic time scaling
    Trajectory       clamped cubic splines x_d(t), y_d(t), z_d(t) = z0 through them (eq 60)  (trajectory.py)
    check_feasibility dense check of the spline: workspace, slider range, singularity distance,
                     clearance >= margin, actuator force by inverse dynamics  (feasibility.py)

A cubic spline through the accuracy points follows the arcs only approximately (the path's
curvature jumps at the tangent points), so trajectories are planned around obstacles grown by
``margin + buffer`` (``buffer`` defaults to 0.5 mm) and the spline is then checked against the
declared ``margin`` on a dense sampling.

All lengths in m, times in s, forces in N.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deltaftc.config import REQUIRED, Table, is_number, read_toml
from deltaftc.errors import ConfigError, DeltaFTCError, PlanningError
from deltaftc.model.robot import DeltaRobot
from deltaftc.resources import DEFAULT_SCENARIO, SCENARIO_DIR, scenario_path
from deltaftc.scenario.feasibility import FeasibilityReport, check_feasibility
from deltaftc.scenario.obstacles import Circle, Obstacle, Polygon, clearance
from deltaftc.scenario.shortest_path import PlannedPath, plan_path
from deltaftc.scenario.trajectory import Trajectory

__all__ = [
    "DEFAULT_BUFFER",
    "EXAMPLE_SCENARIO",
    "Plan",
    "PlanningError",
    "load_trajectory_table",
    "make_trajectory",
    "motion_time",
    "parse_obstacles",
    "plan",
    "plan_table",
    "points_from_config",
    "trajectory_from_config",
]

EXAMPLE_SCENARIO = SCENARIO_DIR / "plan_example.toml"
DEFAULT_BUFFER = 5e-4  # m, extra growth used for planning so the spline keeps >= margin


# ------------------------------------------------------------------------------------------
# accuracy points (eq 59)
# ------------------------------------------------------------------------------------------
_SIG_V = 15.0 / 8.0  # peak of d(sigma)/d(tau) for the quintic 10 t^3 - 15 t^4 + 6 t^5
_SIG_A = 10.0 / math.sqrt(3.0)  # peak of |d2(sigma)/d(tau)2|


def _sigma(tau: np.ndarray) -> np.ndarray:
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def _sigma_inv(x: float) -> float:
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _sigma(np.array(mid)) < x:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def motion_time(length: float, total_time=None, v_max=None, a_max=None) -> float:
    """Duration of the quintic time scaling s(t) = L sigma(t/T): ``total_time`` if given (checked
    against v_max/a_max when those are given too), else the shortest T meeting v_max and a_max."""
    for name, val in (("total_time", total_time), ("v_max", v_max), ("a_max", a_max)):
        if val is not None and not (math.isfinite(val) and val > 0):
            raise PlanningError(f"{name} must be a number > 0, got {val!r}")
    if total_time is None and v_max is None and a_max is None:
        raise PlanningError("give total_time, or v_max and/or a_max, to time the path")
    if total_time is not None:
        T = float(total_time)
        if v_max is not None and _SIG_V * length / T > v_max * (1 + 1e-9):
            raise PlanningError(
                f"duration {T} s is too short for v_max = {v_max} m/s: the path of {length:.4f} m "
                f"needs a peak speed of {_SIG_V * length / T:.4f} m/s (T >= {_SIG_V * length / v_max:.3f} s)"
            )
        if a_max is not None and _SIG_A * length / T**2 > a_max * (1 + 1e-9):
            raise PlanningError(
                f"duration {T} s is too short for a_max = {a_max} m/s^2: the path of {length:.4f} m "
                f"needs {_SIG_A * length / T**2:.4f} m/s^2 (T >= {math.sqrt(_SIG_A * length / a_max):.3f} s)"
            )
        return T
    T = 0.0
    if v_max is not None:
        T = max(T, _SIG_V * length / v_max)
    if a_max is not None:
        T = max(T, math.sqrt(_SIG_A * length / a_max))
    return T


def make_trajectory(
    path: PlannedPath,
    z0: float,
    total_time: float | None = None,
    v_max: float | None = None,
    a_max: float | None = None,
    n_points: int | None = None,
    t0: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Accuracy points P_i @ T_i (eq 59): times (n,) from t0 to t0 + T and points (n,3) at z = z0.

    The arc length follows the quintic time scaling s(t) = L (10 tau^3 - 15 tau^4 + 6 tau^5),
    tau = (t - t0)/T (zero velocity and acceleration at both ends); T comes from ``total_time``
    or from ``v_max``/``a_max`` (peak speed 15/8 L/T, peak acceleration 10/sqrt(3) L/T^2).
    The points are equally spaced in time, by default densely enough for the spline to follow the
    arcs (<= 3 mm apart along the path and <= 20 ms apart), with one point moved onto each tangent
    point (piece boundary).  Build x_d, y_d, z_d with `Trajectory(times, points)`.
    """
    L = path.length
    if L < 1e-9:
        raise PlanningError("start and goal coincide: nothing to plan")
    T = motion_time(L, total_time, v_max, a_max)
    if n_points is None:
        n_points = max(int(math.ceil(_SIG_V * L / 3e-3)), int(math.ceil(T / 0.02)), 8) + 1
    if n_points < 2:
        raise PlanningError(f"n_points must be >= 2, got {n_points}")
    tau = np.linspace(0.0, 1.0, int(n_points))
    dt = 1.0 / (n_points - 1)
    fixed = np.zeros(len(tau), bool)
    fixed[[0, -1]] = True
    for sb in path.breaks[1:-1]:
        tb = _sigma_inv(sb / L)
        k = int(np.argmin(np.abs(tau - tb)))
        if not fixed[k] and abs(tau[k] - tb) < 0.5 * dt and tb - tau[k - 1] > 0.25 * dt and tau[k + 1] - tb > 0.25 * dt:
            tau[k] = tb
            fixed[k] = True
    s = L * _sigma(tau)
    xy = path.point_at(s)
    points = np.column_stack([xy, np.full(len(tau), float(z0))])
    return float(t0) + T * tau, points


# ------------------------------------------------------------------------------------------
# the scenario's [trajectory] table
# ------------------------------------------------------------------------------------------
_OBSTACLE_TYPES = ("box", "circle", "cylinder", "polygon")
MAX_POINTS = 10_000  # accuracy points of a planned path


def _z_range(t: Table, z0: float) -> bool:
    """Whether an obstacle with the optional key ``z_range`` = [z_min, z_max] reaches the plane z0."""
    if "z_range" not in t:
        return True
    zr = t.numbers("z_range", 2)
    if not zr[0] < zr[1]:
        raise ConfigError(f"{t.where('z_range')} must be [z_min, z_max] with z_min < z_max, got {zr!r}")
    return zr[0] <= z0 <= zr[1]


def parse_obstacles(items: object, source: str, z0: float) -> list[Obstacle]:
    """Validate ``[[trajectory.obstacles]]`` and cut 3-D shapes with the plane z = z0."""
    if not isinstance(items, list) or not all(isinstance(it, dict) for it in items):
        raise ConfigError(f"{source}: key 'trajectory.obstacles' must be an array of tables [[trajectory.obstacles]]")
    out: list[Obstacle] = []
    for i, it in enumerate(items):
        t = Table(source, f"trajectory.obstacles[{i}]", it)
        typ = t.choice("type", _OBSTACLE_TYPES, REQUIRED)
        try:
            if typ == "polygon":
                v = t.get("vertices", REQUIRED, "a list of >= 3 points [x, y] (m)")
                if not (isinstance(v, list) and len(v) >= 3 and all(_vec2(p) for p in v)):
                    raise ConfigError(f"{t.where('vertices')} must be a list of >= 3 points [x, y] (m), got {v!r}")
                shape: Obstacle | None = Polygon(np.array(v, float))
            else:
                center = t.numbers("center", 2, REQUIRED)
                if typ in ("circle", "cylinder"):
                    radius = t.num("radius", REQUIRED, above=0.0, unit="m")
                    shape = Circle(tuple(center), radius)
                else:
                    sz = t.numbers("size", 2, REQUIRED)
                    if not (sz[0] > 0 and sz[1] > 0):
                        raise ConfigError(f"{t.where('size')} must be [sx, sy] > 0 (m), got {sz!r}")
                    yaw = t.num("yaw_deg", 0.0, unit="deg")
                    c, s_ = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
                    half = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * np.array(sz) / 2
                    shape = Polygon(half @ np.array([[c, s_], [-s_, c]]) + np.array(center, float))
            reaches = _z_range(t, z0) if typ in ("cylinder", "box") else True
            t.finish()
        except PlanningError as exc:
            raise ConfigError(f"{source}: trajectory.obstacles[{i}]: {exc}") from None
        if reaches:
            out.append(shape)
    return out


def _vec2(x: object) -> bool:
    return isinstance(x, list) and len(x) == 2 and all(is_number(v) for v in x)


def _vec3(x: object) -> bool:
    return isinstance(x, list) and len(x) == 3 and all(is_number(v) for v in x)


def trajectory_from_config(cfg: dict, robot: DeltaRobot, source: str) -> tuple[np.ndarray, np.ndarray, dict]:
    """Plan the ``[trajectory]`` table of a scenario in "obstacles" mode.

    Returns (times (n,), points (n,3), info): the accuracy points, times[0] = hold (the reference
    rests at the start before that; use info["trajectory"], a Trajectory, or clamp t to
    [times[0], times[-1]] and build a clamped CubicSpline), and info with "path" (PlannedPath),
    "report" (FeasibilityReport), "trajectory", "obstacles", "z0", "margin", "buffer", "hold",
    "duration", "length".  Errors (DeltaFTCError subclasses) name ``source`` and the key.
    """
    t = Table(source, "trajectory", cfg)
    if t.get("mode") != "obstacles":
        raise ConfigError(
            f"{source}: key 'trajectory.mode' must be \"obstacles\" for obstacle planning, got {cfg.get('mode')!r}"
        )
    z0 = t.num("z0", REQUIRED, unit="m, the working plane")
    start = np.array(t.numbers("start", 2, REQUIRED), float)
    goal = np.array(t.numbers("goal", 2, REQUIRED), float)
    margin = t.num("margin", REQUIRED, 0.0, unit="m")
    opt: dict[str, float | None] = {
        "duration": t.num("duration", None, above=0.0, unit="s"),
        "v_max": t.num("v_max", None, above=0.0, unit="m/s"),
        "a_max": t.num("a_max", None, above=0.0, unit="m/s^2"),
        "buffer": t.num("buffer", None, 0.0, unit="m"),
        "hold": t.num("hold", None, 0.0, unit="s"),
        "cond_max": t.num("cond_max", None, above=1.0),
    }
    fh = t.num("force_headroom", 0.1, 0.0, below=1.0)
    n_points = t.integer("n_points", None, 4, MAX_POINTS)
    obstacle_items = t.get("obstacles", [])
    t.finish()
    if all(opt[k] is None for k in ("duration", "v_max", "a_max")):
        raise ConfigError(f"{source}: [trajectory] needs 'duration' (s) or 'v_max' (m/s) and/or 'a_max' (m/s^2)")
    buffer = DEFAULT_BUFFER if opt["buffer"] is None else opt["buffer"]
    hold = opt["hold"] or 0.0
    cond_max = opt["cond_max"] or 20.0
    obstacles = parse_obstacles(obstacle_items, source, z0)
    for key, xy in (("start", start), ("goal", goal)):
        why = robot.workspace_violation(np.array([xy[0], xy[1], z0]), cond_max)
        if why is not None:
            raise ConfigError(f"{source}: key 'trajectory.{key}' = {cfg[key]} (z0 = {z0}) is not a usable pose: {why}")
        for j, d in enumerate(clearance(xy[None, :], obstacles)[0]):
            if d < margin:
                raise ConfigError(
                    f"{source}: key 'trajectory.{key}' = {cfg[key]} is {d * 1e3:.2f} mm from obstacle {j + 1} "
                    f"({obstacles[j].describe()}), closer than the margin {margin * 1e3:.2f} mm"
                )
            buffer = min(buffer, max(0.0, float(d) - margin))  # the end points must stay outside
    try:
        path = plan_path(start, goal, obstacles, margin + buffer)
        times, points = make_trajectory(path, z0, opt["duration"], opt["v_max"], opt["a_max"], n_points, t0=hold)
        report = check_feasibility(times, points, robot, obstacles, margin, z0, cond_max, float(fh))
    except DeltaFTCError as exc:
        msg = str(exc)
        if buffer > 0 and isinstance(exc, PlanningError) and "walls it off" in msg:
            msg += f" (planned with margin + buffer = {margin + buffer} m)"
        raise type(exc)(f"{source}: [trajectory]: {msg}") from None
    info = {
        "path": path,
        "report": report,
        "trajectory": Trajectory(times, points),
        "obstacles": obstacles,
        "z0": z0,
        "margin": margin,
        "buffer": buffer,
        "hold": hold,
        "duration": float(times[-1] - times[0]),
        "length": path.length,
    }
    return times, points, info


def load_trajectory_table(path: Path) -> dict:
    """The ``[trajectory]`` table of a scenario file."""
    data = read_toml(path, "scenario file")
    if "trajectory" not in data:
        raise ConfigError(f"{path}: missing table [trajectory]")
    return data["trajectory"]


def points_from_config(cfg: dict, robot: DeltaRobot, source: str) -> tuple[np.ndarray, np.ndarray, dict]:
    """A ``mode = "points"`` table (times, points, z0): no planning, the feasibility check only."""
    times, pts, z0 = cfg.get("times"), cfg.get("points"), cfg.get("z0")
    if z0 is not None and not is_number(z0):
        raise ConfigError(f"{source}: key 'trajectory.z0' must be a number (m), got {z0!r}")
    if not (isinstance(times, list) and len(times) >= 2 and all(is_number(t) for t in times)):
        raise ConfigError(f"{source}: key 'trajectory.times' must be a list of >= 2 times (s), got {times!r}")
    if not (isinstance(pts, list) and len(pts) == len(times)):
        raise ConfigError(f"{source}: key 'trajectory.points' must be a list of {len(times)} points (one per time)")
    arr = []
    for i, p in enumerate(pts):
        if not (_vec3(p) or (_vec2(p) and z0 is not None)):
            raise ConfigError(
                f"{source}: key 'trajectory.points'[{i}] must be [x, y, z] (or [x, y] with z0), got {p!r}"
            )
        arr.append([p[0], p[1], p[2] if len(p) == 3 else z0])
    t_arr, p_arr = np.array(times, float), np.array(arr, float)
    if np.any(np.diff(t_arr) <= 0):
        raise ConfigError(f"{source}: key 'trajectory.times' must increase strictly, got {times}")
    if np.ptp(p_arr[:, 2]) > 1e-12:
        raise ConfigError(f"{source}: `deltaftc plan` checks planar trajectories only (all points at one z)")
    z = float(p_arr[0, 2])
    try:
        report = check_feasibility(t_arr, p_arr, robot, [], 0.0, z, float(cfg.get("cond_max", 20.0)))
    except DeltaFTCError as exc:
        raise type(exc)(f"{source}: [trajectory]: {exc}") from None
    info = {
        "path": None,
        "report": report,
        "obstacles": [],
        "z0": z,
        "margin": 0.0,
        "buffer": 0.0,
        "hold": float(t_arr[0]),
        "duration": float(t_arr[-1] - t_arr[0]),
        "length": report.spline_length,
    }
    return t_arr, p_arr, info


# ------------------------------------------------------------------------------------------
# a plan
# ------------------------------------------------------------------------------------------
@dataclass
class Plan:
    """A planned (mode "obstacles") or given (mode "points") trajectory and its feasibility.

    ``times`` (n,) and ``points`` (n, 3) are the accuracy points; ``path`` the exact shortest
    path (None in mode "points"); ``report`` the dense feasibility check of the spline.
    """

    source: str
    mode: str
    times: np.ndarray
    points: np.ndarray
    path: PlannedPath | None
    report: FeasibilityReport
    obstacles: list[Obstacle]
    z0: float
    margin: float
    buffer: float
    hold: float
    duration: float

    @property
    def trajectory(self) -> Trajectory:
        """The clamped spline through the accuracy points."""
        return Trajectory(self.times, self.points)

    def to_dict(self) -> dict:
        """The JSON document written as plan.json by `deltaftc plan`."""
        return {
            "scenario": self.source,
            "mode": self.mode,
            "z0": self.z0,
            "margin": self.margin,
            "buffer": self.buffer,
            "hold": self.hold,
            "duration": self.duration,
            "obstacles": [o.to_dict() for o in self.obstacles],
            "path": self.path.to_dict() if self.path else None,
            "accuracy_points": {"times": self.times.tolist(), "points": self.points.tolist()},
            "feasibility": self.report.to_dict(),
        }


def plan_table(cfg: object, robot: DeltaRobot, source: str) -> Plan:
    """Plan a ``[trajectory]`` table: mode "obstacles" (`trajectory_from_config`) or "points"
    (`points_from_config`, the feasibility check only).  Errors name ``source``."""
    if not isinstance(cfg, dict):
        raise ConfigError(f"{source}: 'trajectory' must be a table")
    mode = cfg.get("mode", "points")
    if mode == "obstacles":
        times, points, info = trajectory_from_config(cfg, robot, source)
    elif mode == "points":
        times, points, info = points_from_config(cfg, robot, source)
    else:
        raise ConfigError(f'{source}: key \'trajectory.mode\' must be "obstacles" or "points", got {mode!r}')
    keys = ("path", "report", "obstacles", "z0", "margin", "buffer", "hold", "duration")
    return Plan(source, mode, times, points, **{k: info[k] for k in keys})


def plan(scenario: str | Path | None = None, robot: DeltaRobot | None = None) -> Plan:
    """Plan the ``[trajectory]`` table of a scenario (a built-in name such as ``"paper"`` or a
    file; default: the paper's scenario) and check its feasibility (nothing is written)."""
    path = scenario_path(scenario) if scenario is not None else DEFAULT_SCENARIO
    return plan_table(load_trajectory_table(path), robot or DeltaRobot.default(), str(path))
