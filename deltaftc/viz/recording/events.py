"""The fault timeline in a recording: the text of each event, its log level, the colours of the
state lanes and of the plots' event markers (`deltaftc.analysis.timeline` tells the story)."""

from __future__ import annotations

from deltaftc.analysis.timeline import EventKind, TimelineEvent
from deltaftc.viz import style

LEVEL = {
    EventKind.ONSET: "WARN",
    EventKind.SENSOR_ONSET: "WARN",
    EventKind.DETECTION: "WARN",
    EventKind.ISOLATION: "WARN",
    EventKind.SENSOR: "WARN",
    EventKind.ACCOMMODATION: "INFO",
    EventKind.ALARM: "DEBUG",
    EventKind.CHANGED: "WARN",
    EventKind.DIAG_CLEARED: "INFO",
    EventKind.RELEASED: "INFO",
    EventKind.REARMED: "DEBUG",
    EventKind.MISMATCH: "INFO",
    EventKind.DIVERGED: "ERROR",
    EventKind.ERROR: "ERROR",
    EventKind.CLEARED: "INFO",
    EventKind.UNRECOVERABLE: "ERROR",
}
STATE_COLORS = {
    "nominal": style.NOMINAL,
    "fault (undetected)": style.rgb255(style.FAULT_ACTIVE),
    "fault detected": style.rgb255(style.FAULT_DETECTED),
    "accommodating": style.ACCOMMODATING,
    "released (re-armed)": style.NOMINAL,
    "diverged": style.DIVERGED,
    "unrecoverable": style.DIVERGED,
}
# vertical markers in the plots: kind -> (name, colour, plots)
_ACTUATOR_PLOTS = ("task", "fault", "residual", "force")
_SENSOR_PLOTS = ("task", "sensor", "kin")
MARKERS = {
    EventKind.ONSET: ("fault onset", style.rgb255(style.FAULT_ACTIVE), _ACTUATOR_PLOTS),
    EventKind.DETECTION: ("detection", style.rgb255(style.FAULT_DETECTED), _ACTUATOR_PLOTS),
    EventKind.SENSOR_ONSET: ("sensor fault onset", style.rgb255(style.SENSOR_ACTIVE), _SENSOR_PLOTS),
    EventKind.SENSOR: ("sensor fault isolated", style.rgb255(style.SENSOR_DIAGNOSED), _SENSOR_PLOTS),
}


def _channels(chs: tuple[int | None, ...]) -> str:
    return ", ".join(str(c) for c in chs) or "-"


def event_text(e: TimelineEvent, controller: str = "") -> str:
    """One line of the event log; ground-truth onsets are the scenario's, the rest `controller`'s."""
    label = f" '{e.label}'" if e.label else ""
    who = f"{controller}: "
    if e.kind is EventKind.ONSET:
        return f"ACTUATOR FAULT ONSET{label} (faulty channels {_channels(e.channels)})"
    if e.kind is EventKind.SENSOR_ONSET:
        what = f"{e.component} {_channels(e.channels)}" if e.component == "encoder" else e.component
        return f"SENSOR FAULT ONSET{label}: {what} ({e.detail or '?'})"
    if e.kind is EventKind.DETECTION:
        late = "" if e.delay is None else f" +{1e3 * e.delay:.0f} ms"
        false = " FALSE ALARM (before the fault)" if e.false_alarm else ""
        chs = ", ".join(str(c) for c in sorted(set(e.channels or e.alarms))) or "?"
        iso = f", isolated: ch {', '.join(str(c) for c in e.isolated)}" if e.isolated else ""
        false = false if e.delay is not None or not e.false_alarm else " FALSE ALARM (no fault)"
        return f"{who}ACTUATOR FAULT DETECTED{late}{false} (alarm ch {chs}){iso}"
    if e.kind is EventKind.ISOLATION:
        return f"{who}actuator fault isolated to ch {e.channels[0]}"
    if e.kind is EventKind.CHANGED:
        return f"{who}ACTUATOR FAULT CHANGED on ch {e.channels[0]} (a new fault on an isolated channel)"
    if e.kind is EventKind.DIAG_CLEARED:
        return f"{who}actuator fault cleared on ch {e.channels[0]} (residual back in its fault-free band); re-armed"
    if e.kind is EventKind.RELEASED:
        return f"{who}accommodation released (no fault left isolated)"
    if e.kind is EventKind.REARMED:
        return f"{who}diagnosis re-armed: new alarms are new faults"
    if e.kind is EventKind.MISMATCH:
        return f"{who}suspected model mismatch on ch {e.channels[0]} (residual over +-threshold, inside the band)"
    if e.kind is EventKind.ACCOMMODATION:
        return f"{who}accommodation ON (compensates M z_hat)"
    if e.kind is EventKind.ALARM:
        return f"{who}alarm ch {e.channels[0]}"
    if e.kind is EventKind.SENSOR:
        if e.component == "encoder":
            ch = e.channels[0] if e.channels else None
            return f"{who}SENSOR FAULT isolated: encoder {ch} ({e.detail}); reading reconstructed (q_used)"
        return f"{who}SENSOR FAULT isolated: {e.component} ({e.detail}); {e.component} dropped"
    if e.kind is EventKind.CLEARED:
        return f"ACTUATOR FAULT CLEARED on channel {_channels(e.channels)} (its window closed)"
    if e.kind is EventKind.UNRECOVERABLE:
        return f"{who}UNRECOVERABLE: {e.detail}"
    if e.kind is EventKind.ERROR:
        return f"{who}EPISODE ERROR: {e.detail}"
    return f"{who}DIVERGED: {e.detail}"


def sensor_state_color(state: str) -> tuple[int, int, int]:
    """Colour of a sensor lane state (`Timeline.sensor_lane`)."""
    if state == "sensors ok":
        return style.NOMINAL
    if "undetected" in state:
        return style.rgb255(style.SENSOR_ACTIVE)
    if "camera" in state:
        return style.CAMERA_DROPPED
    return style.rgb255(style.SENSOR_DIAGNOSED)
