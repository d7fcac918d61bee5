"""Fault diagnosis: detect, classify (sensor / actuator) and isolate faults, and accommodate
sensor faults by reconstructing the faulty reading.

Two residuals:

* the observer residual LPF(M z_hat) (deltaftc.fdi.detection) reacts to actuator faults -- and
  also to a jump in an encoder reading, which the observer first takes for motion;
* the kinematic-consistency residual r_k = q_meas(t_s) - IK(p_cam(t_s)), computed at every
  camera sample t_s (the encoder reading is taken from a history buffer at the sample's
  exposure time, so the camera latency cancels).  An actuator fault leaves it at zero (the
  kinematics still hold); a faulty encoder i moves r_k,i only; a faulty camera moves every
  channel at once.

Decisions (every one is an event with time, class, component, channel):

* encoder channel i: |r_k,i| > kin_threshold for kin_hold consecutive camera samples (or a
  missing sample) -> sensor fault, encoder i.  With accommodation the reading is replaced by
  its reconstruction through the kinematics, from the camera alone -- never from the
  observer, whose estimate the faulty reading has just corrupted (feeding it back made the
  reconstruction unstable):
    - while the faulty encoder still delivers changing samples (bias, drift, gain, noise):
      y_i = q_meas,i - b_i, with b_i the kinematic residual low-passed (20 ms) over camera
      samples -- exact for a bias, it tracks a drift with a lag;
    - when it delivers nothing or a frozen value (dropout, freeze -- detected as NaN or as a
      bit-identical repeat, impossible for a live noisy encoder):
      y_i = IK_i(p_cam(t_s)) + v_i (t - t_s), v_i the camera-derived slider velocity.
  The observer channel is re-initialised at the switch (position = reconstruction,
  velocity = camera velocity) so the change of source is bumpless.
* encoder channel i: freeze_samples bit-identical consecutive readings -> sensor fault
  (a live encoder with noise never repeats exactly; a noise-free simulation should set
  freeze_samples high).
* camera: two or more channels at once, or no sample for camera_timeout -> sensor fault,
  camera; the camera is dropped (no more kinematic residual, no reconstruction: a faulty
  encoder is then dead-reckoned from the observer velocity).
* actuator: an observer-residual alarm that persists for confirm_time (the camera's
  latency plus three sample periods, 0 without a camera) with no sensor event in that
  window and none in the settle_time before it -> actuator fault on the channels over
  threshold.  This is what switches ftc_hinf's accommodation on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from deltaftc._jit import jitable
from deltaftc.errors import WorkspaceError
from deltaftc.fdi.detection import Detector
from deltaftc.model.robot import DeltaRobot
from deltaftc.sim.sensors import CameraParams


@dataclass(frozen=True)
class DiagnosisParams:
    kin_threshold: float = 5e-4  # m, on |q_meas - IK(p_cam)|
    kin_hold: int = 2  # consecutive camera samples over threshold
    confirm_time: float = -1.0  # s; < 0 = camera latency + 3 camera periods (0 without camera)
    settle_time: float = 0.15  # s after a sensor event during which observer alarms are its echo
    camera_timeout: float = -1.0  # s; < 0 = 4 camera periods
    freeze_samples: int = 3  # bit-identical consecutive readings = a stuck encoder (a live one is noisy)
    accommodate_sensors: bool = True


@dataclass
class Diagnoser:
    params: DiagnosisParams
    detector: Detector
    camera: CameraParams
    robot: DeltaRobot
    dt: float
    encoder_noise_std: float = 1.0  # a noise-free encoder repeats exactly: no freeze test then
    events: list[dict[str, Any]] = field(default_factory=list)
    encoder_faulty: np.ndarray = field(default_factory=lambda: np.zeros(3, bool))
    camera_ok: bool = True
    kin_residual: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))

    def __post_init__(self) -> None:
        self.camera_ok = self.camera.enabled
        period = 1.0 / self.camera.rate
        self.confirm = (
            self.params.confirm_time
            if self.params.confirm_time >= 0
            else (self.camera.latency + 3 * period if self.camera.enabled else 0.0)
        )
        self.timeout = self.params.camera_timeout if self.params.camera_timeout >= 0 else 4 * period
        self._hist_t: list[float] = []
        self._hist_y: list[np.ndarray] = []
        self._kin_count = np.zeros(3, int)
        self._last_cam: tuple[float, np.ndarray] | None = None
        self._last_delivery = 0.0
        self.actuator_state = new_actuator_state()
        self._decision = ActuatorDecision(
            float(self.confirm), float(self.params.settle_time), float(self.detector.params.isolation_window)
        )
        self._y_used = None
        self._last_valid = None
        self._prev_raw = np.full(3, np.nan)  # the previous raw reading
        self._frozen = np.zeros(3, bool)
        self._frozen_count = np.zeros(3, int)
        self._cam_q: tuple[float, np.ndarray] | None = None  # latest IK(p_cam)
        self.cam_velocity = np.zeros(3)
        self._offset = np.full(3, np.nan)

    # -- the actuator decision, as `decide_actuator` keeps it -----------------------------------
    @property
    def actuator_detected(self) -> bool:
        return bool(self.actuator_state["detected"][0])

    @property
    def t_detect(self) -> float | None:
        """Time of the confirmed actuator fault (None before)."""
        return float(self.actuator_state["t_detect"][0]) if self.actuator_detected else None

    @property
    def isolated(self) -> set[int]:
        """1-based channels isolated as faulty actuators."""
        return {i + 1 for i in range(3) if self.actuator_state["isolated"][0, i]}

    def decision(self) -> ActuatorDecision:
        """The parameter record `decide_actuator` reads."""
        return ActuatorDecision(
            float(self.confirm), float(self.params.settle_time), float(self.detector.params.isolation_window)
        )

    def record_actuator_events(self) -> None:
        """Log the confirmed actuator fault's event per channel (after `decide_actuator` confirmed it)."""
        s = self.actuator_state[0]
        for i in range(3):
            if s["channels"][i]:
                self._event(float(s["t_detect"]), "actuator", "actuator", i + 1, "observer residual")

    # -- events ---------------------------------------------------------------------------
    def _event(self, t: float, cls: str, component: str, channel: int | None, kind: str) -> None:
        self.events.append({"t": float(t), "class": cls, "component": component, "channel": channel, "type": kind})
        if cls == "sensor":
            self.actuator_state["last_sensor_event"][0] = t

    # -- the reading the controller uses ----------------------------------------------------
    def reading(
        self, t: float, y_raw: np.ndarray, qd_hat: np.ndarray, samples: list[tuple[float, np.ndarray]]
    ) -> np.ndarray:
        """Diagnose sensors at t and return the position reading to control with."""
        self._hist_t.append(t)
        self._hist_y.append(y_raw)
        if self._last_valid is None:
            self._last_valid = np.where(np.isnan(y_raw), 0.0, y_raw)
        missing = np.isnan(y_raw)
        frozen_counts(y_raw, self._prev_raw, self._frozen_count)
        self._frozen = self._frozen_count > 0
        stuck = (self._frozen_count >= self.params.freeze_samples) & (self.encoder_noise_std > 0)
        for i in np.nonzero(stuck & ~self.encoder_faulty)[0]:
            self.encoder_faulty[i] = True
            self._event(t, "sensor", "encoder", int(i) + 1, "frozen reading")
        for i in np.nonzero(missing & ~self.encoder_faulty)[0]:
            self.encoder_faulty[i] = True
            self._event(t, "sensor", "encoder", int(i) + 1, "missing samples")
        for t_s, p in samples:
            self._camera_sample(t, t_s, p)
        if (
            self.camera_ok
            and self.camera.enabled
            and t - self._last_delivery > self.timeout + 1e-12
            and t > self.timeout
        ):
            self.camera_ok = False
            self._event(t, "sensor", "camera", None, "no samples")
        y = np.where(missing, self._last_valid, y_raw)
        self._last_valid = y
        use_rec = self.encoder_faulty & (self.params.accommodate_sensors | missing)
        if use_rec.any():
            y = self._reconstruct(t, y, use_rec, qd_hat)
        self._y_used = y
        return y

    def _camera_sample(self, t: float, t_s: float, p: np.ndarray) -> None:
        self._last_delivery = t
        if not self.camera_ok:
            return
        if np.any(np.isnan(p)):
            return  # a missing camera sample; the timeout decides
        k = int(round((t_s - self._hist_t[0]) / self.dt))
        if not 0 <= k < len(self._hist_y):
            return
        try:
            q_cam = self.robot.inverse_kinematics(p)
        except WorkspaceError:
            self.camera_ok = False
            self._event(t, "sensor", "camera", None, "inconsistent position")
            return
        r = self._hist_y[k] - q_cam
        self.kin_residual = r
        period = 1.0 / self.camera.rate
        if self._cam_q is not None and t_s > self._cam_q[0]:
            v = (q_cam - self._cam_q[1]) / (t_s - self._cam_q[0])
            self.cam_velocity += period / (0.015 + period) * (v - self.cam_velocity)
        self._cam_q = (t_s, q_cam)
        a = period / (0.02 + period)
        for i in np.nonzero(self.encoder_faulty & ~np.isnan(r))[0]:
            self._offset[i] = r[i] if np.isnan(self._offset[i]) else self._offset[i] + a * (r[i] - self._offset[i])
        over = np.abs(r) > self.params.kin_threshold
        over &= ~self.encoder_faulty
        self._kin_count = np.where(over, self._kin_count + 1, 0)
        tripped = np.nonzero(self._kin_count >= self.params.kin_hold)[0]
        if len(tripped) >= 2:
            self.camera_ok = False
            self._event(t, "sensor", "camera", None, "kinematic residual on several channels")
        elif len(tripped) == 1:
            i = int(tripped[0])
            self.encoder_faulty[i] = True
            self._offset[i] = r[i]
            self._event(t, "sensor", "encoder", i + 1, "kinematic residual")
        if self.camera_ok:
            self._last_cam = (t_s, p)

    def _reconstruct(self, t: float, y: np.ndarray, mask: np.ndarray, qd_hat: np.ndarray) -> np.ndarray:
        y = y.copy()
        prev = self._y_used if self._y_used is not None else y
        raw = self._hist_y[-1]
        for i in np.nonzero(mask)[0]:
            alive = not np.isnan(raw[i]) and not self._frozen[i]
            if alive and not np.isnan(self._offset[i]):
                y[i] = raw[i] - self._offset[i]
            elif self.camera_ok and self._cam_q is not None:
                t_s, q_cam = self._cam_q
                y[i] = q_cam[i] + self.cam_velocity[i] * (t - t_s)
            else:
                y[i] = prev[i] + qd_hat[i] * self.dt  # dead reckoning: no camera left
        return y

    # -- actuator faults --------------------------------------------------------------------
    def actuator(self, t: float) -> None:
        """Classify observer-residual alarms at t (call after detector.update)."""
        d = self.detector
        if decide_actuator(t, self.decision(), d.alarm_on, d.over_threshold(), self.actuator_state[0]):
            self.record_actuator_events()


