"""The text overlay of a video frame: time, controller, the actuator fault state, one line per
sensor fault (with the raw and the used reading's error against the true slider position),
the tracking error, a legend and the top-view inset.  Its story is the episode's fault
timeline (`deltaftc.analysis.timeline`) and sensor story (`deltaftc.analysis.sensor_story`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from deltaftc.analysis.sensor_story import SensorStory
from deltaftc.analysis.timeline import EventKind
from deltaftc.viz import style
from deltaftc.viz.video.inset import TopViewInset
from deltaftc.viz.video.text import TextLayer

if TYPE_CHECKING:
    from deltaftc.viz.video.viewstate import ViewState

Line = tuple[str, tuple[int, int, int], bool]  # text, rgb, bold

WHITE, LIGHT, GREY = (255, 255, 255), (235, 235, 235), (200, 200, 200)
FALSE_ALARM_TEXT = (255, 200, 90)
HEALTHY_TEXT = (120, 230, 120)
DETECTED_TEXT = (255, 90, 80)
SENSOR_OK_TEXT = (150, 215, 150)
VALUE_TEXT = (225, 225, 225)


def _mm(x: float) -> str:
    """Metres as signed millimetres, 2 decimals, no "-0.00"."""
    v = round(x * 1e3, 2) + 0.0
    return f"{v:+6.2f}"


def sensor_lines(story: SensorStory, k: int, t: float) -> list[Line]:
    """The overlay's sensor lines at step k (time t): one per story item, plus raw/used vs true."""
    out = []
    dropped = story.t_camera_drop is not None and t >= story.t_camera_drop - 1e-9
    for it in story.items:
        s = story.state(it, t)
        if it.component == "encoder":
            name = f"encoder {it.channel}"
        else:
            name = "camera" + (f" {'xyz'[it.channel - 1]}" if it.channel and 1 <= it.channel <= 3 else "")
        if s == "ok":
            out.append((f"{name}: ok", SENSOR_OK_TEXT, False))
            continue
        if s == "active":
            out.append(
                (f"{name}: {it.kind} since {it.onset:.3f} s, undiagnosed", style.rgb255(style.SENSOR_ACTIVE), True)
            )
        else:
            t_d = it.t_detect if it.t_detect is not None else it.t_channel
            what = "FALSE ALARM" if it.onset is None else "DETECTED"
            if it.component == "camera":
                how = "dropped"
            elif not it.accommodated:
                how = "raw reading kept"
            elif dropped:
                how = "dead-reckoned"  # reconstructed from the observer velocity: no camera left
            else:
                how = "reconstructed"  # from the camera through the kinematics
            out.append((f"{name}: {what} {t_d:.3f} s, {how}", style.rgb255(style.SENSOR_DIAGNOSED), True))
        if it.component == "encoder" and story.series is not None:
            q, qm, qu = (float(x[k, it.channel - 1]) for x in story.series)
            raw = "no sample" if math.isnan(qm) else f"{_mm(qm - q)} mm"
            out.append((f"  vs true: raw {raw}, used {_mm(qu - q)} mm", VALUE_TEXT, False))
    return out


