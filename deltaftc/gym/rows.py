"""What one environment step shows, as one float64 row written by either stepper.

A step of `deltaftc.gym.env.DeltaFTCEnv` (and of each member of `deltaftc.gym.vector.DeltaFTCVectorEnv`)
ends with one row: the observation of the sensed period, that period's ground truth, and what the
stepped period did.  Both steppers write it with the same jitable functions -- compiled inside the
step's numba call (`deltaftc.gym.compiled`), called as Python by the Python stepper
(`deltaftc.gym.loop.Stepper`) -- so the two give the same numbers, and the vector env builds its
batched observation by slicing one (N, ROW) array instead of N dictionaries.

Blocks (`LAYOUT`: key -> slice of the row):

* observation of the sensed period k: ``t q q_ref qd_ref qdd_ref tau_prev p_cam qd_hat z_hat residual f_hat``
* its ground truth: ``q_true error_norm detected unrecoverable``
* the stepped period k - 1: ``actuator_fault_channels fault_force disturbance tau_cmd tau_sat
  tau_applied task_error_norm effort error_after effort_share``
"""

from __future__ import annotations

import math

from deltaftc._jit import jitable
from deltaftc.record import SERIES

__all__ = [
    "E_AFTER",
    "INFO",
    "OVER",
    "PENALTY",
    "REWARD",
    "TERMINATED",
    "TRUNCATED",
    "INFO_ARRAYS",
    "INFO_SCALARS",
    "LAYOUT",
    "OBS_END",
    "OBS_KEYS",
    "ROW",
    "SHARE",
    "STEP_KEYS",
    "TRUTH",
    "TRUTH_KEYS",
    "UNRECOVERABLE",
    "conclude_step",
    "write_step",
    "write_view",
]

OBS_KEYS = (
    ("t", 1),
    ("q", 3),
    ("q_ref", 3),
    ("qd_ref", 3),
    ("qdd_ref", 3),
    ("tau_prev", 3),
    ("p_cam", 3),
    ("qd_hat", 3),
    ("z_hat", 3),
    ("residual", 3),
    ("f_hat", 3),
)
TRUTH_KEYS = (("q_true", 3), ("error_norm", 1), ("detected", 1), ("unrecoverable", 1))
STEP_KEYS = (
    ("actuator_fault_channels", 3),
    ("fault_force", 3),
    ("disturbance", 3),
    ("tau_cmd", 3),
    ("tau_sat", 3),
    ("tau_applied", 3),
    ("task_error_norm", 1),
    ("effort", 1),  # N^2 s, |tau_sat|^2 dt
    ("error_after", 1),  # m, |q - q_d| of the true state after the step (the reward's error)
    ("effort_share", 1),  # |tau_sat|^2 (the reward's effort term before its weight and scale)
)


def _layout() -> dict[str, slice]:
    out, i = {}, 0
    for key, size in (*OBS_KEYS, *TRUTH_KEYS, *STEP_KEYS):
        out[key] = slice(i, i + size)
        i += size
    return out


LAYOUT = _layout()
ROW = max(s.stop for s in LAYOUT.values())
OBS_END = LAYOUT["f_hat"].stop
TRUTH = slice(LAYOUT["q_true"].start, LAYOUT["unrecoverable"].stop)  # the sensed period's ground truth
# the stepped period's keys of a step's info: one contiguous block, its (3,) keys and its scalars
INFO = slice(LAYOUT["actuator_fault_channels"].start, LAYOUT["effort"].stop)
INFO_ARRAYS = [(key, slice(LAYOUT[key].start - INFO.start, LAYOUT[key].stop - INFO.start)) for key, size in STEP_KEYS
               if size == 3]  # fmt: skip
INFO_SCALARS = [(key, LAYOUT[key].start - INFO.start) for key in ("task_error_norm", "effort")]
# what the reward and the termination rule read
E_AFTER, SHARE, UNRECOVERABLE = (LAYOUT[k].start for k in ("error_after", "effort_share", "unrecoverable"))
# start offsets, as plain ints for compiled code
_Q, _QREF, _QDREF, _QDDREF, _TAU, _PCAM = (
    LAYOUT[k].start for k in ("q", "q_ref", "qd_ref", "qdd_ref", "tau_prev", "p_cam")
)
_QDH, _ZH, _RES, _FH = (LAYOUT[k].start for k in ("qd_hat", "z_hat", "residual", "f_hat"))
_QT, _EN, _DET, _UNREC = (LAYOUT[k].start for k in ("q_true", "error_norm", "detected", "unrecoverable"))
_STEP = LAYOUT["actuator_fault_channels"].start
_TEN, _EFF, _EAFTER, _SHARE = (LAYOUT[k].start for k in ("task_error_norm", "effort", "error_after", "effort_share"))
# the record's series the stepped block copies, in STEP_KEYS order
_NAMES = list(SERIES)
_S_ACTIVE, _S_FAULT, _S_DIST, _S_CMD, _S_SAT, _S_APPLIED, _S_P, _S_PD = (
    _NAMES.index(x) for x in ("fault_active", "fault", "dist", "tau_cmd", "tau_sat", "tau_applied", "p", "p_d")
)


