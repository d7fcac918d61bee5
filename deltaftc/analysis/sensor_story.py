"""The sensor side of an episode: is there one, which encoder channels it touches, and its
items -- each declared sensor fault with the decision that caught it, and each sensor decision
that matches no fault -- with their states over time.

Built from the episode's typed fault timeline (`deltaftc.analysis.timeline`) and the series
q / q_meas / q_used / kin_residual; used by the recording (series, state lanes), the videos
(wire boxes, overlay lines) and the figures (the sensor-fault figure).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from deltaftc.analysis.timeline import Timeline
from deltaftc.record import EpisodeResult


def has_sensor_story(r: EpisodeResult) -> bool:
    """Sensor faults declared or diagnosed, or a platform-position sensor delivering samples."""
    return (
        any(f.get("class") == "sensor" for f in r.faults)
        or any(e.get("class") == "sensor" for e in r.events)
        or ("kin_residual" in r.series and bool(np.isfinite(r["kin_residual"]).any()))
    )


def sensor_channels(r: EpisodeResult) -> set[int]:
    """Encoder channels (1-based) with a declared sensor fault or an encoder diagnosis event."""
    out = {c for f in r.faults if f.get("component") == "encoder" for c in f.get("channels", [])}
    out |= {e["channel"] for e in r.events if e.get("component") == "encoder" and e.get("channel")}
    return {int(c) for c in out if 1 <= int(c) <= 3}


@dataclasses.dataclass
class SensorItem:
    """One line of the sensor-fault story: a declared sensor fault (ground truth) with the
    diagnosis decision that caught it, or a sensor decision that matches no fault."""

    component: str  # "encoder" or "camera"
    channel: int | None  # encoder channel, or camera axis (1 = x); None: the camera as a whole
    kind: str  # fault type ("bias", ...) or "false alarm"
    onset: float | None  # None for a decision without a fault
    t_detect: float | None  # the decision that caught it
    t_channel: float | None  # the first decision on this encoder channel (it stays diagnosed after)
    accommodated: bool  # the loop used a reading other than the raw one after the decision


class SensorStory:
    """The sensor-fault side of an episode, from its timeline (declared faults, decisions) and
    the series q (true), q_meas (raw reading) and q_used (what the loop used).  A camera
    decision (the camera dropped) is the line of the camera fault it caught, or a false alarm
    of its own; encoders diagnosed after it are dead-reckoned."""

    def __init__(self, r: EpisodeResult, timeline: Timeline | None = None):
        self.r = r
        tl = timeline or Timeline.from_result(r)
        ev = [d for d in tl.decisions if d.cls == "sensor"]
        self.t_camera_drop = min((d.t for d in ev if d.component == "camera"), default=None)
        q, qm, qu = (r.series.get(x) for x in ("q", "q_meas", "q_used"))
        self.series = (q, qm, qu) if q is not None and qm is not None and qu is not None else None

        def first_on(comp: str, ch: int | None) -> float | None:
            return min((d.t for d in ev if d.component == comp and (comp == "camera" or d.channel == ch)), default=None)

        items: list[SensorItem] = []
        matched: set[int] = set()
        for f in tl.faults:
            if f.cls != "sensor":
                continue
            ch = int(f.channels[0])
            hits = [i for i, d in enumerate(ev) if d.matches(f)]
            matched |= set(hits)
            t_det = ev[hits[0]].t if hits else None
            items.append(
                SensorItem(f.component, ch, f.type or "fault", f.onset, t_det, first_on(f.component, ch), False)
            )
        seen: set[tuple[str, int | None]] = {
            (x.component, x.channel if x.component == "encoder" else None) for x in items
        }
        for i, d in enumerate(ev):  # decisions that match no declared fault: false alarms
            key = (d.component, d.channel if d.component == "encoder" else None)
            if i in matched or key in seen:
                continue
            seen.add(key)
            items.append(SensorItem(d.component, key[1], "false alarm", None, d.t, d.t, False))
        for it in items:
            it.accommodated = it.component == "encoder" and self._accommodated(it)
        self.items = sorted(items, key=lambda x: (x.component != "encoder", x.channel or 0, x.onset or 0.0))

    def _accommodated(self, it: SensorItem) -> bool:
        t = it.t_channel if it.t_channel is not None else it.t_detect
        if t is None or self.series is None or not it.channel:
            return False
        _, qm, qu = self.series
        k, c = int(round(t / self.r.dt)), it.channel - 1
        a, b = qm[k:, c], qu[k:, c]
        return bool(np.any(np.isnan(a) & np.isfinite(b)) or np.any(np.abs(a - b) > 1e-12))

    def __bool__(self) -> bool:
        return bool(self.items)

    @staticmethod
    def state(it: SensorItem, t: float) -> str:
        """'ok' (before the onset), 'active' (not diagnosed yet) or 'diagnosed' at time t."""
        eps = 1e-9
        if it.onset is not None and t < it.onset - eps:
            return "ok"
        if it.t_detect is not None and t >= it.t_detect - eps:
            return "diagnosed"
        if it.t_channel is not None and t >= it.t_channel - eps:
            return "diagnosed"  # this encoder was diagnosed (and reconstructed) before this fault
        return "active" if it.onset is not None else "ok"

    def channel_states(self, t: float) -> dict[int, str]:
        """Encoder channel -> 'active' / 'diagnosed' for the scene's wire boxes ('active' wins)."""
        out: dict[int, str] = {}
        for it in self.items:
            if it.component != "encoder" or not it.channel or not 1 <= it.channel <= 3:
                continue
            s = self.state(it, t)
            if s == "active" or (s == "diagnosed" and out.get(it.channel) != "active"):
                out[it.channel] = s
        return out
