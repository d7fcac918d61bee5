"""The per-step plots of a recording (joint, task, force, fault, residual, velocity and sensor
series), the event log, the fault-state lanes, the event markers and the attached video."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

from deltaftc.analysis.sensor_story import has_sensor_story
from deltaftc.analysis.timeline import GROUND_TRUTH, EventKind, Timeline
from deltaftc.record import EpisodeResult
from deltaftc.viz import style
from deltaftc.viz.recording.columns import TIMELINE, ColumnWriter, channel_names, span
from deltaftc.viz.recording.events import LEVEL, MARKERS, STATE_COLORS, event_text, sensor_state_color


def log_series(w: ColumnWriter, c: str, sc: Any, r: EpisodeResult, color: tuple, timeline: Timeline) -> None:
    """Every per-step plot of controller `c`, its event log, fault-state lanes and event markers."""
    rr, rec = w.rr, w.rec
    S, L = style.CHANNEL, style.CHANNEL_LIGHT
    t0 = float(r.t[0]) if len(r.t) else 0.0
    t1 = float(r.t[-1]) if len(r.t) else 0.0
    w.series(f"/{c}/joint/q", r["q"], channel_names("q"), S, 2.0)
    w.series(f"/{c}/joint/q_d", r["q_d"], channel_names("q_d"), L, 1.0)
    e_q = 1e3 * (r["q_d"] - r["q"])
    w.series(f"/{c}/joint/error", e_q, channel_names("e_q"), S)
    e_p = 1e3 * (r["p_d"] - r["p"])
    w.series(f"/{c}/task/error", e_p, [f"e_{a}" for a in "xyz"], S)
    w.series(f"/{c}/task/error_norm", np.linalg.norm(e_p, axis=1), [c], [color], 2.0)
    w.series(f"/{c}/force/tau_cmd", r["tau_cmd"], channel_names("cmd"), L, 3.0)
    w.series(f"/{c}/force/tau_sat", r["tau_sat"], channel_names("sat"), S, 1.0)
    w.series(f"/{c}/force/tau_applied", r["tau_applied"], channel_names("applied"), style.CHANNEL_DARK, 1.5)
    sat = float(getattr(sc, "saturation", 100.0))
    w.constant(f"/{c}/force/limit", [sat, -sat], t0, t1, ["+sat", "-sat"], [(0, 0, 0), (0, 0, 0)])
    truth = r["fault"] + r["dist"]
    w.series(f"/{c}/fault/true", truth, channel_names("true"), L, 3.0)
    w.series(f"/{c}/fault/estimate", r["fault_est"], channel_names("est"), S, 1.0)
    w.series(f"/{c}/residual/value", r["residual"], channel_names("r"), S, 1.5)
    if "alarm_hi" in r.series:  # the detector's alarm limits: fault-free band +- threshold
        w.series(f"/{c}/residual/limit_lo", r["alarm_lo"], channel_names("lo"), L, 1.0)
        w.series(f"/{c}/residual/limit_hi", r["alarm_hi"], channel_names("hi"), L, 1.0)
    else:
        thr = [float(x) for x in r.threshold]
        w.constant(f"/{c}/residual/threshold", thr + [-x for x in thr], t0, t1,
                   channel_names("+thr") + channel_names("-thr"), L + L)  # fmt: skip
    w.series(f"/{c}/velocity/true", r["qd"], channel_names("true"), L, 3.0)
    w.series(f"/{c}/velocity/estimate", r["qd_hat"], channel_names("est"), S, 1.0)

    sensor = has_sensor_story(r)
    if sensor:
        log_sensor_series(w, c, sc, r)

    # events: text log (the onsets are logged once, at /events), state lanes, vertical markers
    own = [e for e in timeline.events if e.kind not in GROUND_TRUTH]
    if own:
        rec.send_columns(
            f"/{c}/events",
            indexes=w.at([e.t for e in own]),
            columns=rr.TextLog.columns(
                text=[event_text(e, r.controller) for e in own], level=[LEVEL[e.kind] for e in own]
            ),
        )
    states = timeline.actuator_lane()
    rec.send_columns(
        f"/{c}/status",
        indexes=w.at([s[0] for s in states]),
        columns=rr.StateChange.columns(state=[s for _, s in states]),
    )
    rec.log(
        f"/{c}/status",
        rr.StateConfiguration(values=list(STATE_COLORS), colors=list(STATE_COLORS.values())),
        static=True,
    )
    spans = {
        "task": span(np.linalg.norm(e_p, axis=1), np.zeros(1)),
        "fault": span(truth, r["fault_est"]),
        "residual": span(r["residual"], *_limits(r)),
        "force": span(r["tau_sat"], r["tau_cmd"], r["tau_applied"]),
    }
    if sensor:
        sensor_states = timeline.sensor_lane()
        rec.send_columns(
            f"/{c}/sensor_status",
            indexes=w.at([s[0] for s in sensor_states]),
            columns=rr.StateChange.columns(state=[s for _, s in sensor_states]),
        )
        values = sorted({s for _, s in sensor_states})
        rec.log(
            f"/{c}/sensor_status",
            rr.StateConfiguration(values=values, colors=[sensor_state_color(v) for v in values]),
            static=True,
        )
        kin = 1e3 * r["kin_residual"]
        kthr = 1e3 * float(getattr(getattr(sc, "diagnosis", None), "kin_threshold", 5e-4))
        spans["sensor"] = span(1e3 * (r["q_meas"] - r["q"]), 1e3 * (r["q_used"] - r["q"]))
        spans["kin"] = span(kin, np.array([kthr, -kthr]))
    seen: dict[tuple[str, EventKind], int] = {}
    for e in timeline.events:
        if e.kind not in MARKERS:
            continue
        name, color, plots = MARKERS[e.kind]
        for plot in plots:
            if plot not in spans:
                continue
            k = seen[(plot, e.kind)] = seen.get((plot, e.kind), 0) + 1
            lo, hi = spans[plot]
            path = f"/{c}/markers/{plot}/{e.kind.value}" + (f"_{k}" if k > 1 else "")
            w.marker(path, e.t, lo, hi, name, color)


def log_sensor_series(w: ColumnWriter, c: str, sc: Any, r: EpisodeResult) -> None:
    """The sensor-fault story: the encoder reading (raw) and the value the loop used after
    reconstruction, their errors against MuJoCo's true q, the kinematic residual vs its threshold."""
    S, L = style.CHANNEL, style.CHANNEL_LIGHT
    t0 = float(r.t[0]) if len(r.t) else 0.0
    t1 = float(r.t[-1]) if len(r.t) else 0.0
    w.series(f"/{c}/sensor/q_meas", r["q_meas"], channel_names("q_meas"), L, 3.0)
    w.series(f"/{c}/sensor/q_used", r["q_used"], channel_names("q_used"), S, 1.0)
    w.series(f"/{c}/sensor/enc_error/raw", 1e3 * (r["q_meas"] - r["q"]), channel_names("raw"), L, 3.0)
    w.series(f"/{c}/sensor/enc_error/used", 1e3 * (r["q_used"] - r["q"]), channel_names("used"), S, 1.5)
    if np.isfinite(r["kin_residual"]).any():
        w.series(f"/{c}/sensor/kin/residual", 1e3 * r["kin_residual"], channel_names("r_kin"), S, 1.5)
        kthr = 1e3 * float(getattr(getattr(sc, "diagnosis", None), "kin_threshold", 5e-4))
        w.constant(f"/{c}/sensor/kin/threshold", [kthr, -kthr], t0, t1, ["+thr", "-thr"], [(0, 0, 0)] * 2)


def log_video(w: ColumnWriter, c: str, video: Path) -> bool:
    """Attach <ctrl>.mp4 (frame timestamps read as simulation time); False when it cannot be read."""
    rr, rec = w.rr, w.rec
    try:
        asset = rr.AssetVideo(path=video)
        ts = np.asarray(asset.read_frame_timestamps_nanos(), dtype=np.int64)
    except Exception as exc:  # unreadable or unsupported codec: the recording goes on without it
        print(f"recording: skipping video {video}: {exc}", file=sys.stderr)
        return False
    if not len(ts):
        return False
    rec.log(f"/{c}/video", asset, static=True)
    rec.send_columns(
        f"/{c}/video",
        indexes=[rr.TimeColumn(TIMELINE, duration=ts.astype("timedelta64[ns]"))],
        columns=rr.VideoFrameReference.columns_nanos(ts),
    )
    return True


def _limits(r: EpisodeResult) -> tuple[np.ndarray, np.ndarray]:
    """The residual plot's alarm limits: the recorded ones, else the constant +-threshold."""
    if "alarm_hi" in r.series:
        return r["alarm_lo"], r["alarm_hi"]
    thr = np.asarray(r.threshold, float)
    return -thr, thr
