"""Actuator faults and disturbances (paper eqs 28-30, 48, 49).

Faults act on the actuator channel after saturation (eq 30: tau = tau_nominal + delta_tau);
each has a time profile beta(t - T_f) = 1 - exp(-nu (t - T_f)) for t >= T_f (eq 29, with
the minus sign the paper drops; nu -> inf is an abrupt fault, small nu an incipient one).
All applied-force terms are evaluated on the *true* plant state: they are physics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from deltaftc._jit import jitable
from deltaftc.sim.expr import Fn

FAULT_TYPES = ("expression", "bias", "loss_of_effectiveness", "stuck")


@jitable
def profile(t: float, onset: float, nu: float) -> float:
    """beta(t - T_f) of eq 29 (corrected sign); nu = inf gives a step."""
    if t < onset:
        return 0.0
    if math.isinf(nu):
        return 1.0
    return 1.0 - math.exp(-nu * (t - onset))


@dataclass(frozen=True)
class ActuatorFault:
    """One actuator fault.

    type: ``expression`` (delta_tau given per channel by expressions in q, qd, tau, t),
    ``bias`` (delta_tau = value on `channel`), ``loss_of_effectiveness`` (applied = (1-k) tau),
    ``stuck`` (applied = value).  `channel` is 1-based; expressions cover all three channels.
    """

    type: str
    onset: float
    nu: float = math.inf
    channel: int = 0
    value: float = 0.0
    exprs: tuple[Fn, Fn, Fn] | None = None
    texts: tuple[str, ...] = ()
    label: str = ""

    def channels(self) -> list[int]:
        """1-based channels this fault can affect."""
        if self.type == "expression":
            return [i + 1 for i, s in enumerate(self.texts) if s.strip() not in ("", "0", "0.0")]
        return [self.channel]

    def delta(self, t: float, env: dict[str, float], tau: np.ndarray) -> np.ndarray:
        """delta_tau (N) at time t; `env` holds t, q1..q3, qd1..qd3, tau1..tau3."""
        out = np.zeros(3)
        b = profile(t, self.onset, self.nu)
        if b == 0.0:
            return out
        if self.type == "expression":
            assert self.exprs is not None
            for i in range(3):
                out[i] = self.exprs[i](env)
        else:
            c = self.channel - 1
            if self.type == "bias":
                out[c] = self.value
            elif self.type == "loss_of_effectiveness":
                out[c] = -self.value * tau[c]
            elif self.type == "stuck":
                out[c] = self.value - tau[c]
        return b * out


@dataclass(frozen=True)
class Disturbance:
    """External disturbance d(q, qd, t) on the sliders (eq 49), always on."""

    exprs: tuple[Fn, Fn, Fn] | None = None
    texts: tuple[str, ...] = ()

    def force(self, env: dict[str, float]) -> np.ndarray:
        if self.exprs is None:
            return np.zeros(3)
        return np.array([f(env) for f in self.exprs])


@dataclass(frozen=True)
class FaultSet:
    actuator: tuple[ActuatorFault, ...] = ()
    disturbance: Disturbance = field(default_factory=Disturbance)

    @property
    def onset(self) -> float | None:
        """Earliest fault onset (s), or None for a fault-free scenario."""
        return min((f.onset for f in self.actuator), default=None)

    def faulty_channels(self) -> list[int]:
        return sorted({c for f in self.actuator for c in f.channels()})

    def evaluate(self, t: float, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(delta_tau, d): the actuator-fault force and the disturbance force, both in N."""
        env = {
            "t": t,
            "q1": q[0],
            "q2": q[1],
            "q3": q[2],
            "qd1": qd[0],
            "qd2": qd[1],
            "qd3": qd[2],
            "tau1": tau[0],
            "tau2": tau[1],
            "tau3": tau[2],
        }
        delta = np.zeros(3)
        for f in self.actuator:
            delta += f.delta(t, env, tau)
        return delta, self.disturbance.force(env)
