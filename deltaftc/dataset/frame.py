"""One run's labelled table: the episode record, one row per control period, with the ground-truth labels.

`run_table` turns an `EpisodeResult` (and the scenario it ran, for the faults' types and values)
into a pyarrow table of `SIGNALS` (three columns each, ``<name>1..3``) and the label columns of
`LABELS`; `COLUMNS` says each column's unit and meaning (the data card lists it).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa

from deltaftc.record import SERIES, EpisodeResult

# the series a dataset keeps, in groups (data card: "signals")
SIGNAL_GROUPS: dict[str, tuple[str, ...]] = {
    "readings": ("q_meas", "q_used", "p_cam"),
    "reference": ("q_d", "qd_d"),
    "commands": ("tau_cmd", "tau_sat"),
    "applied forces (ground truth)": ("tau_applied", "fault", "dist"),
    "observer states": ("qd_hat", "z_hat", "fault_est"),
    "residuals": ("residual", "alarm_lo", "alarm_hi", "kin_residual"),
    "true state (ground truth)": ("q", "qd", "fault_active"),
}
SIGNALS: tuple[str, ...] = tuple(s for g in SIGNAL_GROUPS.values() for s in g)

# label column -> (arrow type, unit, meaning)
LABELS: dict[str, tuple[pa.DataType, str, str]] = {
    "label_active": (pa.bool_(), "", "a declared fault (actuator or sensor) is active in this period"),
    "label_n_active": (pa.int8(), "", "number of declared faults active in this period"),
    "label_fault_id": (pa.int16(), "", "index of the active fault in the run's fault list (runs.parquet 'faults'); -1: none"),
    "label_class": (pa.string(), "", "'none', 'actuator' or 'sensor' (of label_fault_id)"),
    "label_component": (pa.string(), "", "'none', 'actuator', 'encoder' or 'camera'"),
    "label_channel": (pa.int8(), "", "1-based channel (an expression fault: the channel with the largest true force now); 0: none"),
    "label_type": (pa.string(), "", "fault type (bias, loss_of_effectiveness, expression, freeze, ...); '' for none"),
    "label_magnitude": (pa.float64(), "N", "true actuator fault force on label_channel (0 when no actuator fault)"),
    "label_sensor_magnitude": (pa.float64(), "m", "declared value of the active sensor fault (NaN when none)"),
}  # fmt: skip

RUN_COLUMNS: dict[str, tuple[pa.DataType, str, str]] = {
    "episode": (pa.int64(), "", "campaign episode index (one plant draw)"),
    "controller": (pa.string(), "", "the controller that closed the loop"),
    "t": (pa.float64(), "s", "start of the control period"),
}


def column_doc() -> dict[str, dict[str, str]]:
    """Every column of a run table: unit and meaning (the data card's "columns")."""
    out = {k: {"unit": u, "meaning": m} for k, (_, u, m) in RUN_COLUMNS.items()}
    for s in SIGNALS:
        _, unit, meaning = SERIES[s]
        for i in range(3):
            out[f"{s}{i + 1}"] = {"unit": unit, "meaning": f"{meaning} (channel {i + 1})"}
    out.update({k: {"unit": u, "meaning": m} for k, (_, u, m) in LABELS.items()})
    return out


def fault_list(sc: Any) -> list[dict[str, Any]]:
    """The scenario's declared faults in the order `deltaftc.engine.episode.declared_faults` lists
    them (actuator faults, then sensor faults), with type, channels, windows and value."""
    out: list[dict[str, Any]] = []
    for f in sc.faults.actuator:
        out.append({"class": "actuator", "component": "actuator", "type": f.type, "channels": f.channels(),
                    "windows": [list(w) for w in f.active_windows], "value": float(f.value), "label": f.label})  # fmt: skip
    for f in sc.sensor_faults:
        out.append({"class": "sensor", "component": f.sensor, "type": f.type, "channels": [f.channel],
                    "windows": [[f.onset, f.onset + f.duration]], "value": float(f.value), "label": f.label})  # fmt: skip
    return out


def labels(t: np.ndarray, fault_force: np.ndarray, faults: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """The label columns of `LABELS` for period start times t, the true fault force (n, 3) and `fault_list`."""
    n = len(t)
    active = np.zeros((len(faults), n), bool)
    for j, f in enumerate(faults):
        for a, b in f["windows"]:
            active[j] |= (t >= a - 1e-12) & (t < b)
    first = np.where(active.any(axis=0), active.argmax(axis=0), -1)
    out = {
        "label_active": active.any(axis=0),
        "label_n_active": active.sum(axis=0).astype(np.int8),
        "label_fault_id": first.astype(np.int16),
        "label_class": np.full(n, "none", object),
        "label_component": np.full(n, "none", object),
        "label_channel": np.zeros(n, np.int8),
        "label_type": np.full(n, "", object),
        "label_magnitude": np.zeros(n),
        "label_sensor_magnitude": np.full(n, np.nan),
    }
    force = np.nan_to_num(fault_force)
    for j, f in enumerate(faults):
        m = first == j
        if not m.any():
            continue
        out["label_class"][m], out["label_component"][m], out["label_type"][m] = f["class"], f["component"], f["type"]
        if f["class"] == "actuator":
            chans = np.asarray(f["channels"], int) - 1
            pick = chans[np.argmax(np.abs(force[m][:, chans]), axis=1)]
            out["label_channel"][m] = pick + 1
            out["label_magnitude"][m] = force[np.flatnonzero(m), pick]
        else:
            out["label_channel"][m] = f["channels"][0]
            out["label_sensor_magnitude"][m] = f["value"]
    act = np.array([f["class"] == "actuator" for f in faults], bool)
    if act.any():  # an actuator fault active beside a sensor fault of lower index: its force still counts
        on = active[act].any(axis=0) & (out["label_class"] != "actuator")
        if on.any():
            out["label_magnitude"][on] = force[on][np.arange(on.sum()), np.abs(force[on]).argmax(axis=1)]
    return out


def run_table(r: EpisodeResult, sc: Any, episode: int) -> pa.Table:
    """The run's rows (module docstring)."""
    n = r.n
    cols: dict[str, Any] = {
        "episode": pa.array(np.full(n, episode, np.int64)),
        "controller": pa.array([r.controller] * n, pa.string()).dictionary_encode(),
        "t": pa.array(np.asarray(r.t, float)),
    }
    for s in SIGNALS:
        a = np.asarray(r.series[s], float)
        for i in range(3):
            cols[f"{s}{i + 1}"] = pa.array(a[:, i])
    for k, v in labels(np.asarray(r.t, float), r.series["fault"], fault_list(sc)).items():
        arr = pa.array(v.tolist() if v.dtype == object else v, LABELS[k][0])
        cols[k] = arr.dictionary_encode() if LABELS[k][0] == pa.string() else arr
    return pa.table(cols)
