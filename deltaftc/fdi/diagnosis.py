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

* a channel over kin_threshold for kin_hold consecutive camera samples starts the signature
  test (fdi/README.md §4c): per hypothesis -- encoder i (r along e_i), camera axis a (the
  platform at p_cam - c e_a), no fault -- the weighted residual sum of squares over the
  samples since, against a chi-square limit; the one component that fits is named (encoder i,
  or the camera and its axis; nothing fits: the camera, several axes); an encoder and a camera
  axis that both fit are told apart by the observer residual (an encoder fault moves the
  robot) or reported ambiguous ("encoder or camera") after signature_window.  A faulty
  encoder (missing sample too) is accommodated: its reading is replaced by its reconstruction
  through the kinematics, from the camera alone -- never from the
  observer, whose estimate the faulty reading has just corrupted (feeding it back made the
  reconstruction unstable):
    - while the faulty encoder still delivers changing samples (bias, drift, gain, noise):
      y_i = q_meas,i - b_i, with b_i the kinematic residual low-passed (20 ms) over camera
      samples -- exact for a bias, it tracks a drift with a lag;
    - when it delivers nothing or a frozen value (dropout, freeze -- detected as NaN or as a
      bit-identical repeat, impossible for a live noisy encoder):
      y_i = IK_i(p_cam(t_s)) + v_i (t - t_s), v_i the camera-derived slider velocity.
  A faulty encoder that agrees with the camera again for kin_clear_time is cleared.
  The observer channel is re-initialised at the switch (position = reconstruction,
  velocity = camera velocity) so the change of source is bumpless.
* encoder channel i: freeze_samples bit-identical consecutive readings -> sensor fault
  (a live encoder with noise never repeats exactly; a noise-free simulation should set
  freeze_samples high).
* camera: named by the signature test, a frozen axis, or no sample for camera_timeout -> sensor
  fault, camera; the camera is dropped (no more kinematic residual, no reconstruction: a faulty
  encoder is then dead-reckoned from the observer velocity).
* actuator: an observer-residual alarm that persists for confirm_time (the camera's
  latency plus three sample periods, 0 without a camera) with no sensor event in that
  window and none in the settle_time before it -> actuator fault; its isolation, changes,
  clearing and re-arming: `deltaftc.fdi.actuator`.  This is what switches ftc_hinf's
  accommodation on (and off).

Both episode engines run the same jitable stages on the same state: `diagnose_reading` (the
sensor diagnosis of a period and the reading to control with), `newly_faulty` (the channels the
observer re-initialises) and `deltaftc.fdi.actuator.diagnose_actuator`.  Their
parameters are a `DiagnosisLaw`, their state a `DiagnosisState` (arrays, one `DIAGNOSIS_STATE`
record, the event log); `Diagnoser` builds both and reads the decisions back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from deltaftc._jit import jitable
from deltaftc.fdi.actuator import ActuatorDecision, check_authority, diagnose_actuator, new_actuator_state
from deltaftc.fdi.detection import Detector
from deltaftc.fdi.events import (
    AMBIGUOUS,
    CAMERA,
    CLEARED,
    COMPONENTS,
    ENCODER,
    ENCODER_OR_CAMERA,
    EVENT_CLASSES,
    EVENT_TYPES,
    FROZEN,
    INCONSISTENT,
    KINEMATIC,
    MAX_EVENTS,
    MISSING,
    NO_SAMPLES,
    SENSOR,
    SEVERAL,
    push_event,
)
from deltaftc.model.robot import DeltaRobot
from deltaftc.sim.sensors import CameraParams


