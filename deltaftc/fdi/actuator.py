"""The actuator-fault decisions: detect, isolate, follow, clear and re-arm (fdi/README.md).

Per control period, from the detector's per-channel alarms (`deltaftc.fdi.detection`):

* **detected** ("observer residual"): a channel that is neither isolated nor awaiting isolation
  alarms for `confirm` seconds with no sensor event in that time (nor `settle_time` before it:
  the alarm would be the echo of a sensor fault).  The first detection switches the
  accommodation on (ftc_hinf) and opens the isolation window.
* **isolated**: at the end of the window (`isolation_window` after the last detection) every
  channel that alarmed in the window and whose alarm is still on is named faulty (an alarm
  inside the window is the same fault's: no new detection).  The window lets the other
  channels' transient (the observer's velocity estimate re-converging after the fault) die
  out, so a one-channel fault is named alone.  Nothing left alarmed: the detection was a
  transient, and the accommodation is released.  Then the diagnosis is **re-armed**: an alarm
  on a channel not isolated is a new fault, detected and isolated on its own.
* **changed**: an isolated channel's residual moves away from its level (a slow average,
  `change_time`) by more than the band's width plus the threshold, for `hold_time`: a new
  fault on the same channel.
* **cleared**: an isolated channel whose alarm has been off for `clear_time` (residual back in
  the fault-free band) is cleared and re-armed.  When no channel is left isolated the
  accommodation is **released**.
* **suspected mismatch**: a residual over +-threshold but inside the band for `mismatch_hold`
  (what a fixed-threshold detector would have alarmed on): reported once per channel, no alarm.
* **beyond authority** (unrecoverable, `check_authority`, after the controller): while
  accommodating, an isolated channel's command stays beyond the actuator limit for
  `authority_time`: the fault asks more force than the actuator has (a locked or stuck slider, a
  loss of effectiveness the remaining gain cannot make up).  Declared once; the FTC schemes then
  stop accommodating and hold their position (controllers/accommodation.py), and the episode is
  graded unrecoverable from that instant.

Every decision is an event of the log (`deltaftc.fdi.events`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from deltaftc._jit import jitable
from deltaftc.fdi.events import (
    ACTUATOR,
    ACTUATOR_COMPONENT,
    CHANGED,
    CLEARED,
    ISOLATED,
    MODEL,
    OBSERVER,
    OUT_OF_MODEL,
    OUTSIDE_VALIDITY,
    PAYLOAD,
    REARMED,
    RELEASED,
    SUSPECTED,
    UNRECOVERABLE,
    push_event,
)


class ActuatorDecision(NamedTuple):
    """Parameter record of `decide_actuator`."""

    confirm: float  # s an alarm must persist
    settle_time: float  # s after a sensor event during which alarms are its echo
    isolation_window: float  # s after a detection before the isolation is decided
    clear_time: float  # s an isolated channel's alarm must stay off to clear it
    change_gain: float  # per-step gain of the level a change is measured from
    change_time: float  # s after the level was set before changes are watched
    change_hold: float  # s a change must persist
    authority_time: float  # s an isolated channel's command must stay beyond the limit: unrecoverable
    widen_camera: tuple  # N per channel: the limits' widening on a channel read from the camera
    widen_coupled: tuple  # N per channel: on the others meanwhile
    valid_error: float  # m: no new detection while the reading is farther than this from the reference


ACTUATOR_STATE = np.dtype(
    [
        ("detected", np.bool_),  # accommodating now (an actuator fault is diagnosed and not cleared)
        ("t_detect", np.float64),  # s, the first detection of the episode (NaN before)
        ("t_on", np.float64),  # s, the accommodation's latest switch-on (NaN: never)
        ("t_off", np.float64),  # s, its latest release (NaN: never)
        ("candidate", np.float64),  # s the current unconfirmed alarm started (NaN: none)
        ("last_sensor_event", np.float64),  # s (-inf: none)
        ("window_open", np.bool_),
        ("t_window", np.float64),  # s, the latest detection (the isolation window's start)
        ("isolated", np.int8, 3),  # 1 per channel isolated now
        ("channels", np.int8, 3),  # 1 per channel isolated at some time
        ("pending", np.int8, 3),  # 1 per channel detected, awaiting the isolation
        ("suspected", np.int8, 3),  # 1 per channel reported as a suspected mismatch
        ("level", np.float64, 3),  # N, the level of an isolated channel's residual
        ("inside_since", np.float64, 3),  # s an isolated channel's alarm is off (NaN: on)
        ("change_since", np.float64, 3),  # s an isolated channel is away from its level (NaN: not)
        ("level_since", np.float64, 3),  # s the level was (re)set: changes are watched change_time later
        ("beyond_since", np.float64, 3),  # s an isolated channel's command is beyond the limit (NaN: not)
        ("t_unrecoverable", np.float64),  # s, declared beyond authority (NaN: not)
        ("unrecoverable_channel", np.int8),  # 1-based channel declared (0: none)
        ("invalid", np.bool_),  # the reading is beyond valid_error from the reference
        ("m_lo", np.float64),  # kg, the platform-side masses that explain the isolation window's residuals
        ("m_hi", np.float64),
        ("r_lo", np.float64),  # kg, the platform-side masses that explain every quiet period so far
        ("r_hi", np.float64),
        ("oom", np.bool_),  # out of model: the band now accepts the estimated mass (det.payload)
        ("t_oom", np.float64),  # s, the out-of-model verdict (NaN: none)
    ],
    align=True,
)


def new_actuator_state() -> np.ndarray:
    """A fresh `ACTUATOR_STATE` record (an array of one)."""
    s = np.zeros(1, ACTUATOR_STATE)
    for k in (
        "t_detect", "t_on", "t_off", "candidate", "t_window", "inside_since", "change_since", "level_since",
        "beyond_since", "t_unrecoverable", "t_oom",
    ):  # fmt: skip
        s[k] = math.nan
    s["m_lo"], s["m_hi"], s["r_lo"], s["r_hi"] = -math.inf, math.inf, -math.inf, math.inf
    s["last_sensor_event"] = -math.inf
    return s


@jitable
def diagnose_actuator(t, k, p, law, det, d) -> None:
    """The actuator decisions at period k (time t) on d.act (`ACTUATOR_STATE`), from the detector's
    state det (`DetectorState`) and law (`DetectorLaw`); every decision is logged in d."""
    a = d.act[0]
    eps = 1e-12
    alarm, r = det.alarm_on, det.residual
    if d.scalars[0]["testing"]:  # the sensor signature test runs: what the observer residual sees
        for i in range(3):
            if alarm[i]:
                d.dyn_seen[i] = True
    _widen_ahead(k, p, det, d)  # before the decisions: their out-of-model verdict applies from the next period on
    # the band holds along the reference: with a fault already diagnosed and the robot far from the
    # reference (the fault's transient, a stop), an alarm on another channel is no evidence of a new fault
    valid = True
    if k < d.ref_q.shape[0] and _any_isolated(a):
        for i in range(3):
            if abs(d.y_used[i] - d.ref_q[k, i]) > p.valid_error:
                valid = False
    if not valid and not a["invalid"]:
        push_event(d, t, ACTUATOR, ACTUATOR_COMPONENT, 0, OUTSIDE_VALIDITY)
    a["invalid"] = not valid
    # while the isolation window is open, further alarms are the same fault's (or its transient's):
    # they await the isolation with the channels detected
    if a["window_open"] and valid:
        for i in range(3):
            if alarm[i] and not a["isolated"][i]:
                a["pending"][i] = 1
    # detection: alarms on channels neither isolated nor awaiting the isolation
    new = False
    for i in range(3):
        if alarm[i] and not a["isolated"][i] and not a["pending"][i] and valid:
            new = True
    if not new:
        a["candidate"] = math.nan
    else:
        if a["candidate"] != a["candidate"]:
            a["candidate"] = t
        if t - a["candidate"] >= p.confirm - eps:
            if a["last_sensor_event"] >= a["candidate"] - p.confirm - p.settle_time:
                a["candidate"] = t  # the echo of a sensor fault: restart the confirmation
            else:
                for i in range(3):
                    if alarm[i] and not a["isolated"][i] and not a["pending"][i]:
                        a["pending"][i] = 1
                        push_event(d, t, ACTUATOR, ACTUATOR_COMPONENT, i + 1, OBSERVER)
                if not a["detected"]:
                    a["detected"], a["t_on"], a["t_off"] = True, t, math.nan
                if a["t_detect"] != a["t_detect"]:
                    a["t_detect"] = t
                if not a["window_open"]:
                    a["m_lo"], a["m_hi"] = -math.inf, math.inf
                a["window_open"], a["t_window"], a["candidate"] = True, t, math.nan
    # the platform-side masses that explain every channel: over the window, and after a verdict
    if a["window_open"]:
        lo_m, hi_m = _mass_feasible(k, law, det)
        a["m_lo"], a["m_hi"] = max(a["m_lo"], lo_m), min(a["m_hi"], hi_m)
    elif _quiet(t, p, a, det):  # a constant mass explains every quiet period: the set narrows as the pose changes
        lo_m, hi_m = _mass_feasible(k, law, det)
        m0, m1 = max(a["r_lo"], lo_m), min(a["r_hi"], hi_m)
        if m0 <= m1:
            a["r_lo"], a["r_hi"] = m0, m1
        m0, m1 = max(det.payload[0], lo_m), min(det.payload[1], hi_m)
        if a["oom"] and m0 <= m1:  # after a verdict the band's estimate narrows too (it holds the true mass)
            det.payload[0], det.payload[1] = m0, m1
    # isolation at the end of the window
    if a["window_open"] and t - a["t_window"] >= p.isolation_window - eps:
        a["window_open"] = False
        explained = _out_of_model(t, a, det, d)
        if explained:  # the model explains these alarms: they end (they rise again, held, outside its band)
            for i in range(3):
                alarm[i], det.above_since[i] = False, math.nan
        for i in range(3):
            if a["pending"][i]:
                a["pending"][i] = 0
                if alarm[i] and not explained:
                    a["isolated"][i], a["channels"][i], a["level"][i] = 1, 1, r[i]
                    a["inside_since"][i], a["change_since"][i], a["level_since"][i] = math.nan, math.nan, t
                    push_event(d, t, ACTUATOR, ACTUATOR_COMPONENT, i + 1, ISOLATED)
        if _any_isolated(a):
            push_event(d, t, ACTUATOR, ACTUATOR_COMPONENT, 0, REARMED)
        else:
            _release(d, a, t)
    # isolated channels: cleared, or changed
    cleared = False
    for i in range(3):
        if not a["isolated"][i]:
            continue
        if alarm[i]:
            a["inside_since"][i] = math.nan
        else:
            if a["inside_since"][i] != a["inside_since"][i]:
                a["inside_since"][i] = t
            if t - a["inside_since"][i] >= p.clear_time - eps:
                a["isolated"][i] = 0
                a["change_since"][i] = math.nan
                push_event(d, t, ACTUATOR, ACTUATOR_COMPONENT, i + 1, CLEARED)
                cleared = True
                continue
        width = det.hi[k, i] - det.lo[k, i] + law.threshold[i]
        mid = 0.5 * (det.hi[k, i] + det.lo[k, i])
        same_side = (r[i] - mid) * (a["level"][i] - mid) > 0.0  # the other side: a cleared fault's transient
        settled = t - a["level_since"][i] >= p.change_time - eps  # the level is an average again
        if alarm[i] and same_side and settled and abs(r[i] - a["level"][i]) > width:  # faulty, by another amount
            if a["change_since"][i] != a["change_since"][i]:
                a["change_since"][i] = t
            if t - a["change_since"][i] >= p.change_hold - eps:
                push_event(d, t, ACTUATOR, ACTUATOR_COMPONENT, i + 1, CHANGED)
                a["level"][i], a["change_since"][i], a["level_since"][i] = r[i], math.nan, t
        else:
            a["change_since"][i] = math.nan
            a["level"][i] = a["level"][i] + p.change_gain * (r[i] - a["level"][i])
    if cleared and a["detected"] and not a["window_open"] and not _any_isolated(a):
        _release(d, a, t)
    # a mismatch the band explains
    for i in range(3):
        if det.suspect[i] and not a["suspected"][i] and not a["isolated"][i]:
            a["suspected"][i] = 1
            push_event(d, t, ACTUATOR, ACTUATOR_COMPONENT, i + 1, SUSPECTED)


@jitable
def check_authority(t, tau, limit, p, d) -> None:
    """After the controller at time t: declare the fault beyond the actuator's authority (once) when an
    isolated channel's command tau (N, before saturation) has stayed beyond +-limit for
    p.authority_time while accommodating (d.act, `ACTUATOR_STATE`)."""
    a = d.act[0]
    if a["t_unrecoverable"] == a["t_unrecoverable"]:
        return
    for i in range(3):
        if a["detected"] and a["isolated"][i] and abs(tau[i]) > limit:
            if a["beyond_since"][i] != a["beyond_since"][i]:
                a["beyond_since"][i] = t
            if t - a["beyond_since"][i] >= p.authority_time - 1e-12:
                a["t_unrecoverable"], a["unrecoverable_channel"] = t, i + 1
                push_event(d, t, ACTUATOR, ACTUATOR_COMPONENT, i + 1, UNRECOVERABLE)
                return
        else:
            a["beyond_since"][i] = math.nan


@jitable
def _quiet(t, p, a, det) -> bool:
    """No channel outside its limits, nothing isolated or awaited, no sensor event within settle_time,
    and past the observer's start (settle_time): a period a fault-free model must explain."""
    if t < p.settle_time or t - a["last_sensor_event"] <= p.settle_time or a["window_open"] or _any_isolated(a):
        return False
    for i in range(3):
        if det.above_since[i] == det.above_since[i] or det.alarm_on[i]:
            return False
    return True


