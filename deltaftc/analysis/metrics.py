"""Performance criteria of an episode (paper eq 62, and the testbed's own), on the true state,
and the catalogue that names, documents and formats every one of them.

    ITAE  = int t |e(t)| dt,   ITASE = int t |e(t)|^2 dt,   IASE = int |e(t)|^2 dt     (eq 62)

with |e| the Euclidean norm of the joint error q - q_d (and, suffixed `_task`, of the
task-space error p - p_d).  Integrals are Riemann sums on the control grid.

Honest scoring: an episode that stopped itself before its horizon (status not ``ok``: diverged,
or ended by a plug-in's error or an unrecoverable fault) is scored **over the whole horizon**,
from where it stopped its error held at its last finite value -- at `ERROR_HOLD_CAP`, the
workspace's scale, for a diverged one (its state is lost) and where none is finite: a run that
stops cannot integrate less error than going on would have.  A record merely cut short while
``ok`` (a Gymnasium episode read mid-way or truncated) is scored over what ran.  ``criteria_held``
says when the tail was added.  The effort metrics (TV, power) are over what ran.  Rankings (the
one-run table, the claims, campaign win rates, the fronts' points) also put every episode that
did not end ``ok`` after those that did: held criteria alone do not guarantee that (a run that
diverges in its last periods adds little).

The catalogue
-------------
`METRICS` lists each metric of `episode_metrics` (and of `run_metrics`, which adds the
obstacle clearance) once, as a `Metric`: its key in metrics.json, its SI unit, a one-line
description, whether lower or higher is better, and how a table shows it (a short label, a
display unit and scale, a format).  Everything that prints or plots a metric reads it from
here::

    from deltaftc.analysis.metrics import METRICS, metric

    m = metric("rms_error_after_fault")
    m.unit, m.description, m.better      # "m", "RMS |q - q_d| from T_f", Better.LOWER
    m.header, m.format(0.0123)           # "RMS post [mm]", "12.300"
    [m.name for m in METRICS if m.boundable]   # what a campaign's [success] table may bound

`RUN_TABLE` names the columns of the console table of `deltaftc run`; `UNITS` is the unit
table written into metrics.json.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from deltaftc.analysis.scorecard import limit_margin, scorecard
from deltaftc.controllers.tuning import tuned_table
from deltaftc.record import EpisodeResult
from deltaftc.scenario.obstacles import clearance


class Better(enum.Enum):
    """Which way a metric improves."""

    LOWER = "lower"
    HIGHER = "higher"
    NEITHER = "neither"  # a count, a time, a diagnostic or a structured value


@dataclass(frozen=True)
class Metric:
    """One metric of metrics.json.

    name: its key; unit: SI unit of the stored value ("" for none, "1" dimensionless, "count");
    description: one line, for tables and documentation; better: which way it improves;
    label / display_unit / scale / fmt: how a compact table prints it (the value times `scale`
    in `display_unit`, with the format string `fmt`); boundable: a campaign's [success] table
    may give it an upper bound."""

    name: str
    unit: str
    description: str
    better: Better = Better.NEITHER
    label: str = ""
    display_unit: str = ""
    scale: float = 1.0
    fmt: str = "{:.5g}"
    boundable: bool = False

    @property
    def header(self) -> str:
        """Column header of a compact table: the label and, where there is one, the display unit."""
        label = self.label or self.name
        return f"{label} [{self.display_unit}]" if self.display_unit else label

    def format(self, value: Any) -> str:
        """The value as a compact table shows it ("-" for None)."""
        if value is None:
            return "-"
        if isinstance(value, (int, float)) and not isinstance(value, bool) and self.scale != 1.0:
            value = value * self.scale
        return self.fmt.format(value)


LOWER = Better.LOWER

METRICS: tuple[Metric, ...] = (
    Metric("ITAE", "m s^2", "eq 62, int t |q - q_d| dt", better=LOWER, label="ITAE", fmt="{:.3e}", boundable=True),
    Metric(
        "ITASE", "m^2 s^2", "eq 62, int t |q - q_d|^2 dt", better=LOWER, label="ITASE", fmt="{:.3e}", boundable=True
    ),
    Metric("IASE", "m^2 s", "eq 62, int |q - q_d|^2 dt", better=LOWER, label="IASE", fmt="{:.3e}", boundable=True),
    Metric(
        "criteria_held",
        "",
        "the episode stopped early: its criteria and RMS errors hold its last error to the horizon",
    ),
    Metric("ITAE_task", "m s^2", "eq 62 on the task error p - p_d", better=LOWER, fmt="{:.3e}", boundable=True),
    Metric("ITASE_task", "m^2 s^2", "eq 62 on the task error p - p_d", better=LOWER, fmt="{:.3e}", boundable=True),
    Metric("IASE_task", "m^2 s", "eq 62 on the task error p - p_d", better=LOWER, fmt="{:.3e}", boundable=True),
    Metric(
        "rms_error_before_fault",
        "m",
        "RMS |q - q_d| before T_f",
        better=LOWER,
        label="RMS pre",
        display_unit="mm",
        scale=1000,
        fmt="{:.3f}",
        boundable=True,
    ),
    Metric(
        "rms_error_after_fault",
        "m",
        "RMS |q - q_d| from T_f",
        better=LOWER,
        label="RMS post",
        display_unit="mm",
        scale=1000,
        fmt="{:.3f}",
        boundable=True,
    ),
    Metric(
        "rms_task_error_before_fault",
        "m",
        "RMS |p - p_d| before T_f",
        better=LOWER,
        label="RMS |e_p| before fault",
        display_unit="mm",
        scale=1000,
        fmt="{:.3f}",
        boundable=True,
    ),
    Metric(
        "rms_task_error_after_fault",
        "m",
        "RMS |p - p_d| from T_f",
        better=LOWER,
        label="RMS |e_p| after fault",
        display_unit="mm",
        scale=1000,
        fmt="{:.3f}",
        boundable=True,
    ),
    Metric(
        "max_error",
        "m",
        "max |q - q_d|",
        better=LOWER,
        label="max",
        display_unit="mm",
        scale=1000,
        fmt="{:.3f}",
        boundable=True,
    ),
    Metric(
        "max_task_error",
        "m",
        "max |p - p_d|",
        better=LOWER,
        label="max |e_p|",
        display_unit="mm",
        scale=1000,
        fmt="{:.3f}",
        boundable=True,
    ),
    Metric(
        "control_effort",
        "N^2 s",
        "int |tau_sat|^2 dt",
        better=LOWER,
        label="effort",
        display_unit="N^2 s",
        fmt="{:.4g}",
        boundable=True,
    ),
    Metric(
        "control_tv",
        "N",
        "total variation of tau_sat",
        better=LOWER,
        label="TV(tau)",
        display_unit="N",
        fmt="{:.0f}",
        boundable=True,
    ),
    Metric(
        "control_hf_power",
        "N^2",
        "mean |tau_sat|^2 above the loops' bandwidth (2nd-order high-pass at the tuned target)",
        better=LOWER,
        label="HF effort",
        display_unit="N^2",
        fmt="{:.3g}",
        boundable=True,
    ),
    Metric("saturated_fraction", "1", "fraction of steps with a clipped command", fmt="{:.3f}", boundable=True),
    Metric(
        "velocity_rmse",
        "m/s",
        "RMS |qd_hat - qd|",
        better=LOWER,
        label="vel RMSE",
        display_unit="mm/s",
        scale=1000,
        fmt="{:.3f}",
        boundable=True,
    ),
    Metric(
        "velocity_relative_rmse",
        "1",
        "RMS |qd_hat - qd| / RMS |qd|",
        better=LOWER,
        label="vel rel. RMSE",
        fmt="{:.3f}",
        boundable=True,
    ),
    Metric(
        "velocity_tv_ratio",
        "1",
        "total variation of qd_hat / that of qd (chattering of the estimate: >> 1)",
        better=LOWER,
        label="vel TV ratio",
        fmt="{:.2f}",
        boundable=True,
    ),
    Metric(
        "fault_estimate_rmse",
        "N",
        "RMS |M z_hat - (delta_tau + d)| from T_f",
        better=LOWER,
        label="est. RMSE",
        display_unit="N",
        fmt="{:.3f}",
        boundable=True,
    ),
    Metric(
        "detection_time",
        "s",
        "first actuator decision at or after T_f",
        label="t_detect",
        display_unit="s",
        fmt="{:.3f}",
    ),
    Metric(
        "detection_delay",
        "s",
        "detection_time - T_f",
        better=LOWER,
        label="det. delay",
        display_unit="ms",
        scale=1000,
        fmt="{:.0f}",
        boundable=True,
    ),
    Metric(
        "isolated_channels",
        "-",
        "channels the diagnosis isolated (named faulty) at some time",
        label="isolated",
        fmt="{}",
    ),
    Metric(
        "false_alarms",
        "count",
        "detections matching no declared fault window",
        label="false al.",
        fmt="{}",
        boundable=True,
    ),
    Metric("false_alarm_times", "s", "times of the false alarms (detections matching no declared fault window)"),
    Metric("fault_free_time", "s", "time outside every actuator fault window (+0.1 s): the false alarms' exposure"),
    Metric("min_detectable_fault", "N", "per channel: largest fault-free distance of the residual to an alarm limit"),
    Metric("suspected_mismatch", "-", "channels reported as a suspected model mismatch (no alarm)", fmt="{}"),
    Metric("out_of_model", "s", "time of the out-of-model verdict (None: none)", label="out of model", fmt="{:.3f}"),
    Metric(
        "out_of_model_estimate", "kg", "the platform-side mass over the model's that the verdict estimates [lo, hi]"
    ),
    Metric(
        "time_to_recover",
        "s",
        "from the first actuator onset until the joint error stays below 1 mm (None: never)",
        better=LOWER,
        label="recover",
        display_unit="s",
        fmt="{:.2f}",
    ),
    Metric("faults", "", "per declared fault: when it was detected and how it was classified"),
    Metric("events", "", "every diagnosis decision"),
    Metric("residual_peak_before_fault", "N", "max |r| in [0.1 s, T_f)", label="residual peak", display_unit="N"),
    Metric(
        "residual_margin_before_fault",
        "N",
        "smallest distance of the residual to the alarm limits in [0.1 s, T_f) (negative: outside)",
        better=Better.HIGHER,
        label="limit margin",
        display_unit="N",
        fmt="{:.2f}",
    ),
    Metric("max_constraint_violation", "m", "MuJoCo loop-closure violation", boundable=True),
    Metric("max_tilt", "rad", "platform tilt (MuJoCo)", boundable=True),
    Metric(
        "min_obstacle_clearance",
        "m",
        "smallest distance of the platform's xy path to an obstacle (obstacles mode)",
        better=Better.HIGHER,
        label="clearance",
        display_unit="mm",
        scale=1000,
        fmt="{:.1f}",
    ),
    Metric("margin_violated", "", "the clearance fell below the safety margin (obstacles mode)"),
    Metric(
        "operating_point",
        "",
        "the controller's measured -3 dB bandwidths (rad/s, per reference amplitude), compliance (m/N) and noise "
        "gain (N/m): controllers/tuned.toml, where the gains are its defaults",
    ),
)
METRIC: dict[str, Metric] = {m.name: m for m in METRICS}

# the columns of `deltaftc run`'s console table
RUN_TABLE: tuple[str, ...] = (
    "ITAE",
    "ITASE",
    "IASE",
    "rms_error_before_fault",
    "rms_error_after_fault",
    "max_error",
    "control_tv",
    "control_hf_power",
    "velocity_rmse",
    "detection_delay",
    "isolated_channels",
    "false_alarms",
)

# the unit table of metrics.json (its "units" entry): the eq-62 criteria and the physical
# metrics of the joint error, effort, estimation and diagnosis
_UNITS_IN_METRICS_JSON = (
    "ITAE",
    "ITASE",
    "IASE",
    "rms_error_before_fault",
    "rms_error_after_fault",
    "max_error",
    "control_effort",
    "control_tv",
    "control_hf_power",
    "velocity_rmse",
    "fault_estimate_rmse",
    "detection_time",
    "detection_delay",
    "residual_peak_before_fault",
    "residual_margin_before_fault",
    "min_obstacle_clearance",
)
UNITS: dict[str, str] = {k: METRIC[k].unit for k in _UNITS_IN_METRICS_JSON}


def metric(name: str) -> Metric:
    """The catalogue entry of a metric (KeyError for an unknown name)."""
    return METRIC[name]


# ==========================================================================================
# computing them
# ==========================================================================================
ERROR_HOLD_CAP = 0.6  # m, the error a stopped episode is held at when it had no finite one (sqrt 3 x the travel)


def held_tail(t: np.ndarray, err_norm: np.ndarray, dt: float, horizon: int,
              floor: float = 0.0) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(t, |e|) extended to ``horizon`` periods with the error held at its last finite value, or at
    ``floor`` where that is larger (`ERROR_HOLD_CAP` where none is finite; a non-finite sample
    counts as the cap); unchanged when the record already covers the horizon."""
    e = np.where(np.isfinite(err_norm), err_norm, ERROR_HOLD_CAP)
    n = len(t)
    if horizon <= n:
        return t, e
    finite = np.flatnonzero(np.isfinite(err_norm))
    last = max(float(err_norm[finite[-1]]), floor) if len(finite) else ERROR_HOLD_CAP
    t0 = float(t[0]) if n else 0.0
    return np.arange(horizon) * dt + t0, np.concatenate([e, np.full(horizon - n, last)])


