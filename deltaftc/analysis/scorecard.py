"""The diagnosis scorecard of one episode: every decision against the ground truth.

Ground truth: the declared faults (``r.faults``, with their windows) and the true fault force on
each channel (the ``fault`` series).  Definitions (fdi/README.md, "Scorecard"):

* a **detection** is an actuator event "observer residual" (a confirmed residual alarm) or
  "changed", or any sensor event; it *matches* a declared fault of its class and component
  (and, for a sensor fault, channel) whose window [onset, end + GRACE) contains it.  A detection that matches no fault is
  a **false alarm**, unless its isolation window ended in an "out of model" verdict (`explained`);
* a fault is **detectable** from the first instant its true force on one of its channels
  reaches the minimum detectable fault of that channel (`MIN_DETECTABLE_FAULT`);
* a correct **isolation** of an actuator fault names every channel on which its true force
  stayed at or above the minimum detectable fault for `ISOLATION_HOLD` (the isolation window: a
  shorter peak is detected, not isolated) (*true channels*: they leave the limits on every plant)
  and none on which it stayed below the threshold (a force under the threshold cannot push a
  fault-free residual out of the band widened by it); a channel in between (*possible
  channels*: it leaves the limits on some plants) may be named or not.  An eq 48 fault acts on
  all three channels but may be detectable on one or two only.  The channels named are those
  of "isolated" (and "changed") events from its onset to its end + GRACE, or to the next
  fault's onset.  **Faults that start together** -- each onset closer than the isolation window
  `ISOLATION_HOLD` to the previous one's (chained: `onset_groups`), which no isolation can tell
  apart in time -- are judged together: the union of
  their true channels must be named and nothing outside the union of their true and possible
  channels, from the first onset of the group to the next onset after it (``judged_with`` lists the
  others);
* **time to recover**: from the first actuator onset to the instant after which the joint error
  norm stays below `RECOVER_BOUND` (None: it never gets back under it).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from deltaftc.analysis.timeline import EPS, Decision, DeclaredFault
from deltaftc.fdi.events import DETECTION_TYPES, NAMING_TYPES, SENSOR_END_TYPES
from deltaftc.fdi.threshold import running
from deltaftc.record import EpisodeResult

GRACE = 0.1  # s after a fault window closes during which its residual may still alarm
ISOLATION_HOLD = 0.08  # s a channel's fault force must last to be isolated (the detector's isolation window)
RECOVER_BOUND = 1e-3  # m, joint error norm
# N per channel: the fault force the default detector detects on every plant of the default
# uncertainty set, whatever its sign -- the largest distance of the fault-free residual to an
# alarm limit, measured over the fault-free campaign (docs/campaign_fault_free/summary.md, p99)
MIN_DETECTABLE_FAULT = (8.0, 8.0, 8.2)


def is_detection(d: Decision) -> bool:
    """Whether a decision reports a (new) fault (not a clearing, release, re-arming, a mismatch or
    a verdict on the model)."""
    return (d.cls == "sensor" and d.type not in SENSOR_END_TYPES) or (d.cls == "actuator" and d.type in DETECTION_TYPES)


def matches(d: Decision, f: DeclaredFault) -> bool:
    """The detection d reports the declared fault f within one of its windows (+ GRACE): same
    class and component and, for a sensor fault, its channel (an actuator detection on another
    channel is a detection with a wrong isolation, which the isolation scores, not a false alarm;
    an "encoder or camera" ambiguity reports either: `Decision.reports`)."""
    if not d.reports(f):
        return False
    return any(a - EPS <= d.t < (math.inf if b is None else b + GRACE) for a, b in f.windows)


def explained(d: Decision, verdicts: list[float]) -> bool:
    """An actuator detection whose isolation window ended in an "out of model" verdict (at one of
    `verdicts`): it reported the model's mismatch, not a fault (scored as the verdict, not a false alarm)."""
    return d.cls == "actuator" and any(d.t - EPS <= v <= d.t + ISOLATION_HOLD + EPS for v in verdicts)


def fault_free_mask(r: EpisodeResult, faults: list[DeclaredFault]) -> np.ndarray:
    """The periods outside every declared actuator fault window (+ GRACE)."""
    free = np.ones(len(r.t), bool)
    for f in faults:
        if f.cls != "actuator":
            continue
        for a, b in f.windows:
            free &= ~((r.t >= a - EPS) & (r.t < (math.inf if b is None else b + GRACE)))
    return free


