"""What the controller can measure: the slider encoders and a redundant platform-position
sensor (a camera or laser tracker), each with noise and injectable faults.

Encoders: MuJoCo `jointpos` sensors read every control period, plus Gaussian noise.
Camera: MuJoCo `framepos` of the platform site, sampled at `rate` (default 200 Hz) with its
own noise, delivered `latency` seconds later.

Sensor faults (declared as `[[faults.sensor]]`), on a channel from `onset` for `duration`:

    bias         reading + value                      (m)
    drift        reading + value * (t - onset)        (value in m/s)
    gain         reading * (1 + value)                (value dimensionless)
    freeze       the reading stuck at its value at onset
    noise_burst  reading + N(0, value^2)              (value in m)
    dropout      no sample (NaN): the sample is missing

For the camera `channel` is the axis (1 = x, 2 = y, 3 = z).

Both episode engines run the same stages: `sensor_draws` draws every random number of an episode
up front (noise, then the active noise bursts, reading after reading), `camera_schedule` says
which period takes and which delivers each camera sample (both depend on time only; together:
`sensor_streams`), and the jitable stages `read_encoders` and `camera_step` make a period's
readings, `faulted` applying the active faults to each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from deltaftc._jit import jitable

SENSOR_FAULT_TYPES = ("bias", "drift", "gain", "freeze", "noise_burst", "dropout")
SENSORS = ("encoder", "camera")
BIAS, DRIFT, GAIN, FREEZE, NOISE_BURST, DROPOUT = range(len(SENSOR_FAULT_TYPES))


@dataclass(frozen=True)
class SensorFault:
    sensor: str  # "encoder" or "camera"
    type: str
    channel: int  # 1-based: encoder channel, or camera axis
    onset: float
    duration: float = math.inf
    value: float = 0.0
    label: str = ""

    def active(self, t: float) -> bool:
        return self.onset <= t < self.onset + self.duration


@dataclass(frozen=True)
class CameraParams:
    enabled: bool = False
    rate: float = 200.0  # Hz
    noise_std: float = 2e-5  # m, per axis
    latency: float = 0.01  # s, from exposure to delivery


class SensorFaultTable(NamedTuple):
    """One sensor's faults as arrays (the record `faulted` reads), in declaration order."""

    kind: np.ndarray  # index into SENSOR_FAULT_TYPES
    channel: np.ndarray  # 0-based
    onset: np.ndarray  # s
    end: np.ndarray  # s, onset + duration
    value: np.ndarray


def fault_table(faults: tuple[SensorFault, ...]) -> SensorFaultTable:
    """The faults of one sensor as a `SensorFaultTable`."""
    return SensorFaultTable(
        np.array([SENSOR_FAULT_TYPES.index(f.type) for f in faults], np.int64),
        np.array([f.channel - 1 for f in faults], np.int64),
        np.array([f.onset for f in faults], float),
        np.array([f.onset + f.duration for f in faults], float),
        np.array([f.value for f in faults], float),
    )


class FreezeState(NamedTuple):
    """What a freeze fault holds: the reading at its first active sample, per fault."""

    value: np.ndarray  # (n_faults,)
    held: np.ndarray  # (n_faults,) bool: value is set


def freeze_state(n_faults: int) -> FreezeState:
    return FreezeState(np.zeros(n_faults), np.zeros(n_faults, np.bool_))


@jitable
def faulted(ft, t, x, burst, frz, out) -> None:
    """The reading x (3 channels, already noisy) with every fault of table ft active at t applied,
    into out; burst[j] is fault j's noise-burst draw for this reading, frz the `FreezeState`.
    NaN marks a missing sample."""
    for i in range(3):
        out[i] = x[i]
    for j in range(ft.kind.shape[0]):
        if not (ft.onset[j] <= t < ft.end[j]):
            continue
        c, kind = ft.channel[j], ft.kind[j]
        if kind == BIAS:
            out[c] += ft.value[j]
        elif kind == DRIFT:
            out[c] += ft.value[j] * (t - ft.onset[j])
        elif kind == GAIN:
            out[c] *= 1.0 + ft.value[j]
        elif kind == FREEZE:
            if not frz.held[j]:
                frz.value[j], frz.held[j] = x[c], True
            out[c] = frz.value[j]
        elif kind == NOISE_BURST:
            out[c] += burst[j]
        else:
            out[c] = math.nan


def _draw(faults: tuple[SensorFault, ...], t: float, std: float, always: bool, rng: np.random.Generator):
    """One reading's draws, in order: the noise (3, when std > 0 or `always`), then one per active burst."""
    noise = rng.normal(0.0, std, 3) if (std > 0 or always) else np.zeros(3)
    burst = np.zeros(len(faults))
    for j, f in enumerate(faults):
        if f.type == "noise_burst" and f.active(t):
            burst[j] = rng.normal(0.0, f.value)
    return noise, burst