def hf_power(tau: np.ndarray, dt: float, cutoff: float | None = None) -> float | None:
    """Mean of |tau_hp|^2 (N^2), tau_hp the force through a 2nd-order Butterworth high-pass at
    ``cutoff`` rad/s (default: the loops' matched bandwidth, controllers/tuned.toml's target):
    the effort the loop spends above its own bandwidth (noise, switching, chattering)."""
    from scipy.signal import butter, sosfilt

    tau = np.asarray(tau, float)
    if len(tau) < 8 or not np.isfinite(tau).all():
        return None
    w = float(tuned_table().get("target_bandwidth", DEFAULT_CUTOFF)) if cutoff is None else cutoff
    sos = butter(2, w / (2.0 * math.pi), btype="high", fs=1.0 / dt, output="sos")
    hp = sosfilt(sos, tau - tau[0], axis=0)
    return float(np.mean(np.sum(hp**2, axis=1)))


DEFAULT_CUTOFF = 53.3  # rad/s, without controllers/tuned.toml: the analytic protocol's bandwidth


def criteria(t: np.ndarray, err_norm: np.ndarray, dt: float) -> dict[str, float]:
    """ITAE, ITASE, IASE of eq 62 for a sampled error norm."""
    return {
        "ITAE": float(np.sum(t * err_norm) * dt),
        "ITASE": float(np.sum(t * err_norm**2) * dt),
        "IASE": float(np.sum(err_norm**2) * dt),
    }