def limit_distances(r: EpisodeResult, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(to the upper limit, to the lower limit): the residual's distances (N) to the detector's
    alarm limits over `mask`, each (m, 3), positive inside; None without limits or samples."""
    if not mask.any() or "alarm_hi" not in r.series:
        return None
    res = r["residual"][mask]
    return r["alarm_hi"][mask] - res, res - r["alarm_lo"][mask]


def limit_margin(r: EpisodeResult, mask: np.ndarray) -> float | None:
    """Smallest distance (N) of the residual to the alarm limits over `mask` (negative: outside)."""
    d = limit_distances(r, mask)
    if d is None:
        return None
    gap = np.minimum(*d)
    good = np.isfinite(gap)
    return float(gap[good].min()) if good.any() else None


def episode_mdf(r: EpisodeResult, mask: np.ndarray) -> list[float | None]:
    """Per channel, the largest distance (N) of the residual to an alarm limit over `mask`: the
    smallest fault force of either sign sure to leave the limits at every instant of this episode."""
    d = limit_distances(r, mask)
    if d is None:
        return [None, None, None]
    far = np.maximum(*d)
    return [float(np.nanmax(far[:, i])) if np.isfinite(far[:, i]).any() else None for i in range(3)]


def scorecard(r: EpisodeResult) -> dict[str, Any]:
    """The scorecard entries of metrics.json for one episode (module docstring)."""
    faults = [DeclaredFault.from_record(f) for f in r.faults]
    decisions = [Decision.from_record(e) for e in r.events]
    dets = [d for d in decisions if is_detection(d)]
    verdicts = [d.t for d in decisions if d.type == "out of model"]
    false = sorted(
        {round(d.t, 9) for d in dets if not any(matches(d, f) for f in faults) and not explained(d, verdicts)}
    )
    free = fault_free_mask(r, faults)
    warm = free & (r.t >= 0.1)
    mdf = np.asarray(MIN_DETECTABLE_FAULT, float)
    force = np.abs(np.nan_to_num(r["fault"])) if "fault" in r.series else np.zeros((len(r.t), 3))
    onsets = sorted(f.onset for f in faults)
    groups = onset_groups([f for f in faults if f.cls == "actuator"])
    per_fault = []
    for f in faults:
        hits = [d for d in dets if matches(d, f)]
        t_det = hits[0].t if hits else None
        entry: dict[str, Any] = {
            "label": f.label,
            "class": f.cls,
            "component": f.component,
            "channels": list(f.channels),
            "onset": f.onset,
            "windows": [list(w) for w in f.windows],
            "detected_at": t_det,
            "delay": t_det - f.onset if t_det is not None else None,
            "classified_as": [{"class": d.cls, "component": d.component, "channel": d.channel} for d in hits[:3]],
        }
        if f.cls == "sensor":  # the component named first (None: not detected; "encoder or camera": undecided)
            named = [d for d in hits if d.names_component] or hits
            entry["named_component"] = named[0].component if named else None
        if f.cls == "actuator":
            group = next(g for g in groups if any(x is f for x in g))  # f included
            entry.update(_actuator_truth(r, f, group, decisions, force, mdf, onsets, t_det))
        per_fault.append(entry)
    act = [p for p in per_fault if p["class"] == "actuator" and p["detected_at"] is not None]
    first = min(act, key=lambda p: p["detected_at"]) if act else None
    dt = r.dt
    return {
        "detection_time": first["detected_at"] if first else None,
        "detection_delay": first["delay"] if first else None,
        "isolated_channels": list(r.isolated_channels) if act else [],
        "false_alarms": len(false),
        "false_alarm_times": false,
        "fault_free_time": float(free.sum() * dt),
        "min_detectable_fault": episode_mdf(r, warm),
        "suspected_mismatch": sorted({d.channel for d in decisions if d.type == "suspected mismatch" and d.channel}),
        "time_to_recover": time_to_recover(r),
        "out_of_model": r.out_of_model["t"] if r.out_of_model else None,
        "out_of_model_estimate": r.out_of_model["estimate"] if r.out_of_model else None,
        "faults": per_fault,
        "events": r.events,
    }


def onset_groups(faults: list[DeclaredFault]) -> list[list[DeclaredFault]]:
    """The faults partitioned into groups that start together: sorted by onset, a fault joins the
    previous one's group when it starts less than `ISOLATION_HOLD` after it (chained)."""
    out: list[list[DeclaredFault]] = []
    for f in sorted(faults, key=lambda g: g.onset):
        if out and f.onset - out[-1][-1].onset < ISOLATION_HOLD:
            out[-1].append(f)
        else:
            out.append([f])
    return out


def _actuator_truth(
    r: EpisodeResult, f: DeclaredFault, group: list[DeclaredFault], decisions: list[Decision], force: np.ndarray,
    mdf: np.ndarray, onsets: list[float], t_det: float | None,
) -> dict[str, Any]:  # fmt: skip
    """Detectability, the isolation's truth and what was named, and the clearing of one actuator
    fault; its isolation judged with the faults that start together with it (``group``, f included)."""
    thr = np.asarray(r.threshold, float) if len(r.threshold) == 3 else np.zeros(3)
    held = max(1, int(round(ISOLATION_HOLD / r.dt))) if r.dt > 0 else 1

    def channels_of(g: DeclaredFault) -> tuple[list[int], list[int], np.ndarray]:
        """(true channels, possible channels, its window) of fault g (module docstring)."""
        end_g = max((math.inf if b is None else b) for _, b in g.windows)
        win = (r.t >= g.onset - EPS) & (r.t < end_g)
        chans = [c for c in g.channels if c]
        peak = {c: float(force[win, c - 1].max()) if win.any() else 0.0 for c in chans}
        kept = {c: _sustained(force[win, c - 1], held) for c in chans}  # the level held for ISOLATION_HOLD
        truth = sorted(c for c in chans if kept[c] >= mdf[c - 1])  # must be named
        maybe = sorted(c for c in chans if thr[c - 1] <= peak[c] < mdf[c - 1])  # may be named
        return truth, maybe, win

    end = max((math.inf if b is None else b) for _, b in f.windows)
    truth, maybe, win = channels_of(f)
    chans = [c for c in f.channels if c]
    over = np.zeros(len(r.t), bool)
    for c in chans:
        over |= win & (force[:, c - 1] >= mdf[c - 1])
    k = np.flatnonzero(over)
    t_dbl = float(r.t[k[0]]) if len(k) else None
    first, last = min(g.onset for g in group), max(g.onset for g in group)
    later = [o for o in onsets if o > last + EPS]
    stop = min(max(max((math.inf if b is None else b) for _, b in g.windows) for g in group) + GRACE,
               later[0] if later else math.inf)  # fmt: skip
    named = sorted(
        {d.channel for d in decisions if d.cls == "actuator" and d.type in NAMING_TYPES and d.channel
         and first - EPS <= d.t < stop}
    )  # fmt: skip
    g_truth, g_maybe = set(truth), set(maybe)
    for g in group:
        if g is not f:
            t_g, m_g, _ = channels_of(g)
            g_truth |= set(t_g)
            g_maybe |= set(m_g)
    cleared = [d.t for d in decisions if d.type == "cleared" and d.channel in chans and d.t >= min(end, stop) - EPS]
    return {
        "detectable_at": t_dbl,
        "delay_from_detectable": (t_det - t_dbl) if (t_det is not None and t_dbl is not None) else None,
        "true_channels": truth,
        "possible_channels": maybe,
        "isolated_channels": named,
        "isolation_exact": (g_truth <= set(named) <= g_truth | g_maybe) if g_truth else None,
        "judged_with": [g.label for g in group if g is not f],
        "group_onset": first,  # s, the first onset of the faults judged together
        "group_true_channels": sorted(g_truth),  # the union over the faults judged together
        "group_possible_channels": sorted(g_maybe - g_truth),
        "cleared_at": cleared[0] if cleared and math.isfinite(end) else None,
    }


def _sustained(x: np.ndarray, n: int) -> float:
    """The largest value x stays at or above for n consecutive samples (max of the running min)."""
    if len(x) < n:
        return 0.0
    return float(running(x, n, np.minimum)[n - 1 :].max())  # the windows of n that fit in x


def time_to_recover(r: EpisodeResult, bound: float = RECOVER_BOUND) -> float | None:
    """Seconds from the first actuator onset until the joint error norm stays below `bound`
    (0: it never left it; None: no actuator fault, or it never got back under it)."""
    tf = r.actuator_fault_time
    if tf is None or not len(r.t):
        return None
    e = np.linalg.norm(r["q"] - r["q_d"], axis=1)
    after = r.t >= tf - EPS
    bad = np.flatnonzero(after & ~(e < bound))
    if not len(bad):
        return 0.0
    if bad[-1] == len(r.t) - 1 or r.status != "ok":
        return None
    return float(r.t[bad[-1] + 1] - tf)