@dataclass(frozen=True)
class DiagnosisParams:
    kin_threshold: float = 5e-4  # m, on |q_meas - IK(p_cam)|
    kin_hold: int = 2  # consecutive camera samples over threshold
    confirm_time: float = -1.0  # s; < 0 = camera latency + 3 camera periods (0 without camera)
    settle_time: float = 0.15  # s after a sensor event during which observer alarms are its echo
    camera_timeout: float = -1.0  # s; < 0 = 4 camera periods
    freeze_samples: int = 3  # bit-identical consecutive readings = a stuck encoder or camera (a live one is noisy)
    accommodate_sensors: bool = True
    signature_alpha: float = 1e-4  # chance that the signature test rejects the true component, per look
    signature_window: float = 0.1  # s of camera samples the test may take before it reports an ambiguity
    kin_clear_time: float = 0.1  # s a faulty encoder's kinematic residual stays under kin_threshold/2: cleared

    def __post_init__(self) -> None:
        if not self.kin_threshold > 0:
            raise ValueError(f"kin_threshold must be > 0 m, got {self.kin_threshold}")
        for name in ("kin_hold", "freeze_samples"):
            v = getattr(self, name)
            if not (1 <= v <= 10**6 and float(v).is_integer()):
                raise ValueError(f"{name} must be a whole number of samples >= 1, got {v}")
        if not self.settle_time >= 0:
            raise ValueError(f"settle_time must be >= 0 s, got {self.settle_time}")
        if not 0 < self.signature_alpha < 0.5:
            raise ValueError(f"signature_alpha must be in (0, 0.5), got {self.signature_alpha}")
        for name in ("signature_window", "kin_clear_time"):
            if not 0 < getattr(self, name) <= 10:
                raise ValueError(f"{name} must be in (0, 10] s, got {getattr(self, name)}")


class DiagnosisLaw(NamedTuple):
    """Parameter record of the jitable diagnosis stages (`diagnose_reading`, `diagnose_actuator`)."""

    kin_threshold: float
    kin_hold: int
    freeze_samples: int
    freeze_test: bool  # the encoders are noisy: a bit-identical repeat means a frozen encoder
    accommodate: bool
    camera_enabled: bool
    timeout: float  # s without a camera sample that drops the camera
    period: float  # s between camera samples
    dt: float  # s, control period
    d0: tuple  # (9,) the robot's p-independent rod offsets, row by row (inverse kinematics)
    nrm: tuple  # (9,) the robot's rail normals n_i, row by row
    l2: float  # rod length squared
    cam_var: float  # m^2, the camera's noise variance per axis (floored: the test needs a noise model)
    enc_var: float  # m^2, the encoders' noise variance
    cam_freeze_test: bool  # the camera is noisy: a bit-identical repeat means a frozen camera
    sig_samples: int  # camera samples the signature test takes before it reports an ambiguity
    chi: tuple  # (2 * (sig_samples + 1),) chi-square limits: [dof - 1][n] for dof 1, 2 per sample, n samples
    clear_time: float  # s: kin_clear_time
    decision: ActuatorDecision


DIAGNOSIS_STATE = np.dtype(
    [
        ("started", np.bool_),  # a reading has been diagnosed
        ("camera_ok", np.bool_),
        ("last_delivery", np.float64),  # s, the last camera delivery
        ("cam_t", np.float64),  # s, exposure time of the latest IK(p_cam) (NaN: none)
        ("n_events", np.int64),
        ("testing", np.bool_),  # a kinematic inconsistency is being attributed (the signature test)
        ("tripped", np.bool_),  # ... and it has passed kin_hold samples over the threshold
        ("sig_n", np.int64),  # camera samples in the test
        ("ambiguous", np.bool_),  # the test reported an ambiguity
    ]
)


class DiagnosisState(NamedTuple):
    """What the diagnosis carries from one period to the next (arrays, updated in place)."""

    scalars: np.ndarray  # DIAGNOSIS_STATE, one record
    hist: np.ndarray  # (n, 3) raw readings, one per period (read at each camera sample's exposure time)
    last_valid: np.ndarray  # the last reading with missing samples held
    prev_raw: np.ndarray  # the previous raw reading
    frozen_count: np.ndarray  # int: bit-identical repeats per channel
    faulty: np.ndarray  # bool: encoder channel diagnosed faulty
    reconstructed: np.ndarray  # bool: channel the observer already takes from its reconstruction
    kin_count: np.ndarray  # int: consecutive camera samples over the kinematic threshold
    kin_residual: np.ndarray  # the latest kinematic residual (NaN before the first)
    cam_q: np.ndarray  # the latest IK(p_cam)
    cam_velocity: np.ndarray  # camera-derived slider velocity
    offset: np.ndarray  # low-passed kinematic residual of a faulty encoder (NaN: none yet)
    y_used: np.ndarray  # the previous reading handed to the controller
    sig: np.ndarray  # (7,) the signature test's sums: encoders 1-3, camera axes x, y, z, no fault
    dyn_seen: np.ndarray  # bool (3,): the observer residual alarmed on the channel during the test
    cam_prev: np.ndarray  # (3,) the previous camera sample
    cam_frozen: np.ndarray  # int (3,): bit-identical consecutive camera samples per axis
    clear_since: np.ndarray  # (3,) s a faulty encoder agrees with the camera (NaN: not)
    source: np.ndarray  # int (3,): where this period's reading comes from -- 0 the encoder, 1 the encoder less
    #   its kinematic offset, 2 the camera, 3 dead reckoning
    ref_q: np.ndarray  # (n, 3) the reference's slider positions (the band's validity)
    events: np.ndarray  # (MAX_EVENTS, 5): t, class, component, channel (0: none), type (codes)
    act: np.ndarray  # ACTUATOR_STATE, one record