def obstacle_clearance(r: EpisodeResult, sc: Any) -> tuple[float, int, float] | None:
    """Smallest distance (m) of the platform centre's xy path to an obstacle of the scenario
    (negative: inside it), with the 1-based obstacle and the time; None without obstacles."""
    info = getattr(sc, "trajectory_info", {}) or {}
    obstacles = info.get("obstacles") or []
    if info.get("mode") != "obstacles" or not obstacles:
        return None
    p = np.asarray(r["p"], float)[:, :2]
    good = np.all(np.isfinite(p), axis=1)
    if not good.any():
        return None
    c = np.asarray(clearance(p[good], obstacles), float).reshape(int(good.sum()), -1)
    k, j = np.unravel_index(int(np.argmin(c)), c.shape)
    return float(c[k, j]), int(j) + 1, float(np.asarray(r.t)[good][k])


def obstacle_clearances(results: Mapping[str, EpisodeResult], sc: Any) -> dict[str, tuple[float, int, float]]:
    """`obstacle_clearance` of each controller that has one (obstacles mode), by name."""
    out = {}
    for n, r in results.items():
        c = obstacle_clearance(r, sc)
        if c is not None:
            out[n] = c
    return out


def _rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(x**2))) if len(x) else None


def diagnosis_metrics(r: EpisodeResult) -> dict[str, Any]:
    """Detection, classification and isolation against the declared faults (ground truth): the
    scorecard of `deltaftc.analysis.scorecard`."""
    return scorecard(r)