def sensor_draws(
    faults: tuple[SensorFault, ...], times: np.ndarray, std: float, always: bool, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Every random number of a sensor's readings at `times`, drawn up front: (noise (m, 3),
    bursts (m, n_faults)), from rng in the order one reading after the other draws them."""
    m = len(times)
    if not any(f.type == "noise_burst" for f in faults):
        noise = rng.normal(0.0, std, (m, 3)) if (std > 0 or always) else np.zeros((m, 3))
        return noise, np.zeros((m, len(faults)))
    noise, burst = np.zeros((m, 3)), np.zeros((m, len(faults)))
    for k, t in enumerate(times):
        noise[k], burst[k] = _draw(faults, float(t), std, always, rng)
    return noise, burst


def camera_schedule(t: np.ndarray, params: CameraParams) -> tuple[np.ndarray, np.ndarray]:
    """(sample_of, delivered_to) for control periods at times t: sample_of[k] is the index of the
    sample taken at period k (-1: none) -- one every 1/rate s --, delivered_to[k] the number of
    samples delivered up to and including period k (a sample is delivered `latency` after it was taken)."""
    period = 1.0 / params.rate
    sample_of = np.full(len(t), -1, np.int64)
    delivered_to = np.zeros(len(t), np.int64)
    taken: list[float] = []
    next_sample, done = 0.0, 0
    for k, tk in enumerate(t):
        if tk >= next_sample - 1e-12:
            sample_of[k] = len(taken)
            taken.append(float(tk))
            next_sample += period
        while done < len(taken) and taken[done] + params.latency <= tk + 1e-12:
            done += 1
        delivered_to[k] = done
    return sample_of, delivered_to


class CameraSamples(NamedTuple):
    """The camera's samples of one episode: exposure time, period and position (filled as taken)."""

    t: np.ndarray  # (m,) s
    k: np.ndarray  # (m,) period index
    p: np.ndarray  # (m, 3) m, with noise and faults


class SensorStreams(NamedTuple):
    """Both sensors of one episode, every random number drawn up front (`sensor_streams`)."""

    enc_faults: SensorFaultTable
    enc_noise: np.ndarray  # (n, 3)
    enc_burst: np.ndarray  # (n, n_encoder_faults)
    enc_noisy: bool
    enc_freeze: FreezeState
    camera_on: bool
    cam_faults: SensorFaultTable
    cam_noise: np.ndarray  # (m, 3)
    cam_burst: np.ndarray  # (m, n_camera_faults)
    cam_freeze: FreezeState
    sample_of: np.ndarray  # (n,) sample taken at period k (-1: none)
    delivered_to: np.ndarray  # (n,) samples delivered up to period k
    samples: CameraSamples


def sensor_streams(
    t: np.ndarray,
    noise_std: float,
    encoder_faults: tuple[SensorFault, ...],
    camera: CameraParams,
    camera_faults: tuple[SensorFault, ...],
    seed: int,
) -> SensorStreams:
    """The sensors of an episode at period times t: the encoders' draws from default_rng(seed), the
    camera's from default_rng([seed, 1]) (a disabled camera samples and draws nothing)."""
    enc_noise, enc_burst = sensor_draws(encoder_faults, t, noise_std, False, np.random.default_rng(seed))
    if camera.enabled:
        sample_of, delivered_to = camera_schedule(t, camera)
    else:
        sample_of, delivered_to = np.full(len(t), -1, np.int64), np.zeros(len(t), np.int64)
    ks = np.nonzero(sample_of >= 0)[0]
    cam_noise, cam_burst = sensor_draws(camera_faults, t[ks], camera.noise_std, True, np.random.default_rng([seed, 1]))
    samples = CameraSamples(t[ks].copy(), ks.astype(np.int64), np.full((len(ks), 3), np.nan))
    return SensorStreams(
        fault_table(encoder_faults), enc_noise, enc_burst, bool(noise_std > 0), freeze_state(len(encoder_faults)),
        bool(camera.enabled), fault_table(camera_faults), cam_noise, cam_burst, freeze_state(len(camera_faults)),
        sample_of, delivered_to, samples,
    )  # fmt: skip


@jitable
def read_encoders(s, k, t, q, y) -> None:
    """The encoder reading of period k (time t) into y: the noise-free readings q, plus noise, then faults."""
    if s.enc_noisy:
        x = (q[0] + s.enc_noise[k, 0], q[1] + s.enc_noise[k, 1], q[2] + s.enc_noise[k, 2])
    else:
        x = (q[0], q[1], q[2])
    faulted(s.enc_faults, t, x, s.enc_burst[k], s.enc_freeze, y)


@jitable
def camera_step(s, k, t, p) -> tuple[int, int]:
    """The camera at period k (time t), p its noise-free platform position: takes the sample due
    now (noise, then faults, into s.samples), returns the samples (j0, j1) delivered now."""
    j = s.sample_of[k]
    if j >= 0:
        x = (p[0] + s.cam_noise[j, 0], p[1] + s.cam_noise[j, 1], p[2] + s.cam_noise[j, 2])
        faulted(s.cam_faults, t, x, s.cam_burst[j], s.cam_freeze, s.samples.p[j])
    j0 = s.delivered_to[k - 1] if k > 0 else 0
    return j0, s.delivered_to[k]