def new_diagnosis_state(n: int, camera_enabled: bool, ref_q: np.ndarray | None = None) -> DiagnosisState:
    """A fresh `DiagnosisState` for an episode of n periods along reference positions ref_q (n, 3)."""
    s = np.zeros(1, DIAGNOSIS_STATE)
    s["camera_ok"], s["cam_t"] = camera_enabled, math.nan
    nan3, i3, b3 = (lambda: np.full(3, np.nan)), (lambda: np.zeros(3, np.int64)), (lambda: np.zeros(3, np.bool_))
    return DiagnosisState(
        s, np.full((n, 3), np.nan), np.zeros(3), nan3(), i3(), b3(), b3(), i3(), nan3(), np.zeros(3), np.zeros(3),
        nan3(), np.zeros(3), np.zeros(7), b3(), nan3(), i3(), nan3(), i3(),
        np.full((n, 3), np.nan) if ref_q is None else np.ascontiguousarray(ref_q[:n], float), np.zeros((MAX_EVENTS, 5)), new_actuator_state(),
    )  # fmt: skip


@dataclass
class Diagnoser:
    """The diagnosis of one episode: its parameter record (`law`) and state (`state`), which both
    engines hand to the jitable stages, and the decisions read back from them."""

    params: DiagnosisParams
    detector: Detector
    camera: CameraParams
    robot: DeltaRobot
    dt: float
    encoder_noise_std: float = 1.0  # a noise-free encoder repeats exactly: no freeze test then
    n: int = 0  # periods of the episode (the length of the reading history)
    reference_q: np.ndarray | None = None  # (n, 3) the reference's slider positions

    def __post_init__(self) -> None:
        period = 1.0 / self.camera.rate
        self.confirm = (
            self.params.confirm_time
            if self.params.confirm_time >= 0
            else (self.camera.latency + 3 * period if self.camera.enabled else 0.0)
        )
        self.timeout = self.params.camera_timeout if self.params.camera_timeout >= 0 else 4 * period
        self.state = new_diagnosis_state(self.n, self.camera.enabled, self.reference_q)
        self.declared_mass = tuple(float(x) for x in self.detector.state.payload)  # before any verdict
        self.actuator_state = self.state.act
        r, p = self.robot, self.params
        dp = self.detector.params
        decision = ActuatorDecision(
            float(self.confirm), float(p.settle_time), float(dp.isolation_window), float(dp.clear_time),
            self.dt / (dp.change_time + self.dt), float(dp.change_time), float(dp.change_hold),
            float(dp.authority_time), dp.noise_widening(dp.reconstructed_noise_std), dp.noise_widening(dp.coupled_noise_std),
            float(dp.valid_error),
        )  # fmt: skip
        n_sig = max(int(p.kin_hold), int(math.ceil(p.signature_window * self.camera.rate - 1e-9)))
        self.law = DiagnosisLaw(
            float(p.kin_threshold), int(p.kin_hold), int(p.freeze_samples), bool(self.encoder_noise_std > 0),
            bool(p.accommodate_sensors), bool(self.camera.enabled), float(self.timeout), float(period), float(self.dt),
            tuple(float(x) for x in ((r.params.r - r.params.R) * r.u).ravel()), tuple(float(x) for x in r.n.ravel()), float(r.params.l**2),
            float(max(self.camera.noise_std, 1e-6) ** 2), float(max(self.encoder_noise_std, 1e-7) ** 2),
            bool(self.camera.noise_std > 0), n_sig, chi_limits(p.signature_alpha, n_sig), float(p.kin_clear_time),
            decision,
        )  # fmt: skip

    # -- the decisions, as the state holds them --------------------------------------------
    @property
    def encoder_faulty(self) -> np.ndarray:
        return self.state.faulty

    @property
    def camera_ok(self) -> bool:
        return bool(self.state.scalars["camera_ok"][0])

    @property
    def kin_residual(self) -> np.ndarray:
        return self.state.kin_residual

    @property
    def cam_velocity(self) -> np.ndarray:
        return self.state.cam_velocity

    @property
    def events(self) -> list[dict[str, Any]]:
        """The diagnosis events in the order they were decided (time, class, component, channel, type)."""
        rows = self.state.events[: int(self.state.scalars["n_events"][0])]
        return [
            {
                "t": float(t),
                "class": EVENT_CLASSES[int(c)],
                "component": COMPONENTS[int(m)],
                "channel": int(ch) or None,
                "type": EVENT_TYPES[int(k)],
            }
            for t, c, m, ch, k in rows
        ]

    @property
    def actuator_detected(self) -> bool:
        """Whether an actuator fault is diagnosed (and accommodated) now."""
        return bool(self.actuator_state["detected"][0])

    @property
    def t_detect(self) -> float | None:
        """Time of the episode's first actuator-fault detection (None: none)."""
        t = float(self.actuator_state["t_detect"][0])
        return None if math.isnan(t) else t

    @property
    def t_on(self) -> float | None:
        """Time the accommodation last switched on (None: never)."""
        t = float(self.actuator_state["t_on"][0])
        return None if math.isnan(t) else t

    @property
    def t_off(self) -> float | None:
        """Time the accommodation was last released (None: never)."""
        t = float(self.actuator_state["t_off"][0])
        return None if math.isnan(t) else t

    @property
    def isolated(self) -> set[int]:
        """1-based channels isolated as faulty actuators at some time of the episode."""
        return {i + 1 for i in range(3) if self.actuator_state["channels"][0, i]}

    # -- the stages, one period at a time (the Python engine) ------------------------------
    def reading(
        self, k: int, t: float, y_raw: np.ndarray, qd_hat: np.ndarray, samples: Any, j0: int, j1: int
    ) -> np.ndarray:
        """Diagnose the sensors at period k (time t) and return the position reading to control
        with; samples: the camera's `CameraSamples`, of which j0..j1-1 are delivered now."""
        y = np.empty(3)
        diagnose_reading(self.law, self.state, k, t, y_raw, qd_hat, samples, j0, j1, y)
        return y

    def actuator(self, k: int, t: float) -> None:
        """The actuator decisions at period k, time t (call after detector.update)."""
        d = self.detector
        diagnose_actuator(t, k, self.law.decision, d.law, d.state, self.state)

    def authority(self, t: float, tau, limit: float) -> None:
        """After the controller: the beyond-authority decision on its command tau (N, unsaturated)."""
        check_authority(t, tau, limit, self.law.decision, self.state)

    @property
    def out_of_model(self) -> dict[str, Any] | None:
        """The out-of-model verdict (None: none): its time, the parameter, the interval the estimate
        holds now and the declared one (kg, the platform-side mass over the model's: fdi/README.md)."""
        t = float(self.actuator_state["t_oom"][0])
        if math.isnan(t):
            return None
        est = [float(x) for x in self.detector.state.payload]
        return {
            "t": t,
            "parameter": "platform-side mass",
            "unit": "kg",
            "estimate": est,
            "declared": list(self.declared_mass),
        }

    @property
    def t_unrecoverable(self) -> float | None:
        """Time the fault was declared beyond the actuator's authority (None: not)."""
        t = float(self.actuator_state["t_unrecoverable"][0])
        return None if math.isnan(t) else t

    @property
    def unrecoverable_channel(self) -> int:
        """The 1-based channel declared beyond authority (0: none)."""
        return int(self.actuator_state["unrecoverable_channel"][0])