@jitable
def _mass_feasible(k, law, det) -> tuple[float, float]:
    """The platform-side masses dm_p (kg) for which every channel's residual at period k is inside
    the band without that mass's term, widened by the threshold (det.split: the band of every other
    term and phi_p's range); (-inf, inf) when no channel constrains it."""
    lo_m, hi_m = -math.inf, math.inf
    for i in range(3):
        r = det.residual[i]
        lo_c, hi_c = _channel_mass(r, det.split[k, 0, i], det.split[k, 1, i], det.split[k, 2, i],
                                   det.split[k, 3, i], law.threshold[i])  # fmt: skip
        lo_m, hi_m = max(lo_m, lo_c), min(hi_m, hi_c)
    return lo_m, hi_m


@jitable
def _channel_mass(r, lx, hx, pl, ph, thr) -> tuple[float, float]:
    """The masses m with r + phi m in [lx - thr, hx + thr] for some phi in [pl, ph] (an interval;
    unbounded when phi may vanish)."""
    lo, hi = lx - thr - r, hx + thr - r  # phi m must reach [lo, hi]
    if pl > 0.0:
        a, b = pl, ph
    elif ph < 0.0:
        a, b, lo, hi = -ph, -pl, -hi, -lo
    else:
        return -math.inf, math.inf
    return (lo / b if lo > 0.0 else lo / a), (hi / a if hi > 0.0 else hi / b)