def episode_metrics(r: EpisodeResult) -> dict[str, Any]:
    """All metrics of one episode as a JSON-ready dict (None where undefined)."""
    t, dt = r.t, r.dt
    e = np.linalg.norm(r["q"] - r["q_d"], axis=1)
    ep = np.linalg.norm(r["p"] - r["p_d"], axis=1)
    tf = r.fault_time
    before = t < tf if tf is not None else np.ones_like(t, bool)
    out: dict[str, Any] = {"status": r.status, "reason": r.reason}
    # the whole horizon for an episode that stopped itself (module docstring: honest scoring)
    horizon = r.horizon if r.status != "ok" else len(t)
    floor = ERROR_HOLD_CAP if r.status == "diverged" else 0.0
    th, eh = held_tail(t, e, dt, horizon, floor)
    out.update(criteria(th, eh, dt))
    out.update({f"{k}_task": v for k, v in criteria(*held_tail(t, ep, dt, horizon, floor), dt).items()})
    out["criteria_held"] = len(th) > len(t)
    held_before = th < tf if tf is not None else np.ones_like(th, bool)
    out["rms_error_before_fault"] = _rms(eh[held_before])
    out["rms_error_after_fault"] = _rms(eh[~held_before]) if tf is not None else None
    out["rms_task_error_before_fault"] = _rms(ep[before])
    out["rms_task_error_after_fault"] = _rms(ep[~before]) if tf is not None else None
    out["max_error"] = float(e.max()) if len(e) else None
    out["max_task_error"] = float(ep.max()) if len(ep) else None
    tau = r["tau_sat"]
    out["control_effort"] = float(np.sum(np.sum(tau**2, axis=1)) * dt)
    out["control_tv"] = float(np.sum(np.abs(np.diff(tau, axis=0))))
    out["control_hf_power"] = hf_power(tau, dt)
    out["saturated_fraction"] = float(np.mean(np.any(np.abs(r["tau_cmd"]) > np.abs(tau) + 1e-12, axis=1)))
    out["velocity_rmse"] = _rms(np.linalg.norm(r["qd_hat"] - r["qd"], axis=1))
    v_rms = _rms(np.linalg.norm(r["qd"], axis=1))
    out["velocity_relative_rmse"] = out["velocity_rmse"] / v_rms if v_rms else None
    tv_true = float(np.sum(np.abs(np.diff(r["qd"], axis=0))))
    out["velocity_tv_ratio"] = float(np.sum(np.abs(np.diff(r["qd_hat"], axis=0)))) / tv_true if tv_true else None
    truth = r["fault"] + r["dist"]
    after = ~before if tf is not None else np.zeros_like(before)
    out["fault_estimate_rmse"] = (
        _rms(np.linalg.norm(r["fault_est"][after] - truth[after], axis=1)) if after.any() else None
    )
    out.update(diagnosis_metrics(r))
    warm = before & (t >= 0.1)
    out["residual_peak_before_fault"] = float(np.abs(r["residual"][warm]).max()) if warm.any() else None
    out["residual_margin_before_fault"] = limit_margin(r, warm)
    out["max_constraint_violation"] = r.max_constraint_violation
    out["max_tilt"] = r.max_tilt
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}