# -- the jitable stages ---------------------------------------------------------------------
@jitable
def inverse_kinematics(p, x) -> tuple[bool, tuple[float, float, float]]:
    """IK of the robot (`DeltaRobot.inverse_kinematics`; record p: d0, nrm, l2) at the platform
    position x: (every limb reaches it, q).  Dot products summed as numpy's einsum sums three
    terms (first + last, then the middle), so both agree bit for bit."""
    ok0, q0 = _limb_ik(p, x, 0)
    ok1, q1 = _limb_ik(p, x, 1)
    ok2, q2 = _limb_ik(p, x, 2)
    return ok0 and ok1 and ok2, (q0, q1, q2)


@jitable
def _limb_ik(p, x, i) -> tuple[bool, float]:
    a0, a1, a2 = x[0] + p.d0[3 * i], x[1] + p.d0[3 * i + 1], x[2] + p.d0[3 * i + 2]
    n0, n1, n2 = p.nrm[3 * i], p.nrm[3 * i + 1], p.nrm[3 * i + 2]
    dn = (a0 * n0 + a2 * n2) + a1 * n1
    disc = dn * dn - ((a0 * a0 + a2 * a2) + a1 * a1) + p.l2
    if not disc >= 0 or not math.isfinite(disc):
        return False, math.nan
    return True, -dn - math.sqrt(disc)


