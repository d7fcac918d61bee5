"""Closed-loop frequency responses measured on the MuJoCo plant: bandwidth, compliance, noise gain.

Every number here comes from episodes of the real plant (`deltaftc.engine.episode.run_episode`),
with the controller's own model, the observer's velocity, the encoder noise, friction and the
100 N saturation -- nothing is linearised.  The operating point is stated with every number:

* **bandwidth** (rad/s): slider ``channel`` (default 1) follows a reference sine
  q_d = q_home + A sin(w t) about the home pose, the other sliders held; the reference's velocity
  is fed forward, its acceleration is not (the complementary sensitivity T(jw) that
  controllers/tuning.py defines).  |T(jw)| is the ratio of the true slider motion's Fourier
  coefficient at w to the reference's, over whole cycles after the loop settled.  The -3 dB
  bandwidth is the lowest frequency at which |T| falls below 1/sqrt(2), found on a log grid from
  `LOWEST` and refined by bisection in log w to 1 %.  Where |T| < 1/sqrt(2) already at `LOWEST`
  the loop is *friction-limited* at that amplitude (status, no number).
* **compliance** (m/N): the slider's error per newton of a sine force F sin(w t) on slider
  ``channel`` (an input disturbance), the reference at rest -- by default 5 N at 5 rad/s.
* **noise gain** (N/m): the RMS of the commanded force's fluctuation, at rest, per metre of the
  encoder noise's standard deviation (how much of the sensor noise the loop puts on the actuators).

The fault-free plant: the scenario ``fault_free``'s realistic plant, sensors, observer and
saturation, without its disturbance and faults.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from deltaftc.engine.episode import run_episode
from deltaftc.model.robot import DeltaRobot
from deltaftc.scenario.scenario import ControllerSpec, Scenario, load_scenario, parse_scenario
from deltaftc.scenario.trajectory import Reference

__all__ = [
    "AMPLITUDES",
    "LOWEST",
    "Bandwidth",
    "Plant",
    "bandwidth",
    "compliance",
    "frequency_response",
    "noise_gain",
]

AMPLITUDES = (1e-3, 3e-3)  # m, the reference sines' amplitudes the bandwidth is stated at
LOWEST, HIGHEST = 5.0, 1280.0  # rad/s, the sweep's range
HALF_POWER = 1.0 / math.sqrt(2.0)
SETTLE = 0.5  # s before the cycles that are measured (and at least two cycles)
CYCLES = 8  # cycles measured (and at least 0.5 s of them)
FORCE, FORCE_OMEGA = 5.0, 5.0  # N, rad/s: the compliance's input force


@dataclass(frozen=True)
class Bandwidth:
    """A measured -3 dB bandwidth: ``value`` in rad/s, or None with ``status`` saying why
    ("friction-limited": |T| < 1/sqrt 2 at the lowest frequency; "above range": not below it by
    the highest; "diverged": an episode of the sweep did not finish ok)."""

    value: float | None
    status: str
    amplitude: float  # m
    points: tuple[tuple[float, float], ...]  # (w rad/s, |T|) of every episode of the sweep

    def as_dict(self) -> dict[str, Any]:
        return {"value": self.value, "status": self.status, "amplitude": self.amplitude,
                "points": [list(p) for p in self.points]}  # fmt: skip


class Plant:
    """The fault-free plant the responses are measured on, for one robot (see the module docstring).

    ``base``: the scenario whose plant, sensors, observer and saturation are used (default
    ``fault_free``); its disturbance and faults are dropped."""

    def __init__(self, robot: DeltaRobot | None = None, base: Scenario | None = None):
        self.robot = robot or DeltaRobot.default()
        self.base = base or load_scenario("fault_free", self.robot)
        self.q0 = np.asarray(self.robot.q0, float)
        self.p0 = np.asarray(self.robot.params.p0, float)
        self.J0 = self.robot.jacobian(self.q0, self.p0)

    def scenario(self, duration: float, force: str | None = None, channel: int = 1) -> Scenario:
        """The fault-free scenario of ``duration`` s; ``force``: an expression in t (N) on slider ``channel``."""
        d = copy.deepcopy(self.base.raw)
        d["scenario"]["duration"] = duration
        d["scenario"]["name"] = f"{self.base.name}-sweep"
        d.pop("disturbance", None)
        d.pop("faults", None)
        if force is not None:
            d["disturbance"] = {"expr": [force if i == channel - 1 else "0" for i in range(3)]}
        return parse_scenario(d, f"{self.base.source} (frequency sweep)", self.robot)

    def reference(self, sc: Scenario, amplitude: float, omega: float, channel: int = 1) -> Reference:
        """Slider ``channel`` at q_home + A sin(w t), the others at home; no acceleration fed forward.
        The task-space series are the linearisation p_home + J (q - q_home) (recorded, not used)."""
        n = int(round(sc.duration / sc.dt_control))
        t = np.arange(n) * sc.dt_control
        q = np.tile(self.q0, (n, 1))
        qd = np.zeros((n, 3))
        q[:, channel - 1] += amplitude * np.sin(omega * t)
        qd[:, channel - 1] = amplitude * omega * np.cos(omega * t)
        return Reference(t, self.p0 + (q - self.q0) @ self.J0.T, qd @ self.J0.T, np.zeros((n, 3)), q, qd,
                         np.zeros((n, 3)))  # fmt: skip


def _window(omega: float, dt: float) -> tuple[float, float]:
    """(duration of the episode, start of the measured whole cycles) at w."""
    cycle = 2.0 * math.pi / omega
    cycles = max(CYCLES, math.ceil(0.5 / cycle))
    start = max(SETTLE, 2.0 * cycle)
    return math.ceil((start + cycles * cycle) / dt) * dt + dt, start


def _coefficient(t: np.ndarray, x: np.ndarray, omega: float, start: float) -> complex:
    cycle = 2.0 * math.pi / omega
    whole = start + math.floor((t[-1] - start) / cycle) * cycle
    m = (t >= start - 1e-9) & (t < whole - 1e-9)
    return complex(np.sum(x[m] * np.exp(-1j * omega * t[m])))


def frequency_response(plant: Plant, spec: ControllerSpec, amplitude: float, omega: float,
                       channel: int = 1) -> tuple[complex | None, str]:  # fmt: skip
    """T(jw) of the reference sine (module docstring) and the episode's status (None unless "ok")."""
    dur, start = _window(omega, plant.base.dt_control)
    sc = plant.scenario(dur)
    r = run_episode(sc, spec, robot=plant.robot, reference=plant.reference(sc, amplitude, omega, channel))
    if r.status != "ok":
        return None, r.status
    i = channel - 1
    y = _coefficient(r.t, r["q"][:, i] - plant.q0[i], omega, start)
    x = _coefficient(r.t, r["q_d"][:, i] - plant.q0[i], omega, start)
    return y / x, "ok"


