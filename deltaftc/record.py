"""The record of one episode: `EpisodeResult`, its time series (`SERIES`) and its events.

A leaf module: metrics, figures, recordings and videos read episodes through it without
importing the simulation.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

SERIES = {
    # name: (columns, unit, description)
    "q": (3, "m", "true slider positions (MuJoCo)"),
    "qd": (3, "m/s", "true slider velocities (MuJoCo)"),
    "q_meas": (3, "m", "encoder readings (noisy, with sensor faults; NaN = missing sample)"),
    "q_used": (3, "m", "position reading used for control (reconstructed where a sensor is faulty)"),
    "p_cam": (3, "m", "platform position sensor sample delivered this step (NaN when none)"),
    "kin_residual": (3, "m", "kinematic-consistency residual q_meas - IK(p_cam) at the latest camera sample"),
    "q_d": (3, "m", "desired slider positions"),
    "qd_d": (3, "m/s", "desired slider velocities"),
    "qd_hat": (3, "m/s", "observer velocity estimate"),
    "z_hat": (3, "m/s^2", "observer lumped fault/uncertainty estimate (eq 58)"),
    "fault_est": (3, "N", "force-domain fault estimate M z_hat"),
    "residual": (
        3,
        "N",
        "filtered residual: the lumped force from the observer's equivalent injection (fdi/README.md)",
    ),
    "tau_cmd": (3, "N", "controller force command (before saturation)"),
    "tau_sat": (3, "N", "saturated command sent to the motors"),
    "fault": (3, "N", "true actuator fault delta_tau"),
    "dist": (3, "N", "true disturbance d"),
    "tau_applied": (3, "N", "total force on the sliders: tau_sat + delta_tau + d"),
    "p": (3, "m", "true platform position (MuJoCo)"),
    "p_d": (3, "m", "desired platform position"),
    "pd": (3, "m/s", "true platform velocity (MuJoCo)"),
    "pd_hat": (3, "m/s", "workspace velocity estimate J(q_meas) qd_hat"),
    "fault_active": (3, "1", "ground truth: 1 while an actuator fault window is open on the channel, else 0"),
    "lock_force": (3, "N", "force of a slider lock at the period's start (0 on a free slider)"),
    "alarm_lo": (3, "N", "detector's lower alarm limit: fault-free band minus threshold"),
    "alarm_hi": (3, "N", "detector's upper alarm limit: fault-free band plus threshold"),
}


@dataclass
class EpisodeResult:
    """The record of one controller's episode: time series (one row per control step) and events."""

    controller: str
    scenario: str
    plant: str
    seed: int
    dt: float
    fault_time: float | None
    faulty_channels: list[int]
    threshold: list[float]
    t: np.ndarray
    series: dict[str, np.ndarray]
    qpos: np.ndarray  # full MuJoCo qpos per step (for replay, rendering, recordings)
    # "ok", "diverged", "unrecoverable" (a slider locked) or "error" (an undefined expression): see `reason`
    status: str = "ok"
    reason: str | None = None
    t_detect: float | None = None
    alarms: list[tuple[float, int]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)  # diagnosis decisions
    faults: list[dict[str, Any]] = field(default_factory=list)  # the declared faults (ground truth)
    isolated_channels: list[int] = field(default_factory=list)
    max_constraint_violation: float = 0.0
    max_tilt: float = 0.0
    wall_time: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)
    horizon: int = 0  # periods the scenario planned (0: as recorded); more than n: the episode stopped early
    out_of_model: dict[str, Any] | None = None  # the diagnosis's out-of-model verdict (`Diagnoser.out_of_model`)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.series[key]

    @property
    def n(self) -> int:
        return len(self.t)

    @property
    def actuator_fault_time(self) -> float | None:
        """Onset of the first declared actuator fault (``fault_time`` is the first onset of any
        fault, sensor faults included); ``fault_time`` for records without declared faults."""
        if not self.faults:
            return self.fault_time
        onsets = [float(f["onset"]) for f in self.faults if f.get("class") != "sensor"]
        return min(onsets) if onsets else None

    def meta(self) -> dict[str, Any]:
        return {
            "controller": self.controller,
            "scenario": self.scenario,
            "plant": self.plant,
            "seed": self.seed,
            "dt": self.dt,
            "fault_time": self.fault_time,
            "faulty_channels": self.faulty_channels,
            "threshold": self.threshold,
            "status": self.status,
            "reason": self.reason,
            "t_detect": self.t_detect,
            "alarms": self.alarms,
            "events": self.events,
            "faults": self.faults,
            "isolated_channels": self.isolated_channels,
            "max_constraint_violation": self.max_constraint_violation,
            "max_tilt": self.max_tilt,
            "wall_time": self.wall_time,
            "extra": self.extra,
            "horizon": self.horizon,
            "out_of_model": self.out_of_model,
        }

    def save(self, path: Path) -> None:
        """Write an .npz with every series, qpos and a JSON `meta` entry (stored, not deflated: the
        float series shrink by only ~30 % and deflating them cost 20x the write)."""
        np.savez(path, t=self.t, qpos=self.qpos, meta=json.dumps(self.meta()), **self.series)

    @classmethod
    def load(cls, path: Path) -> EpisodeResult:
        z = np.load(path, allow_pickle=False)
        meta = json.loads(str(z["meta"]))
        series = {k: z[k] for k in z.files if k not in ("t", "qpos", "meta")}
        meta["alarms"] = [tuple(a) for a in meta["alarms"]]
        return cls(t=z["t"], qpos=z["qpos"], series=series, **meta)

    def write_csv(self, path: Path) -> None:
        """One row per control step, every value as ``%.9g`` (the bytes of ``np.savetxt(...,
        fmt="%.9g")``, formatted from Python floats in one pass: ~3x faster)."""
        cols = ["t"]
        data = [self.t[:, None]]
        for k, arr in self.series.items():
            cols += _column_names(k, 3)
            data.append(arr)
        table = np.hstack(data)
        row = ",".join(["%.9g"] * table.shape[1])
        with open(path, "w", newline="\n") as f:
            f.write(",".join(cols) + "\n")
            f.writelines(row % tuple(r) + "\n" for r in table.tolist())

    def to_dataframe(self) -> Any:
        """The series as a pandas DataFrame: one row per control step, indexed by t (s).

        Columns are named as in the CSV (``q1``..``q3``, ``p_x``..``p_z``, ...); their units are in
        ``df.attrs["units"]`` (column -> unit, ``"t"`` included) and the episode's description in
        ``df.attrs["meta"]`` (`meta()`).
        """
        import pandas as pd

        columns: dict[str, np.ndarray] = {}
        units = {"t": "s"}
        for key, arr in self.series.items():
            for i, name in enumerate(_column_names(key, arr.shape[1] if arr.ndim == 2 else 1)):
                columns[name] = arr[:, i] if arr.ndim == 2 else arr
                units[name] = SERIES[key][1] if key in SERIES else ""
        df = pd.DataFrame(columns, index=pd.Index(self.t, name="t"))
        df.attrs["units"] = units
        df.attrs["meta"] = self.meta()
        return df


def _column_names(key: str, n: int) -> list[str]:
    """Column names of a series: x, y, z suffixes for workspace vectors, 1..n for the limbs."""
    if key in ("p", "p_d", "pd", "pd_hat") and n == 3:
        return [f"{key}_{c}" for c in "xyz"]
    return [f"{key}{i + 1}" for i in range(n)]