@jitable
def diagnose_reading(p, d, k, t, y_raw, qd_hat, cam, j0, j1, y) -> None:
    """The sensor diagnosis of period k (time t): the raw encoder reading y_raw, the camera samples
    j0..j1-1 of `cam` (a `CameraSamples`) delivered now; writes the reading to control with into y.
    Frozen and missing encoder samples, the kinematic residual of each camera sample, the camera
    timeout, and the reconstruction of a faulty encoder's reading (see the module docstring)."""
    s = d.scalars[0]
    for i in range(3):
        d.hist[k, i] = y_raw[i]
    if not s["started"]:
        s["started"] = True
        for i in range(3):
            d.last_valid[i] = 0.0 if math.isnan(y_raw[i]) else y_raw[i]
    frozen_counts(y_raw, d.prev_raw, d.frozen_count)
    if p.freeze_test:
        for i in range(3):
            if d.frozen_count[i] >= p.freeze_samples and not d.faulty[i]:
                d.faulty[i] = True
                push_event(d, t, SENSOR, ENCODER, i + 1, FROZEN)
    for i in range(3):
        if math.isnan(y_raw[i]) and not d.faulty[i]:
            d.faulty[i] = True
            push_event(d, t, SENSOR, ENCODER, i + 1, MISSING)
    for j in range(j0, j1):
        _camera_sample(p, d, t, cam.t[j], cam.k[j], cam.p[j])
    if s["camera_ok"] and p.camera_enabled and t - s["last_delivery"] > p.timeout + 1e-12 and t > p.timeout:
        _drop_camera(d, t, 0, NO_SAMPLES)
    rec = False
    for i in range(3):
        d.source[i] = 0
        y[i] = d.last_valid[i] if math.isnan(y_raw[i]) else y_raw[i]
        d.last_valid[i] = y[i]
        if d.faulty[i] and (p.accommodate or math.isnan(y_raw[i])):
            rec = True
    if rec:
        _reconstruct(p, d, k, t, y_raw, qd_hat, y)
    for i in range(3):
        d.y_used[i] = y[i]


def chi_limits(alpha: float, n: int) -> tuple[float, ...]:
    """The signature test's limits: the chi-square quantile 1 - alpha of dof x m degrees of
    freedom, for dof = 1, 2 (one or two consistency directions per sample) and m = 0..n samples,
    flattened [dof - 1][m] (m = 0: infinite)."""
    from scipy.stats import chi2  # a statistics library's quantile, not a hand-made one

    return tuple(math.inf if m == 0 else float(chi2.isf(alpha, dof * m)) for dof in (1, 2) for m in range(n + 1))


