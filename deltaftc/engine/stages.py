"""The stages of a control period that both episode engines run, each written once.

The Python loop (`deltaftc.engine.python_loop`) calls these functions as they are; the compiled
loop (`deltaftc.engine.kernel`) compiles them (they are `jitable`).  Beside them live the other
shared pieces of the loop: the divergence limits and the reasons an episode stops.
Stages that belong to a component live with it: the observer's and controller's own laws
(`deltaftc.interface`), `sim.sensors.read_encoders` / `camera_step`, `fdi.diagnosis.diagnose_reading`
/ `newly_faulty` / `diagnose_actuator`, `fdi.detection.detect`, `sim.faults.fault_env` / `fault_forces` /
`lock_targets`, `sim.plant.apply_locks` / `loop_violation` / `tilt_angle`.  `graded` grades an episode
with a locked slider unrecoverable.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import mujoco

from deltaftc._jit import jitable
from deltaftc.engine.setup import LoopOutcome
from deltaftc.model.robot import mv
from deltaftc.record import SERIES
from deltaftc.sim.faults import FaultSet
from deltaftc.sim.plant import Plant, lock_force, loop_violation, tilt_angle

# Divergence limits: an episode that crosses one stops, with the reason recorded.
MAX_CONSTRAINT_VIOLATION = 1e-3  # m
MAX_TILT = 1e-2  # rad
HEALTH_CHECK_EVERY = 10  # periods between two plant health checks (and at the last period)

HEALTH_OK, HEALTH_NON_FINITE, HEALTH_WARNING, HEALTH_VIOLATION, HEALTH_TILT = range(5)


@jitable
def saturate(tau, limit: float) -> tuple[float, float, float]:
    """tau clipped to [-limit, limit] per channel (NaN stays NaN, as ndarray.clip)."""
    return _clip(tau[0], limit), _clip(tau[1], limit), _clip(tau[2], limit)


@jitable
def _clip(x: float, limit: float) -> float:
    if x < -limit:
        x = -limit
    if x > limit:
        x = limit
    return x


@jitable
def row3(a, k: int) -> tuple[float, float, float]:
    """Row k of an (n, 3) array as a 3-tuple (compiled code: no array view)."""
    return a[k, 0], a[k, 1], a[k, 2]


@jitable
def vec3(a) -> tuple[float, float, float]:
    """A 3-vector as a 3-tuple."""
    return a[0], a[1], a[2]


@jitable
def all_finite(a, b) -> bool:
    """Whether every entry of the 3-vectors a and b is finite (the command and the velocity estimate)."""
    return (
        math.isfinite(a[0]) and math.isfinite(a[1]) and math.isfinite(a[2])
        and math.isfinite(b[0]) and math.isfinite(b[1]) and math.isfinite(b[2])
    )  # fmt: skip


@jitable
def health_due(k: int, n: int) -> bool:
    """Whether the plant's health is checked at the end of period k of n."""
    return k % HEALTH_CHECK_EVERY == 0 or k == n - 1


@jitable
def health_code(finite: bool, warnings: int, violation: float, tilt: float) -> int:
    """Which divergence limit the plant crossed (HEALTH_*), HEALTH_OK for none; checked in this order."""
    if not finite:
        return HEALTH_NON_FINITE
    if warnings:
        return HEALTH_WARNING
    if violation > MAX_CONSTRAINT_VIOLATION:
        return HEALTH_VIOLATION
    if tilt > MAX_TILT:
        return HEALTH_TILT
    return HEALTH_OK


@jitable
def plant_health(qpos, site_xpos, warnings, lay) -> tuple[int, float, float]:
    """(health code, loop-closure violation, tilt) of a plant from its MjData arrays and its
    `PlantLayout` (warnings: MuJoCo's warning counters)."""
    finite = True
    for v in qpos:
        if not math.isfinite(v):
            finite = False
    nwarn = 0
    for w in warnings:
        nwarn += w
    viol = loop_violation(site_xpos, lay.loop_site_a, lay.loop_site_b)
    tilt = tilt_angle(lay.quat0, qpos, lay.quat_adr)
    return health_code(finite, nwarn, viol, tilt), viol, tilt


class LogRow(NamedTuple):
    """One period of the record, series by series (`deltaftc.record.SERIES`; 3-vectors)."""

    q: Any
    qd: Any
    q_meas: Any
    q_used: Any
    p_cam: Any
    kin_residual: Any
    q_d: Any
    qd_d: Any
    qd_hat: Any
    z_hat: Any
    fault_est: Any
    residual: Any
    tau_cmd: Any
    tau_sat: Any
    fault: Any
    dist: Any
    p: Any
    p_d: Any
    pd: Any
    fault_active: Any
    lock_force: Any


# the record's series, in the order of the block `log_row` writes (tau_applied and pd_hat are derived)
LOG_SERIES = (*LogRow._fields[:16], "tau_applied", *LogRow._fields[16:19], "pd_hat", *LogRow._fields[19:])
# the series known before the episode, written once after it (`deltaftc.engine.episode`), not per period
PREPARED_SERIES = ("alarm_lo", "alarm_hi")
assert (*LOG_SERIES, *PREPARED_SERIES) == tuple(SERIES), "LogRow must follow deltaftc.record.SERIES"


