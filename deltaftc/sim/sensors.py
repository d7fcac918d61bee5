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
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

SENSOR_FAULT_TYPES = ("bias", "drift", "gain", "freeze", "noise_burst", "dropout")
SENSORS = ("encoder", "camera")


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


class _FaultChannelState:
    def __init__(self) -> None:
        self.frozen: dict[int, float] = {}


def apply_faults(
    faults: tuple[SensorFault, ...], t: float, x: np.ndarray, rng: np.random.Generator, state: _FaultChannelState
) -> np.ndarray:
    """Readings `x` (already noisy) with every active fault applied; NaN marks a missing sample."""
    out = x.copy()
    for i, f in enumerate(faults):
        c = f.channel - 1
        if not f.active(t):
            continue
        if f.type == "bias":
            out[c] += f.value
        elif f.type == "drift":
            out[c] += f.value * (t - f.onset)
        elif f.type == "gain":
            out[c] *= 1.0 + f.value
        elif f.type == "freeze":
            out[c] = state.frozen.setdefault(i, float(x[c]))
        elif f.type == "noise_burst":
            out[c] += rng.normal(0.0, f.value)
        elif f.type == "dropout":
            out[c] = math.nan
    return out


class Encoders:
    """Slider encoders: noise, then faults."""

    def __init__(self, noise_std: float, faults: tuple[SensorFault, ...], rng: np.random.Generator):
        self.noise_std, self.faults, self.rng = noise_std, faults, rng
        self._state = _FaultChannelState()

    def read(self, t: float, q_sensor: np.ndarray) -> np.ndarray:
        y = q_sensor + self.rng.normal(0.0, self.noise_std, 3) if self.noise_std > 0 else q_sensor.copy()
        if self.faults:
            y = apply_faults(self.faults, t, y, self.rng, self._state)
        return y


class Camera:
    """Platform position sensor at `rate` with `latency`: samples taken at k/rate, delivered later."""

    def __init__(self, params: CameraParams, faults: tuple[SensorFault, ...], rng: np.random.Generator):
        self.params, self.faults, self.rng = params, faults, rng
        self.period = 1.0 / params.rate
        self._next_sample = 0.0
        self._queue: deque[tuple[float, np.ndarray]] = deque()
        self._state = _FaultChannelState()

    def step(self, t: float, p_sensor: np.ndarray) -> list[tuple[float, np.ndarray]]:
        """Sample at t if due; return the samples (t_sample, p) delivered at t."""
        if not self.params.enabled:
            return []
        if t >= self._next_sample - 1e-12:
            p = p_sensor + self.rng.normal(0.0, self.params.noise_std, 3)
            if self.faults:
                p = apply_faults(self.faults, t, p, self.rng, self._state)
            self._queue.append((t, p))
            self._next_sample += self.period
        out = []
        while self._queue and self._queue[0][0] + self.params.latency <= t + 1e-12:
            out.append(self._queue.popleft())
        return out