@jitable
def _camera_sample(p, d, t, t_s, ks, pc) -> None:
    """One delivered camera sample (exposure t_s at period ks, position pc) at time t: the camera's
    own checks (missing, frozen, out of reach), the kinematic residual, the clearing of faulty
    encoders that agree again, and the signature test that names the component (module docstring)."""
    s = d.scalars[0]
    s["last_delivery"] = t
    if not s["camera_ok"]:
        return
    if math.isnan(pc[0]) or math.isnan(pc[1]) or math.isnan(pc[2]):
        return  # a missing camera sample; the timeout decides
    if p.cam_freeze_test:
        frozen = 0
        for a in range(3):
            d.cam_frozen[a] = d.cam_frozen[a] + 1 if pc[a] == d.cam_prev[a] else 0
            d.cam_prev[a] = pc[a]
            if d.cam_frozen[a] >= p.freeze_samples:
                frozen = a + 1
        if frozen:
            _drop_camera(d, t, frozen, FROZEN)
            return
    ok, q_cam = inverse_kinematics(p, (pc[0], pc[1], pc[2]))
    if not ok:
        _drop_camera(d, t, 0, INCONSISTENT)
        return
    r = (d.hist[ks, 0] - q_cam[0], d.hist[ks, 1] - q_cam[1], d.hist[ks, 2] - q_cam[2])
    for i in range(3):
        d.kin_residual[i] = r[i]
    period = p.period
    if not math.isnan(s["cam_t"]) and t_s > s["cam_t"]:
        g = period / (0.015 + period)
        for i in range(3):
            v = (q_cam[i] - d.cam_q[i]) / (t_s - s["cam_t"])
            d.cam_velocity[i] = d.cam_velocity[i] + g * (v - d.cam_velocity[i])
    s["cam_t"] = t_s
    a = period / (0.02 + period)
    for i in range(3):
        d.cam_q[i] = q_cam[i]
        if d.faulty[i] and not math.isnan(r[i]):
            d.offset[i] = r[i] if math.isnan(d.offset[i]) else d.offset[i] + a * (r[i] - d.offset[i])
    # a faulty encoder that agrees with the camera again (live, within half the threshold) is cleared
    for i in range(3):
        if d.faulty[i] and abs(r[i]) <= 0.5 * p.kin_threshold and d.frozen_count[i] == 0:
            if d.clear_since[i] != d.clear_since[i]:  # agrees from now: its fault may have ended
                d.clear_since[i], d.offset[i] = t, r[i]
                d.act[0]["last_sensor_event"] = t  # the reading's jump at the end is its echo
            if t - d.clear_since[i] >= p.clear_time - 1e-12:
                d.faulty[i], d.offset[i], d.clear_since[i], d.kin_count[i] = False, math.nan, math.nan, 0
                push_event(d, t, SENSOR, ENCODER, i + 1, CLEARED)
        else:
            d.clear_since[i] = math.nan
    over = False
    for i in range(3):
        if abs(r[i]) > p.kin_threshold and not d.faulty[i]:
            d.kin_count[i] += 1
            over = True
        else:
            d.kin_count[i] = 0
        if d.kin_count[i] >= p.kin_hold:
            s["tripped"] = True
    if not s["testing"]:
        if not over:
            return
        s["testing"], s["tripped"], s["sig_n"], s["ambiguous"] = True, False, 0, False
        for i in range(3):
            d.dyn_seen[i] = False
            s["tripped"] = s["tripped"] or d.kin_count[i] >= p.kin_hold
        for h in range(7):
            d.sig[h] = 0.0
    elif not over and (not s["tripped"] or s["ambiguous"]):
        s["testing"] = False  # a blip under kin_hold samples, or an ambiguity that went away
        return
    d.act[0]["last_sensor_event"] = t  # observer alarms while the test runs are its component's echo
    _signature_sample(p, d, r, q_cam, pc)
    s["sig_n"] += 1
    if s["tripped"]:
        _signature_decide(p, d, t)


@jitable
def _drop_camera(d, t, axis, kind) -> None:
    """The camera is faulty (axis 1-3, 0: not one axis): no more kinematic residual."""
    d.scalars[0]["camera_ok"] = False
    d.scalars[0]["testing"] = False
    push_event(d, t, SENSOR, CAMERA, axis, kind)


@jitable
def _rod_row(p, i, q, x) -> tuple[float, float, float]:
    """Row i of dq/dp (the inverse-kinematics Jacobian) at slider position q, platform x:
    -s_i / (s_i . n_i), s_i = x + d0_i + q n_i the rod vector."""
    n0, n1, n2 = p.nrm[3 * i], p.nrm[3 * i + 1], p.nrm[3 * i + 2]
    s0, s1, s2 = x[0] + p.d0[3 * i] + q * n0, x[1] + p.d0[3 * i + 1] + q * n1, x[2] + p.d0[3 * i + 2] + q * n2
    sn = (s0 * n0 + s2 * n2) + s1 * n1
    return -s0 / sn, -s1 / sn, -s2 / sn