@jitable
def _out_of_model(t, a, det, d) -> bool:
    """At the end of an isolation window: whether one platform-side mass explains every channel's
    residual over the window and over every quiet period before it (a plant parameter is constant:
    a fault that starts later is not explained by the mass that explains the time before it).  Outside the interval the band accepts, the first time: the verdict
    "out of model" (the band accepts the estimate from now on); inside it, after such a verdict:
    explained by the estimated model.  Either way nothing is isolated.  A second mass outside the
    accepted interval is not believed: that window is a fault's."""
    lo_m, hi_m = max(a["m_lo"], a["r_lo"]), min(a["m_hi"], a["r_hi"])  # the window's, and since the start
    if not (lo_m > -math.inf and hi_m < math.inf and lo_m <= hi_m):
        return False  # no mass explains every channel (or nothing constrains it): a fault
    outside = hi_m < det.payload[0] or lo_m > det.payload[1]
    if outside and not a["oom"]:
        a["oom"], a["t_oom"] = True, t
        det.payload[0], det.payload[1] = lo_m, hi_m
        push_event(d, t, MODEL, PAYLOAD, 0, OUT_OF_MODEL)
        return True
    return a["oom"] and not outside


@jitable
def _widen_ahead(k, p, det, d) -> None:
    """Widen next period's limits on channels whose residual is noisier than the design's: a reading
    rebuilt from the camera (and, meanwhile, the others) by the threshold of its measured noise; a
    reading dead-reckoned (no sensor left) without limit -- its residual says nothing."""
    if k + 1 >= det.lo.shape[0]:
        return
    if d.act[0]["oom"]:  # out of model: the band of the estimated platform-side mass
        j, m0, m1 = k + 1, det.payload[0], det.payload[1]
        for i in range(3):
            p0, p1 = det.split[j, 2, i], det.split[j, 3, i]
            c0, c1, c2, c3 = -p0 * m0, -p0 * m1, -p1 * m0, -p1 * m1
            det.lo[j, i] = det.split[j, 0, i] + min(min(c0, c1), min(c2, c3))
            det.hi[j, i] = det.split[j, 1, i] + max(max(c0, c1), max(c2, c3))
    cam = d.source[0] == 2 or d.source[1] == 2 or d.source[2] == 2
    for i in range(3):
        extra = 0.0
        if d.source[i] == 3:
            extra = math.inf
        elif d.source[i] == 2:
            extra = p.widen_camera[i]
        elif cam:
            extra = p.widen_coupled[i]
        if extra > 0.0:
            det.lo[k + 1, i] -= extra
            det.hi[k + 1, i] += extra


@jitable
def _any_isolated(a) -> bool:
    return a["isolated"][0] != 0 or a["isolated"][1] != 0 or a["isolated"][2] != 0


@jitable
def _release(d, a, t) -> None:
    if a["detected"]:
        a["detected"], a["t_off"] = False, t
        push_event(d, t, ACTUATOR, ACTUATOR_COMPONENT, 0, RELEASED)