def run_metrics(r: EpisodeResult, sc: Any) -> dict[str, Any]:
    """`episode_metrics` plus the obstacle clearance against the scenario (what `deltaftc run`
    writes per controller): min_obstacle_clearance and margin_violated (None without obstacles)."""
    m = episode_metrics(r)
    c = obstacle_clearance(r, sc)
    m["min_obstacle_clearance"] = c[0] if c else None
    m["margin_violated"] = bool(c[0] < sc.trajectory_info.get("margin", 0.0)) if c else None
    m["operating_point"] = r.extra.get("operating_point")
    return m


def run_table(controllers: Mapping[str, Mapping[str, Any]], columns: tuple[str, ...] = RUN_TABLE) -> str:
    """The console table of `deltaftc run`: one row per controller (of metrics.json's
    "controllers"), one column per metric of `columns`, in each metric's display format."""
    cols = [METRIC[k] for k in columns]
    rows = [["controller"] + [m.header for m in cols]]
    ranked = sorted(controllers.items(), key=lambda nm: nm[1]["status"] != "ok")  # finished first (stable)
    for name, m in ranked:
        row = [name if m["status"] == "ok" else f"{name} ({m['status'].upper()})"]
        row += [c.format(m.get(c.name)) for c in cols]
        rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = [
        "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))) for r in rows
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