@jitable
def _ik_jacobian(p, q, x):
    a0 = _rod_row(p, 0, q[0], x)
    a1 = _rod_row(p, 1, q[1], x)
    a2 = _rod_row(p, 2, q[2], x)
    return a0, a1, a2


@jitable
def _quad(W, u, v) -> float:
    """u^T W v for a 3x3 W (row tuples)."""
    acc = 0.0
    for i in range(3):
        acc += u[i] * ((W[i][0] * v[0] + W[i][2] * v[2]) + W[i][1] * v[1])
    return acc


@jitable
def _weight(p, A, excluded):
    """W = Sigma^-1, Sigma = cam_var A A^T + diag(enc_var (+ 1 m^2 on an excluded channel)): the
    kinematic residual's noise model at the pose (an excluded encoder's channel carries no weight)."""
    S = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    for i in range(3):
        for j in range(3):
            S[i][j] = p.cam_var * ((A[i][0] * A[j][0] + A[i][2] * A[j][2]) + A[i][1] * A[j][1])
        S[i][i] += p.enc_var + (1.0 if excluded[i] else 0.0)
    c00 = S[1][1] * S[2][2] - S[1][2] * S[2][1]
    c01 = S[1][2] * S[2][0] - S[1][0] * S[2][2]
    c02 = S[1][0] * S[2][1] - S[1][1] * S[2][0]
    det = S[0][0] * c00 + S[0][1] * c01 + S[0][2] * c02
    w00, w01, w02 = (
        c00 / det,
        (S[0][2] * S[2][1] - S[0][1] * S[2][2]) / det,
        (S[0][1] * S[1][2] - S[0][2] * S[1][1]) / det,
    )
    w10, w11, w12 = (
        c01 / det,
        (S[0][0] * S[2][2] - S[0][2] * S[2][0]) / det,
        (S[0][2] * S[1][0] - S[0][0] * S[1][2]) / det,
    )
    w20, w21, w22 = (
        c02 / det,
        (S[0][1] * S[2][0] - S[0][0] * S[2][1]) / det,
        (S[0][0] * S[1][1] - S[0][1] * S[1][0]) / det,
    )
    return (w00, w01, w02), (w10, w11, w12), (w20, w21, w22)


@jitable
def _axis_rss(p, W, r, q_cam, pc, A, a) -> float:
    """The camera-axis-a hypothesis on one sample: the platform is at pc - c e_a, c fitted by two
    Gauss-Newton steps on the exact inverse kinematics; the weighted residual sum of squares left."""
    g = (-A[0][a], -A[1][a], -A[2][a])
    c = _quad(W, g, r) / _quad(W, g, g)
    for step in range(3):  # the residual left at c, then (twice) a Gauss-Newton step from it
        x = (pc[0] - (c if a == 0 else 0.0), pc[1] - (c if a == 1 else 0.0), pc[2] - (c if a == 2 else 0.0))
        ok, qx = inverse_kinematics(p, x)
        if not ok:
            return math.inf
        e = (r[0] - (qx[0] - q_cam[0]), r[1] - (qx[1] - q_cam[1]), r[2] - (qx[2] - q_cam[2]))
        if step == 2:
            return _quad(W, e, e)
        Ax = _ik_jacobian(p, qx, x)
        g = (-Ax[0][a], -Ax[1][a], -Ax[2][a])
        c = c + _quad(W, g, e) / _quad(W, g, g)
    return math.inf


@jitable
def _signature_sample(p, d, r, q_cam, pc) -> None:
    """Add one camera sample to the signature test's sums d.sig: per hypothesis, the weighted
    residual sum of squares the hypothesis leaves -- encoder i (r = b e_i, b free per sample),
    camera axis a (the platform at pc - c e_a, c free per sample), no fault (r = 0)."""
    A = _ik_jacobian(p, q_cam, pc)
    W = _weight(p, A, d.faulty)
    rr = _quad(W, r, r)
    for i in range(3):
        if d.faulty[i]:
            d.sig[i] = math.inf
        else:
            wr = (W[i][0] * r[0] + W[i][2] * r[2]) + W[i][1] * r[1]
            d.sig[i] += rr - wr * wr / W[i][i]
    for a in range(3):
        d.sig[3 + a] += _axis_rss(p, W, r, q_cam, pc, A, a)
    d.sig[6] += rr