@jitable
def log_row(out, k: int, r, J) -> None:
    """Write period k of the record into the block out[series, period, channel] (LOG_SERIES order):
    the row r, the total applied force tau_sat + fault + dist, and the workspace velocity estimate
    J qd_hat (J: the model's flat Jacobian at the reading)."""
    _put(out, 0, k, r.q)
    _put(out, 1, k, r.qd)
    _put(out, 2, k, r.q_meas)
    _put(out, 3, k, r.q_used)
    _put(out, 4, k, r.p_cam)
    _put(out, 5, k, r.kin_residual)
    _put(out, 6, k, r.q_d)
    _put(out, 7, k, r.qd_d)
    _put(out, 8, k, r.qd_hat)
    _put(out, 9, k, r.z_hat)
    _put(out, 10, k, r.fault_est)
    _put(out, 11, k, r.residual)
    _put(out, 12, k, r.tau_cmd)
    _put(out, 13, k, r.tau_sat)
    _put(out, 14, k, r.fault)
    _put(out, 15, k, r.dist)
    ts, f, d = r.tau_sat, r.fault, r.dist
    _put(out, 16, k, (ts[0] + f[0] + d[0], ts[1] + f[1] + d[1], ts[2] + f[2] + d[2]))
    _put(out, 17, k, r.p)
    _put(out, 18, k, r.p_d)
    _put(out, 19, k, r.pd)
    _put(out, 20, k, mv(J, r.qd_hat[0], r.qd_hat[1], r.qd_hat[2]))
    _put(out, 21, k, r.fault_active)
    _put(out, 22, k, r.lock_force)


@jitable
def lock_forces(q, qd, held, lay) -> tuple[float, float, float]:
    """The locks' forces at the true state (0 on a free slider: held NaN)."""
    f0 = 0.0 if math.isnan(held[0]) else lock_force(q[0], qd[0], held[0], lay.lock_stiffness[0], lay.lock_damping[0])
    f1 = 0.0 if math.isnan(held[1]) else lock_force(q[1], qd[1], held[1], lay.lock_stiffness[1], lay.lock_damping[1])
    f2 = 0.0 if math.isnan(held[2]) else lock_force(q[2], qd[2], held[2], lay.lock_stiffness[2], lay.lock_damping[2])
    return f0, f1, f2


def graded(outcome: LoopOutcome, faults: FaultSet, t_end: float, diag: Any = None) -> LoopOutcome:
    """The outcome graded ``unrecoverable``, with when that was declared: by the diagnosis, when it
    declared a fault beyond an actuator's authority (`deltaftc.fdi.actuator.check_authority`) --
    the scheme's own declaration; else, for an episode with a slider locked before its end, at the
    lock's onset (no controller tracks a path in 3-D on two remaining actuators of a 3-DoF robot).
    The episode still ran to its end (or to where it diverged, said in the reason)."""
    if outcome.status == "error":  # a broken scenario is not graded
        return outcome
    lock = min((f for f in faults.locked() if f.onset < t_end), key=lambda f: f.onset, default=None)
    declared = None if diag is None else diag.t_unrecoverable
    if declared is not None:
        why = (f"t={declared:.3f} s: actuator {diag.unrecoverable_channel} declared beyond its authority by the "
               "diagnosis (its command stayed beyond the actuator limit while accommodated)")  # fmt: skip
        if lock is not None:
            why += f"; slider {lock.channel} locked at {lock.onset:.3f} s"
    elif lock is not None:
        declared = lock.onset
        why = (f"t={lock.onset:.3f} s: slider {lock.channel} locked: no controller can track the path on the two "
               "remaining actuators of a 3-DoF robot (not declared by the diagnosis)")  # fmt: skip
    else:
        return outcome
    if outcome.status == "diverged":
        why += f"; the episode then diverged ({outcome.reason})"
    return dataclasses.replace(outcome, status="unrecoverable", reason=why, declared=declared)


@jitable
def _put(out, s: int, k: int, v) -> None:
    out[s, k, 0] = v[0]
    out[s, k, 1] = v[1]
    out[s, k, 2] = v[2]


# -- why an episode stopped ------------------------------------------------------------------
def model_failure_reason(t: float, exc: Exception) -> str:
    """The divergence reason when the controller's model cannot be evaluated at the reading."""
    return f"t={t:.3f} s: model evaluation failed: {exc}"


def non_finite_reason(t: float) -> str:
    """The divergence reason when the command or the velocity estimate is not finite."""
    return f"t={t:.3f} s: non-finite control or estimate"


def expression_error_reason(t: float, faults: FaultSet, env: Any) -> str:
    """Why an episode ended with status ``error``: a fault or disturbance expression evaluated to a
    non-finite force at t (a domain error -- log(0), 1/0, sqrt(-1), an overflow -- under the IEEE 754
    semantics of `deltaftc.sim.expr`), naming the expression and its value."""
    return f"t={t:.3f} s: {faults.nonfinite_source(t, env)}: the scenario's expression is undefined here"


def health_reason(code: int, plant: Plant, violation: float, tilt: float, t_end: float) -> str:
    """The divergence reason recorded for a `health_code`."""
    bad = {
        HEALTH_NON_FINITE: "non-finite MuJoCo state",
        HEALTH_WARNING: "MuJoCo warning: " + warning_text(plant),
        HEALTH_VIOLATION: f"loop-closure violation {violation:.2e} m > {MAX_CONSTRAINT_VIOLATION} m",
        HEALTH_TILT: f"platform tilt {tilt:.2e} rad > {MAX_TILT} rad",
    }[code]
    return f"t={t_end:.3f} s: {bad}"


def warning_text(plant: Plant) -> str:
    """The names of the MuJoCo warnings the plant raised."""
    out = []
    for i in range(len(plant.data.warning)):
        if plant.data.warning[i].number:
            try:
                out.append(mujoco.mjtWarning(i).name)
            except ValueError:
                out.append(f"warning {i}")
    return ", ".join(out) or "unknown"
