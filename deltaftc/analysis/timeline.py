"""The fault timeline of an episode: typed events, built once from an `EpisodeResult`.

The record keeps its ground truth and its decisions as JSON-ready dicts (``r.faults``: the
declared faults; ``r.events``: the diagnosis' decisions), so metrics.json and the .npz stay
plain.  This module reads them into `DeclaredFault` and `Decision`, and tells the story in
time order as `TimelineEvent`\\ s of an `EventKind`:

    onset / sensor_onset    a declared actuator / sensor fault begins (ground truth)
    detection               the diagnosis confirms an actuator fault (the first: ``r.t_detect``), with
                            the channels it decided on and the residual alarms at that instant
    isolation               a channel isolated (named faulty) at the end of the isolation window
    changed                 an isolated channel's fault changed (a new fault on the same channel)
    diag_cleared            the diagnosis clears an isolated channel (its residual is back in the band)
    released                the accommodation is switched off (nothing left isolated)
    rearmed                 after an isolation, new alarms are new faults
    mismatch                a residual over +-threshold inside the fault-free band: suspected mismatch
    sensor                  a sensor fault diagnosed: an encoder reconstructed, the camera dropped
    accommodation           an FTC controller switches its compensation on (at the detection)
    alarm                   a later residual alarm (rising edge)
    diverged                the episode stopped
    error                   the episode stopped on a scenario expression undefined there (status "error")
    cleared                 an actuator fault window closes on a channel (ground truth, from the
                            ``fault_active`` series)
    unrecoverable           the episode is graded unrecoverable (a slider locked), at the lock's onset

`Timeline` also answers the states the viewers show: the actuator fault state at a time
(`actuator_state`), and the transitions of the actuator and sensor state lanes.  Figures,
recordings, videos and the metrics read the fault story from here.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from deltaftc.record import EpisodeResult

EPS = 1e-9  # s, time comparisons (times are multiples of the control period)


class EventKind(enum.Enum):
    """What happened; the order of the members breaks ties between events at the same time."""

    ONSET = "onset"
    SENSOR_ONSET = "sensor_onset"
    DETECTION = "detection"
    ISOLATION = "isolation"
    SENSOR = "sensor"
    ACCOMMODATION = "accommodation"
    ALARM = "alarm"
    CHANGED = "changed"
    DIAG_CLEARED = "diag_cleared"
    RELEASED = "released"
    REARMED = "rearmed"
    MISMATCH = "mismatch"
    DIVERGED = "diverged"
    ERROR = "error"
    CLEARED = "cleared"
    UNRECOVERABLE = "unrecoverable"

    @property
    def rank(self) -> int:
        return _RANK[self]


_RANK = {k: i for i, k in enumerate(EventKind)}
GROUND_TRUTH = (EventKind.ONSET, EventKind.SENSOR_ONSET)


@dataclass(frozen=True)
class DeclaredFault:
    """A fault the scenario declares (ground truth): an entry of ``r.faults``."""

    cls: str  # "actuator" or "sensor"
    component: str  # "actuator", "encoder" or "camera"
    channels: tuple[int | None, ...]  # 1-based; (None,) for the camera as a whole
    onset: float
    label: str = ""
    type: str | None = None  # sensor faults: "bias", "freeze", ...
    windows: tuple[tuple[float, float | None], ...] = ()  # [start, end) (None: to the end)

    @classmethod
    def from_record(cls, f: Mapping[str, Any]) -> DeclaredFault:
        onset = float(f["onset"])
        wins = tuple((float(a), None if b is None else float(b)) for a, b in (f.get("windows") or [[onset, None]]))
        return cls(
            cls=str(f.get("class", "actuator")),
            component=str(f.get("component", "actuator")),
            channels=tuple(f.get("channels") or ()),
            onset=onset,
            label=str(f.get("label") or ""),
            type=f.get("type"),
            windows=wins,
        )


@dataclass(frozen=True)
class Decision:
    """A diagnosis decision: an entry of ``r.events``."""

    t: float
    cls: str  # "actuator" or "sensor"
    component: str  # "actuator", "encoder" or "camera"
    channel: int | None
    type: str = ""  # what decided it ("observer residual", "kinematic residual", ...)

    @classmethod
    def from_record(cls, e: Mapping[str, Any]) -> Decision:
        return cls(
            t=float(e["t"]),
            cls=str(e.get("class", "")),
            component=str(e.get("component", "")),
            channel=e.get("channel"),
            type=str(e.get("type") or ""),
        )

    def matches(self, f: DeclaredFault) -> bool:
        """This decision names the declared fault `f`: at or after its onset, same class and
        component, and (but for the camera, which is dropped whole) one of its channels."""
        return self.t >= f.onset - 1e-12 and self.reports(f)

    def reports(self, f: DeclaredFault) -> bool:
        """This decision's class and component are f's and, for an encoder, its channel: an
        "encoder or camera" ambiguity reports a camera fault, or an encoder fault on its channel."""
        if self.cls != f.cls:
            return False
        if self.component == "encoder or camera":
            return f.component == "camera" or (
                f.component == "encoder" and (not self.channel or self.channel in f.channels)
            )
        if self.component != f.component:
            return False
        return f.cls != "sensor" or f.component == "camera" or self.channel in f.channels

    @property
    def names_component(self) -> str | None:
        """The component a sensor decision names unambiguously (None: an ambiguity, or not a sensor's)."""
        return self.component if self.cls == "sensor" and self.component in ("encoder", "camera") else None


@dataclass(frozen=True)
class TimelineEvent:
    """One event of the fault story.  Fields that a kind does not use keep their defaults.

    channels: the channels concerned (onset: the faulty channels; detection: those decided on;
    isolation, alarm: the one channel; sensor: the encoder channel, () for the camera);
    component: "actuator", "encoder" or "camera"; label: the declared fault's label;
    detail: the fault type (sensor_onset), what decided it (sensor), the reason (diverged);
    alarms: detection only, the residual channels that alarmed at that instant; isolated:
    detection only, the channels isolated at once; delay: detection only, the time since the
    first actuator onset; false_alarm: detection before (or without) an actuator fault."""

    t: float
    kind: EventKind
    channels: tuple[int | None, ...] = ()
    component: str | None = None
    label: str = ""
    detail: str = ""
    alarms: tuple[int, ...] = ()
    isolated: tuple[int, ...] = ()
    delay: float | None = None
    false_alarm: bool = False


def is_ftc(name: str, ctrl_type: str | None = None) -> bool:
    """FTC controllers switch their accommodation on at the detection time."""
    return name.startswith("ftc") or (ctrl_type or "").startswith("ftc")


def _sorted(events: list[TimelineEvent]) -> tuple[TimelineEvent, ...]:
    return tuple(sorted(events, key=lambda e: (e.t, e.kind.rank)))


def declared_onsets(r: EpisodeResult) -> tuple[TimelineEvent, ...]:
    """The declared faults as onset events, in time order; without declared faults,
    ``r.fault_time`` is an actuator onset on ``r.faulty_channels``."""
    out = []
    for f in map(DeclaredFault.from_record, r.faults):
        kind = EventKind.SENSOR_ONSET if f.cls == "sensor" else EventKind.ONSET
        out.append(TimelineEvent(f.onset, kind, f.channels, f.component, f.label, f.type or ""))
    if not r.faults and r.fault_time is not None:
        out.append(TimelineEvent(float(r.fault_time), EventKind.ONSET, tuple(r.faulty_channels), "actuator"))
    return _sorted(out)


@dataclass(frozen=True)
class Timeline:
    """The fault story of one episode (see the module docstring)."""

    controller: str
    t0: float  # first recorded step
    t_end: float  # last recorded step
    faults: tuple[DeclaredFault, ...]
    decisions: tuple[Decision, ...]
    events: tuple[TimelineEvent, ...]  # in time order
    actuator_onset: float | None  # first declared actuator fault (r.actuator_fault_time)
    t_detect: float | None  # actuator detection
    faulty_channels: tuple[int, ...]
    ftc: bool  # the controller accommodates at the detection
    diverged: bool

    @classmethod
    def from_result(cls, r: EpisodeResult, ftc: bool = False) -> Timeline:
        """The timeline of `r`; `ftc`: the controller accommodates (see `is_ftc`)."""
        t0 = float(r.t[0]) if len(r.t) else 0.0
        t_end = float(r.t[-1]) if len(r.t) else 0.0
        decisions = tuple(map(Decision.from_record, r.events))
        events = list(declared_onsets(r))
        tf = r.actuator_fault_time
        if r.t_detect is not None:
            td = float(r.t_detect)
            decided = tuple(d.channel for d in decisions if _is(d, "observer residual") and abs(d.t - td) < EPS)
            alarms = tuple(int(c) for a, c in r.alarms if abs(a - td) < EPS)
            events.append(
                TimelineEvent(
                    td,
                    EventKind.DETECTION,
                    channels=decided,
                    component="actuator",
                    alarms=alarms,
                    delay=None if tf is None else td - tf,
                    false_alarm=tf is None or td < tf,
                )
            )
            events += [
                TimelineEvent(float(a), EventKind.ALARM, (int(c),), "actuator") for a, c in r.alarms if a > td + 1e-12
            ]
        events += _later_decisions(decisions, r.t_detect, ftc, tuple(map(DeclaredFault.from_record, r.faults)))
        for d in decisions:
            if d.cls == "sensor":
                chans = (d.channel,) if d.channel is not None else ()
                events.append(TimelineEvent(d.t, EventKind.SENSOR, chans, d.component, detail=d.type))
        events += cleared_events(r)
        if r.status == "unrecoverable":
            events.append(TimelineEvent(declared_at(r.reason, t_end), EventKind.UNRECOVERABLE, detail=str(r.reason)))
        elif r.status == "error":
            events.append(TimelineEvent(t_end, EventKind.ERROR, detail=str(r.reason)))
        elif r.status != "ok":
            events.append(TimelineEvent(t_end, EventKind.DIVERGED, detail=str(r.reason)))
        return cls(
            controller=r.controller,
            t0=t0,
            t_end=t_end,
            faults=tuple(map(DeclaredFault.from_record, r.faults)),
            decisions=decisions,
            events=_sorted(events),
            actuator_onset=tf,
            t_detect=None if r.t_detect is None else float(r.t_detect),
            faulty_channels=tuple(int(c) for c in r.faulty_channels),
            ftc=ftc,
            diverged=r.status == "diverged",
        )

    def of(self, *kinds: EventKind) -> list[TimelineEvent]:
        """The events of these kinds, in time order."""
        return [e for e in self.events if e.kind in kinds]

    @property
    def onsets(self) -> list[TimelineEvent]:
        """The declared fault onsets (ground truth, the same for every controller of a scenario)."""
        return self.of(*GROUND_TRUTH)

    @property
    def detection(self) -> TimelineEvent | None:
        found = self.of(EventKind.DETECTION)
        return found[0] if found else None

    def actuator_state(self, t: float) -> str:
        """'none' (no actuator fault in the scenario), 'healthy', 'active', 'detected' or 'released'
        (the diagnosis cleared every isolated fault and released the accommodation) at time t."""
        if self.actuator_onset is None or not self.faulty_channels:
            return "none"
        if t < self.actuator_onset - EPS:
            return "healthy"
        if self.t_detect is not None and t >= self.t_detect - EPS:
            return "released" if self.released_at(t) is not None else "detected"
        return "active"

    def released_at(self, t: float) -> float | None:
        """When the accommodation was released, if it is released at time t (None: it is not)."""
        last = None
        for e in self.of(EventKind.RELEASED, EventKind.DETECTION):
            if e.t > t + EPS:
                break
            last = e.t if e.kind is EventKind.RELEASED else None
        return last

    def actuator_lane(self) -> list[tuple[float, str]]:
        """(time, state) transitions of the actuator fault state: nominal -> fault (undetected) ->
        fault detected (accommodating, for an FTC controller) -> diverged (or unrecoverable, at
        the declaration)."""
        out = [(self.t0, "nominal")]
        tf, td = self.actuator_onset, self.t_detect
        if tf is not None and (td is None or tf <= td):
            out.append((float(tf), "fault (undetected)"))
        if td is not None:
            out.append((td, "accommodating" if self.ftc else "fault detected"))
        for e in self.of(EventKind.RELEASED, EventKind.DETECTION):
            if e.t <= (td if td is not None else -1.0) + EPS:
                continue
            if e.kind is EventKind.RELEASED:
                out.append((e.t, "released (re-armed)"))
            elif out[-1][1] == "released (re-armed)":
                out.append((e.t, "accommodating" if self.ftc else "fault detected"))
        unrec = self.of(EventKind.UNRECOVERABLE)
        if unrec:
            out.append((unrec[0].t, "unrecoverable"))
        elif self.diverged:
            out.append((self.t_end, "diverged"))
        out.sort(key=lambda x: x[0])
        return out

    def sensor_lane(self) -> list[tuple[float, str]]:
        """(time, state) transitions of the sensors: ok -> sensor fault (undetected) at a declared
        onset -> "enc i reconstructed" / "camera dropped" as the diagnosis isolates them."""
        out = [(self.t0, "sensors ok")]
        onsets = sorted(f.onset for f in self.faults if f.cls == "sensor")
        diag = sorted(((d.t, i) for i, d in enumerate(self.decisions) if d.cls == "sensor"))
        changes = sorted([(t, 0, -1) for t in onsets] + [(t, 1, i) for t, i in diag], key=lambda x: (x[0], x[1]))
        pending, enc, cam = 0, [], False
        for t, kind, i in changes:
            if kind == 0:
                pending += 1
            else:
                pending = max(0, pending - 1)
                d = self.decisions[i]
                if d.component == "encoder":
                    enc.append(int(d.channel))
                else:
                    cam = True
            parts = []
            if enc:
                parts.append("enc " + ",".join(str(c) for c in sorted(set(enc))) + " reconstructed")
            if cam:
                parts.append("camera dropped")
            if pending:
                parts.insert(0, "sensor fault (undetected)")
            state = "; ".join(parts) or "sensors ok"
            if out and abs(out[-1][0] - t) < 1e-12:
                out[-1] = (t, state)
            else:
                out.append((t, state))
        return out


_KIND_OF = {
    "isolated": EventKind.ISOLATION,
    "changed": EventKind.CHANGED,
    "cleared": EventKind.DIAG_CLEARED,
    "released": EventKind.RELEASED,
    "re-armed": EventKind.REARMED,
    "suspected mismatch": EventKind.MISMATCH,
}


def _is(d: Decision, kind: str) -> bool:
    return d.cls == "actuator" and d.type == kind


def _later_decisions(
    decisions: tuple[Decision, ...], t_detect: float | None, ftc: bool, faults: tuple[DeclaredFault, ...]
) -> list[TimelineEvent]:
    """The actuator decisions besides the first detection: later detections (each a DETECTION, one
    per instant), isolation, changes, clearing, release, re-arming, suspected mismatch; and the
    accommodation's switch-ons (at the first detection, and at each detection after a release)."""
    out: list[TimelineEvent] = []
    on = False
    onsets = sorted(f.onset for f in faults if f.cls == "actuator")
    for t in sorted({round(d.t, 9) for d in decisions if _is(d, "observer residual")}):
        chans = tuple(d.channel for d in decisions if _is(d, "observer residual") and abs(d.t - t) < EPS)
        if t_detect is None or abs(t - t_detect) >= EPS:
            before = [o for o in onsets if o <= t + EPS]
            delay = (t - before[-1]) if before else None
            out.append(TimelineEvent(t, EventKind.DETECTION, chans, "actuator", delay=delay, false_alarm=not before))
    # the accommodation: on at a detection while off, off at a release
    for d in sorted((d for d in decisions if _is(d, "observer residual") or _is(d, "released")), key=lambda d: d.t):
        if _is(d, "observer residual") and not on:
            on = True
            if ftc:
                out.append(TimelineEvent(d.t, EventKind.ACCOMMODATION, component="actuator"))
        elif _is(d, "released"):
            on = False
    for d in decisions:
        kind = _KIND_OF.get(d.type) if d.cls == "actuator" else None
        if kind is not None:
            out.append(TimelineEvent(d.t, kind, (d.channel,) if d.channel else (), "actuator"))
    return out


def cleared_events(r: EpisodeResult) -> list[TimelineEvent]:
    """A ``cleared`` event per channel where the ``fault_active`` ground truth falls from 1 to 0."""
    if "fault_active" not in r.series or r.n < 2:
        return []
    on = np.nan_to_num(r["fault_active"]) > 0.5
    out = []
    for c in range(on.shape[1]):
        for k in np.flatnonzero(on[:-1, c] & ~on[1:, c]):
            out.append(TimelineEvent(float(r.t[k + 1]), EventKind.CLEARED, (c + 1,), "actuator"))
    return out


def declared_at(reason: str | None, default: float | None = None) -> float | None:
    """The time an unrecoverable episode was declared, from its reason ("t=2.000 s: ...")."""
    head = (reason or "").split(" s:", 1)[0]
    try:
        return float(head.removeprefix("t="))
    except ValueError:
        return default
