"""The one small interface that controllers and observers share.

Per control period the episode loop does (paper §5-6, issue "fault episodes" §1):

    y = encoders + noise                      (what a real controller reads)
    terms = robot.model_terms(y)              (the controller's own analytical model)
    observer.update(y, tau_prev, terms, dt)   -> q_hat, qd_hat, z_hat (eq 51)
    detector.update(...)                      -> alarm, isolated channels
    tau = controller.control(t, y, est, ref, terms)
    tau_sat = clip(tau, +-100 N)              -> actuator fault -> disturbance -> MuJoCo

A new controller or observer is one new file implementing one of the ABCs below and a
line in its package's registry.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from deltaftc.model.robot import DeltaRobot, ModelTerms


@dataclass
class Estimate:
    """What the observer and the detector know at time t."""

    q: np.ndarray  # position used for control (the encoder reading, or its reconstruction)
    qd: np.ndarray  # observer velocity estimate x_hat_2
    z: np.ndarray  # lumped fault + uncertainty estimate z_hat_eq (m/s^2, eq 58)
    f_hat: np.ndarray | None = None  # detector's filtered force-domain estimate LPF(M z_hat) (N)
    detected: bool = False
    t_detect: float | None = None
    qd_true: np.ndarray | None = None  # only for oracle reference controllers (never the default)


@dataclass(frozen=True)
class RefSample:
    """Desired joint motion at one instant."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


class Observer(ABC):
    """State and unknown-input observer fed by position readings only."""

    name: ClassVar[str]
    Params: ClassVar[type]

    def __init__(self, robot: DeltaRobot, params: Any):
        self.robot, self.params = robot, params
        self.q_hat = np.zeros(3)
        self.qd_hat = np.zeros(3)
        self.z_hat = np.zeros(3)

    @abstractmethod
    def reset(self, y0: np.ndarray) -> None:
        """Initialise from the first reading (robot assumed at rest)."""

    @abstractmethod
    def update(self, y: np.ndarray, tau: np.ndarray, terms: ModelTerms, dt: float) -> None:
        """Advance over one control period in which `tau` was commanded; `y` is the new reading."""

    def reset_channel(self, i: int, q: float, qd: float) -> None:
        """Re-initialise channel i at a change of measurement source (bumpless switch)."""
        self.q_hat = self.q_hat.copy()
        self.qd_hat = self.qd_hat.copy()
        self.q_hat[i], self.qd_hat[i] = q, qd


class Controller(ABC):
    """Tracking controller: returns the (unsaturated) actuator force command in N."""

    name: ClassVar[str]
    Params: ClassVar[type]

    def __init__(self, robot: DeltaRobot, params: Any, dt: float):
        self.robot, self.params, self.dt = robot, params, dt

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Clear internal state (integrators) before an episode."""

    @abstractmethod
    def control(self, t: float, est: Estimate, ref: RefSample, terms: ModelTerms) -> np.ndarray:
        """Force command tau (N) from the estimate, the reference and the model terms at est.q."""