class ActuatorDecision(NamedTuple):
    """Parameter record of `decide_actuator`."""

    confirm: float  # s an alarm must persist
    settle_time: float  # s after a sensor event during which alarms are its echo
    isolation_window: float  # s after the detection during which more channels may be isolated


ACTUATOR_STATE = np.dtype(
    [
        ("detected", np.bool_),
        ("t_detect", np.float64),  # s (NaN before)
        ("candidate", np.float64),  # s the current alarm started (NaN: none)
        ("last_sensor_event", np.float64),  # s (-inf: none)
        ("isolated", np.int8, 3),  # 1 per isolated channel
        ("channels", np.int8, 3),  # 1 per channel named at the detection
    ],
    align=True,
)


def new_actuator_state() -> np.ndarray:
    """A fresh `ACTUATOR_STATE` record (an array of one)."""
    s = np.zeros(1, ACTUATOR_STATE)
    s["t_detect"] = s["candidate"] = math.nan
    s["last_sensor_event"] = -math.inf
    return s


@jitable
def decide_actuator(t, p, alarm_on, over, s) -> bool:
    """The actuator decision at t on record s (`ACTUATOR_STATE`, updated in place), given the
    detector's alarms and its channels over threshold: an alarm persisting for p.confirm with no
    sensor event in that window (nor p.settle_time before it) confirms an actuator fault on the
    channels over threshold (else on the alarmed ones).  Returns True at the confirmation."""
    if s["detected"]:
        if t - s["t_detect"] <= p.isolation_window:
            for i in range(3):
                if over[i]:
                    s["isolated"][i] = 1
        return False
    if not (alarm_on[0] or alarm_on[1] or alarm_on[2]):
        s["candidate"] = math.nan
        return False
    if s["candidate"] != s["candidate"]:  # NaN: the alarm starts now
        s["candidate"] = t
    if t - s["candidate"] < p.confirm - 1e-12:
        return False
    if s["last_sensor_event"] >= s["candidate"] - p.confirm - p.settle_time:
        s["candidate"] = t  # the echo of a sensor fault: restart the confirmation
        return False
    s["detected"] = True
    s["t_detect"] = t
    anyover = over[0] or over[1] or over[2]
    for i in range(3):
        named = over[i] if anyover else alarm_on[i]
        if named:
            s["channels"][i] = 1
            s["isolated"][i] = 1
    return True


@jitable
def frozen_counts(y, prev, count) -> None:
    """Count bit-identical consecutive readings per channel (a missing one, NaN, never repeats):
    count[i] grows while y[i] == prev[i], else restarts at 0; prev becomes y (both updated in place)."""
    for i in range(3):
        count[i] = count[i] + 1 if y[i] == prev[i] else 0
        prev[i] = y[i]
