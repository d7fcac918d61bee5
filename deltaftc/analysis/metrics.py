"""Performance criteria of an episode (paper eq 62, and the testbed's own), on the true state.

    ITAE  = int t |e(t)| dt,   ITASE = int t |e(t)|^2 dt,   IASE = int |e(t)|^2 dt     (eq 62)

with |e| the Euclidean norm of the joint error q - q_d (and, suffixed `_task`, of the
task-space error p - p_d).  Integrals are Riemann sums on the control grid.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from deltaftc.record import EpisodeResult

UNITS = {
    "ITAE": "m s^2",
    "ITASE": "m^2 s^2",
    "IASE": "m^2 s",
    "rms_error_before_fault": "m",
    "rms_error_after_fault": "m",
    "max_error": "m",
    "control_effort": "N^2 s",
    "control_tv": "N",
    "velocity_rmse": "m/s",
    "fault_estimate_rmse": "N",
    "detection_time": "s",
    "detection_delay": "s",
    "residual_peak_before_fault": "N",
    "min_obstacle_clearance": "m",
}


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
    from deltaftc.scenario.planning import clearance

    p = np.asarray(r["p"], float)[:, :2]
    good = np.all(np.isfinite(p), axis=1)
    if not good.any():
        return None
    c = np.asarray(clearance(p[good], obstacles), float).reshape(int(good.sum()), -1)
    k, j = np.unravel_index(int(np.argmin(c)), c.shape)
    return float(c[k, j]), int(j) + 1, float(np.asarray(r.t)[good][k])


def _rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(x**2))) if len(x) else None


def event_matches_fault(ev: dict[str, Any], f: dict[str, Any]) -> bool:
    """A diagnosis decision `ev` names the declared fault `f`: at or after its onset, same class
    and component, and (but for the camera, which is dropped whole) one of its channels."""
    if ev["t"] < f["onset"] - 1e-12 or ev["class"] != f["class"] or ev["component"] != f["component"]:
        return False
    return f["component"] == "camera" or ev["channel"] in f["channels"]


def diagnosis_metrics(r: EpisodeResult) -> dict[str, Any]:
    """Detection, classification and isolation against the declared faults (ground truth).

    An event (a diagnosis decision) that matches no fault active at its time -- same class,
    component and channel -- is a false alarm; simultaneous actuator events (one decision on
    several channels) count once.
    """
    faults, events = r.faults, r.events
    false_times = sorted({round(e["t"], 9) for e in events if not any(event_matches_fault(e, f) for f in faults)})
    per_fault = []
    for f in faults:
        hits = [e for e in events if event_matches_fault(e, f)]
        t_det = hits[0]["t"] if hits else None
        per_fault.append(
            {
                "label": f["label"],
                "class": f["class"],
                "component": f["component"],
                "channels": f["channels"],
                "onset": f["onset"],
                "detected_at": t_det,
                "delay": t_det - f["onset"] if t_det is not None else None,
                "classified_as": (
                    [{"class": e["class"], "component": e["component"], "channel": e["channel"]} for e in hits[:3]]
                ),
            }
        )
    act = [p for p in per_fault if p["class"] == "actuator" and p["detected_at"] is not None]
    first = min(act, key=lambda p: p["detected_at"]) if act else None
    return {
        "detection_time": first["detected_at"] if first else None,
        "detection_delay": first["delay"] if first else None,
        "isolated_channels": list(r.isolated_channels) if first else [],
        "false_alarms": len(false_times),
        "false_alarm_times": false_times,
        "faults": per_fault,
        "events": events,
    }


def episode_metrics(r: EpisodeResult) -> dict[str, Any]:
    """All metrics of one episode as a JSON-ready dict (None where undefined)."""
    t, dt = r.t, r.dt
    e = np.linalg.norm(r["q"] - r["q_d"], axis=1)
    ep = np.linalg.norm(r["p"] - r["p_d"], axis=1)
    tf = r.fault_time
    before = t < tf if tf is not None else np.ones_like(t, bool)
    out: dict[str, Any] = {"status": r.status, "reason": r.reason}
    out.update(criteria(t, e, dt))
    out.update({f"{k}_task": v for k, v in criteria(t, ep, dt).items()})
    out["rms_error_before_fault"] = _rms(e[before])
    out["rms_error_after_fault"] = _rms(e[~before]) if tf is not None else None
    out["rms_task_error_before_fault"] = _rms(ep[before])
    out["rms_task_error_after_fault"] = _rms(ep[~before]) if tf is not None else None
    out["max_error"] = float(e.max()) if len(e) else None
    out["max_task_error"] = float(ep.max()) if len(ep) else None
    tau = r["tau_sat"]
    out["control_effort"] = float(np.sum(np.sum(tau**2, axis=1)) * dt)
    out["control_tv"] = float(np.sum(np.abs(np.diff(tau, axis=0))))
    out["saturated_fraction"] = float(np.mean(np.any(np.abs(r["tau_cmd"]) > np.abs(tau) + 1e-12, axis=1)))
    out["velocity_rmse"] = _rms(np.linalg.norm(r["qd_hat"] - r["qd"], axis=1))
    truth = r["fault"] + r["dist"]
    after = ~before if tf is not None else np.zeros_like(before)
    out["fault_estimate_rmse"] = (
        _rms(np.linalg.norm(r["fault_est"][after] - truth[after], axis=1)) if after.any() else None
    )
    out.update(diagnosis_metrics(r))
    warm = before & (t >= 0.1)
    out["residual_peak_before_fault"] = float(np.abs(r["residual"][warm]).max()) if warm.any() else None
    out["max_constraint_violation"] = r.max_constraint_violation
    out["max_tilt"] = r.max_tilt
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}