@jitable
def _norm3(a0, a1, a2):
    return math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)


@jitable
def write_view(row, k, t, y_raw, y, held, ref_q, ref_qd, ref_qdd, tau_prev, cam_p, j0, j1, p_hold, p_ref0, qd_hat,
               z_hat, res, f_hat, q_true, detected, t_unrecoverable):  # fmt: skip
    """The observation and truth blocks of sensed period k.  ``held`` (3,) keeps the last reading
    of each encoder (a missing sample, NaN, shows it; before any, the reading the controllers use)
    and ``p_hold`` (3,) the last camera sample (before any, the reference's first platform point)."""
    row[0] = t
    if j1 > j0:
        for i in range(3):
            p_hold[i] = cam_p[j1 - 1, i]
    for i in range(3):
        if math.isfinite(y_raw[i]):
            held[i] = y_raw[i]
        elif not math.isfinite(held[i]):
            held[i] = y[i]
        row[_Q + i] = held[i]
        row[_QREF + i] = ref_q[k, i]
        row[_QDREF + i] = ref_qd[k, i]
        row[_QDDREF + i] = ref_qdd[k, i]
        row[_TAU + i] = tau_prev[i]
        row[_PCAM + i] = p_hold[i] if math.isfinite(p_hold[i]) else p_ref0[i]
        row[_QDH + i] = qd_hat[i]
        row[_ZH + i] = z_hat[i]
        row[_RES + i] = res[i]
        row[_FH + i] = f_hat[i]
        row[_QT + i] = q_true[i]
    row[_EN] = _norm3(q_true[0] - ref_q[k, 0], q_true[1] - ref_q[k, 1], q_true[2] - ref_q[k, 2])
    row[_DET] = 1.0 if detected else 0.0
    row[_UNREC] = 0.0 if math.isnan(t_unrecoverable) else 1.0


@jitable
def write_step(row, k, series, dt, q_after, ref_q):
    """The stepped block of period k: its record row (series[:, k]), the task error, the effort,
    and the reward's terms: the true joint error after the step against the next period's
    reference (the last one's at the episode's end) and |tau_sat|^2."""
    n = ref_q.shape[0]
    kn = k + 1 if k + 1 < n else n - 1
    for i in range(3):
        row[_STEP + i] = series[_S_ACTIVE, k, i]
        row[_STEP + 3 + i] = series[_S_FAULT, k, i]
        row[_STEP + 6 + i] = series[_S_DIST, k, i]
        row[_STEP + 9 + i] = series[_S_CMD, k, i]
        row[_STEP + 12 + i] = series[_S_SAT, k, i]
        row[_STEP + 15 + i] = series[_S_APPLIED, k, i]
    s0, s1, s2 = series[_S_SAT, k, 0], series[_S_SAT, k, 1], series[_S_SAT, k, 2]
    share = s0 * s0 + s1 * s1 + s2 * s2
    row[_TEN] = _norm3(series[_S_P, k, 0] - series[_S_PD, k, 0], series[_S_P, k, 1] - series[_S_PD, k, 1],
                       series[_S_P, k, 2] - series[_S_PD, k, 2])  # fmt: skip
    row[_EFF] = share * dt
    row[_EAFTER] = _norm3(q_after[0] - ref_q[kn, 0], q_after[1] - ref_q[kn, 1], q_after[2] - ref_q[kn, 2])
    row[_SHARE] = share


# what `conclude_step` writes into its out (5,) array
TERMINATED, TRUNCATED, REWARD, PENALTY, OVER = range(5)


@jitable
def conclude_step(row, k, n, lock_k, done, max_error, scale, weight, saturation, worst, out):
    """The step from period k concluded, for a single env and every member of the vector env alike
    (docs/gym.md): out[TERMINATED] -- the episode stopped (``done``), the error exceeded ``max_error``
    (m; inf: no bound; out[OVER] says so, and the caller stops the episode), a slider lock held it
    (k >= ``lock_k``, the first period of the lock) or the diagnosis declared a fault beyond an
    actuator's authority; out[TRUNCATED] -- the horizon of ``n`` periods reached; out[REWARD] --
    max(-err / scale - weight |tau_sat|^2 / (3 saturation^2), worst) plus out[PENALTY], the
    termination penalty (n - k - 1) worst of a terminated step (1.0 / 0.0 for the flags)."""
    err = row[_EAFTER]
    over = (not done) and err > max_error
    k1 = k + 1
    terminated = done or over or k >= lock_k or row[_UNREC] != 0.0
    truncated = (not terminated) and k1 >= n
    r = -err / scale - weight * row[_SHARE] / (3.0 * saturation * saturation)
    if not r >= worst:  # below the floor, or NaN
        r = worst
    penalty = (n - k1) * worst if terminated else 0.0
    out[TERMINATED] = 1.0 if terminated else 0.0
    out[TRUNCATED] = 1.0 if truncated else 0.0
    out[REWARD] = r + penalty
    out[PENALTY] = penalty
    out[OVER] = 1.0 if over else 0.0