@jitable
def _signature_decide(p, d, t) -> None:
    """The signature test's verdict after d.scalars' sig_n samples: the hypotheses the data do not
    reject (sum under the chi-square limit of its degrees of freedom); one encoder alone -> that
    encoder; camera axes only -> the camera (the axis if one); none -> the camera, on several axes
    (no single encoder explains it); an encoder and a camera axis -> the encoder if its observer
    residual alarmed meanwhile (an encoder fault moves the robot, a camera fault does not), else
    wait, and at signature_window report the ambiguity and test again."""
    s = d.scalars[0]
    m = 0
    for i in range(3):
        if not d.faulty[i]:
            m += 1
    n = s["sig_n"]
    if n < p.kin_hold or m == 0:
        return
    n_enc, enc, n_cam, cam = 0, 0, 0, 0
    if m == 1:  # one channel left: an encoder and the camera explain it alike
        for i in range(3):
            if not d.faulty[i]:
                n_enc, enc = 1, i
        n_cam = 3
    else:
        lim = p.chi[(m - 2) * (p.sig_samples + 1) + min(n, p.sig_samples)]
        for i in range(3):
            if not d.faulty[i] and d.sig[i] <= lim:
                n_enc += 1
                enc = i
        for a in range(3):
            if d.sig[3 + a] <= lim:
                n_cam += 1
                cam = a
    if n_enc == 1 and (n_cam == 0 or d.dyn_seen[enc]):
        s["testing"] = False
        d.faulty[enc] = True
        d.offset[enc] = d.kin_residual[enc]
        push_event(d, t, SENSOR, ENCODER, enc + 1, KINEMATIC)
    elif n_enc == 0:
        if n_cam == 0:
            _drop_camera(d, t, 0, SEVERAL)
        else:
            _drop_camera(d, t, cam + 1 if n_cam == 1 else 0, KINEMATIC)
    elif n >= p.sig_samples:
        if not s["ambiguous"]:
            s["ambiguous"] = True
            push_event(d, t, SENSOR, ENCODER_OR_CAMERA, enc + 1 if n_enc == 1 else 0, AMBIGUOUS)
        s["sig_n"] = 0
        for h in range(7):
            d.sig[h] = 0.0


@jitable
def _reconstruct(p, d, k, t, raw, qd_hat, y) -> None:
    """A faulty channel's reading from the camera: the live reading less its kinematic offset,
    else the latest IK(p_cam) carried forward at the camera velocity, else (no camera left)
    dead-reckoned from the previous reading at the observer's velocity."""
    s = d.scalars[0]
    for i in range(3):
        if not (d.faulty[i] and (p.accommodate or math.isnan(raw[i]))):
            continue
        prev = d.y_used[i] if k > 0 else y[i]
        alive = not math.isnan(raw[i]) and d.frozen_count[i] == 0
        if alive and not math.isnan(d.offset[i]):
            y[i], d.source[i] = raw[i] - d.offset[i], 1
        elif s["camera_ok"] and not math.isnan(s["cam_t"]):
            y[i], d.source[i] = d.cam_q[i] + d.cam_velocity[i] * (t - s["cam_t"]), 2
        else:
            y[i], d.source[i] = prev + qd_hat[i] * p.dt, 3  # dead reckoning: no camera left


@jitable
def newly_faulty(d) -> tuple[bool, bool, bool]:
    """The channels whose reading changed source since the last call (faulty, not yet
    reconstructed): the observer re-initialises them, bumpless."""
    out0 = d.faulty[0] and not d.reconstructed[0]
    out1 = d.faulty[1] and not d.reconstructed[1]
    out2 = d.faulty[2] and not d.reconstructed[2]
    for i in range(3):
        d.reconstructed[i] = d.faulty[i]
    return out0, out1, out2


@jitable
def frozen_counts(y, prev, count) -> None:
    """Count bit-identical consecutive readings per channel (a missing one, NaN, never repeats):
    count[i] grows while y[i] == prev[i], else restarts at 0; prev becomes y (both updated in place)."""
    for i in range(3):
        count[i] = count[i] + 1 if y[i] == prev[i] else 0
        prev[i] = y[i]