def bandwidth(plant: Plant, spec: ControllerSpec, amplitude: float, channel: int = 1,
              rtol: float = 0.01) -> Bandwidth:  # fmt: skip
    """The -3 dB bandwidth of ``spec`` at reference amplitude ``amplitude`` (module docstring)."""
    points: list[tuple[float, float]] = []

    def mag(w: float) -> float | None:
        T, status = frequency_response(plant, spec, amplitude, w, channel)
        if T is None:
            return None
        points.append((w, abs(T)))
        return abs(T)

    w, m = LOWEST, mag(LOWEST)
    if m is None:
        return Bandwidth(None, "diverged", amplitude, tuple(points))
    if m < HALF_POWER:
        return Bandwidth(None, "friction-limited", amplitude, tuple(points))
    lo = w
    while True:
        w = lo * math.sqrt(2.0)
        if w > HIGHEST:
            return Bandwidth(None, "above range", amplitude, tuple(points))
        m = mag(w)
        if m is None:
            return Bandwidth(None, "diverged", amplitude, tuple(points))
        if m < HALF_POWER:
            break
        lo = w
    hi = w
    while hi / lo > 1.0 + rtol:
        mid = math.sqrt(lo * hi)
        m = mag(mid)
        if m is None:
            return Bandwidth(None, "diverged", amplitude, tuple(points))
        lo, hi = (mid, hi) if m >= HALF_POWER else (lo, mid)
    return Bandwidth(math.sqrt(lo * hi), "ok", amplitude, tuple(sorted(points)))


def compliance(plant: Plant, spec: ControllerSpec, force: float = FORCE, omega: float = FORCE_OMEGA,
               channel: int = 1) -> float | None:  # fmt: skip
    """|error| / |force| (m/N) of a sine force on slider ``channel``, the reference at rest; None
    when the episode did not finish ok."""
    dur, start = _window(omega, plant.base.dt_control)
    sc = plant.scenario(dur, force=f"{force!r}*sin({omega!r}*t)", channel=channel)
    r = run_episode(sc, spec, robot=plant.robot, reference=plant.reference(sc, 0.0, omega, channel))
    if r.status != "ok":
        return None
    i = channel - 1
    e = _coefficient(r.t, r["q"][:, i] - plant.q0[i], omega, start)
    f = _coefficient(r.t, r["dist"][:, i], omega, start)
    return abs(e) / abs(f) if abs(f) > 0 else None


def noise_gain(plant: Plant, spec: ControllerSpec, duration: float = 1.5) -> float | None:
    """RMS fluctuation of the commanded force (N, over the three sliders, after `SETTLE`) per metre
    of encoder-noise standard deviation, at rest; None without noise or when the episode failed."""
    std = plant.base.encoder_noise_std
    if not std > 0:
        return None
    sc = plant.scenario(duration)
    r = run_episode(sc, spec, robot=plant.robot, reference=plant.reference(sc, 0.0, 1.0))
    if r.status != "ok":
        return None
    tau = r["tau_cmd"][r.t >= SETTLE]
    return float(np.sqrt(np.mean(np.sum((tau - tau.mean(axis=0)) ** 2, axis=1)))) / std