class Overlay:
    """The overlay of one EpisodeView's frames (its text layers are cached per frame size)."""

    def __init__(self, view: ViewState):
        self.v = view
        s = view.s
        self.text = TextLayer(s.height)
        self.legend_text = TextLayer(s.height, scale=0.8) if s.decorations else None
        self.diag_text = TextLayer(s.height, scale=0.8) if view.sensors else None
        self.inset = TopViewInset(view, self.legend_text) if self.legend_text is not None and s.inset else None
        self._err = np.linalg.norm(view.r["p"] - view.r["p_d"], axis=1)

    def sensor_lines(self, k: int, t: float) -> list[Line]:
        """The overlay's sensor lines (text, colour, bold) at step k, time t."""
        return sensor_lines(self.v.sensors, k, t)

    def status_line(self, t: float, state: str, compact: bool = False) -> tuple[str, tuple[int, int, int]]:
        """The actuator-fault status in `state` (EpisodeView.fault_state) at time t; compact: the
        shorter form of the diagnosis box ("actuator: ..." beside the sensor lines)."""
        tl = self.v.timeline
        ch = ",".join(str(c) for c in tl.faulty_channels)
        noun = "slider" if len(tl.faulty_channels) == 1 else "sliders"
        pre = "actuator: " if compact else ""
        td = tl.t_detect
        if state in ("none", "healthy"):
            what = "no fault" if state == "none" else "healthy"
            if td is not None and t >= td:
                return f"{pre}{what} - false alarm at {td:.3f} s", FALSE_ALARM_TEXT
            return f"{pre}{what}", GREY if state == "none" else HEALTHY_TEXT
        if state == "released":
            t_rel = tl.released_at(t)
            return f"{pre}fault cleared, accommodation released {t_rel:.3f} s (re-armed)", HEALTHY_TEXT
        if state == "active":
            onset = tl.actuator_onset
            if compact:
                return f"actuator {ch}: FAULT ACTIVE since {onset:.3f} s", style.rgb255(style.FAULT_ACTIVE)
            return f"FAULT ACTIVE ({noun} {ch}) since {onset:.3f} s", style.rgb255(style.FAULT_ACTIVE)
        det = tl.detection
        alarms = det.alarms if det is not None else ()  # the residual(s) that alarmed
        if compact:
            decided = det.channels if det is not None else ()
            where = ",".join(str(c) for c in (decided or alarms or tl.faulty_channels))
            return f"actuator {where}: DETECTED {td:.3f} s", DETECTED_TEXT
        where = f"alarm: slider {','.join(str(c) for c in alarms)}" if alarms else f"{noun} {ch}"
        return f"fault DETECTED at {td:.3f} s ({where})", DETECTED_TEXT

    def legend_lines(self) -> list[Line]:
        """What the scene's colours mean (only the ones this episode shows)."""
        v = self.v
        lines = [
            ("\u2014 desired path", style.rgb255(style.PATH), False),
            ("\u2014 end-effector trail", style.rgb255(style.TRAIL), False),
        ]
        if v.hl_full:
            lines.append(("\u25a0 faulty actuator: fault active", style.rgb255(style.FAULT_ACTIVE), False))
            if v.timeline.t_detect is not None:
                lines.append(("\u25a0 faulty actuator: detected", style.rgb255(style.FAULT_DETECTED), False))
        enc = [x for x in v.sensors.items if x.component == "encoder" and x.channel in v.enc_geom]
        if any(x.onset is not None and (x.t_detect is None or x.t_detect > x.onset) for x in enc):
            lines.append(("\u25a1 faulty encoder: undiagnosed", style.rgb255(style.SENSOR_ACTIVE), False))
        diag = [x for x in enc if x.t_detect is not None or x.t_channel is not None]
        if diag:
            what = "reconstructed" if any(x.accommodated for x in diag) else "diagnosed"
            lines.append((f"\u25a1 faulty encoder: {what}", style.rgb255(style.SENSOR_DIAGNOSED), False))
        if v.shapes:
            lines.append(("\u25a0 obstacle", style.rgb255(style.OBSTACLE), False))
        return lines

    def draw(self, frame: np.ndarray, k: int, t: float, state: str) -> None:
        """Blend the overlay of step k (frame time t, actuator fault `state`) into frame."""
        r, s = self.v.r, self.v.s
        head = r.controller
        unrec = self.v.timeline.of(EventKind.UNRECOVERABLE)
        if unrec and t >= unrec[0].t:
            head += f"  UNRECOVERABLE since {unrec[0].t:.3f} s"
        elif r.status == "diverged" and k == r.n - 1:
            head += f"  DIVERGED at {float(r.t[-1]) + r.dt:.3f} s"
        tline = f"t = {t:6.3f} s"
        sm = s.slowmo
        if sm is not None and sm[0] <= t < sm[1] and sm[2] != 1:
            tline += f"   slow motion \u00d7{sm[2]:g}" if sm[2] > 1 else f"   fast \u00d7{1 / sm[2]:g}"
        st, col = self.status_line(t, state)
        status = (st, col, state in ("active", "detected"))
        err = (f"tracking error {self._err[k] * 1e3:7.3f} mm", LIGHT, False)
        lines = [(head, WHITE, True), (tline, LIGHT, False)]
        m = max(3, int(6 * self.v.px))
        if self.diag_text is None:
            self.text.draw(frame, [*lines, status, err], m, m)
        else:  # the diagnosis (actuator and sensor lines) in a smaller box, top right
            lines.append(err)
            self.text.draw(frame, lines, m, m)
            diag = [
                (*self.status_line(t, state, compact=True), status[2]),
                *self.sensor_lines(k, float(r.t[k])),
            ]
            w0, h0 = self.text.size(lines)
            w1 = self.diag_text.size(diag)[0]
            if w0 + w1 + 3 * m <= s.width:
                self.diag_text.draw(frame, diag, -m, m)
            else:  # a narrow frame: below the first box
                self.diag_text.draw(frame, diag, m, m + h0 + max(1, m // 2))
        if self.legend_text is not None:
            self.legend_text.draw(frame, self.legend_lines(), m, -m, alpha=0.45)
        if self.inset is not None:
            self.inset.draw(frame, k, m)
