"""What an episode engine runs on: the live objects of one episode (`Episode`) and what its loop
returns (`LoopOutcome`).  `deltaftc.engine.episode` builds them; both engines fill the same record."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from deltaftc.fdi.detection import Detector
from deltaftc.fdi.diagnosis import Diagnoser
from deltaftc.interface import Controller, Observer
from deltaftc.model.robot import DeltaRobot
from deltaftc.scenario.scenario import Scenario
from deltaftc.scenario.trajectory import Reference
from deltaftc.sim.plant import Plant
from deltaftc.sim.sensors import SensorStreams


@dataclass
class Episode:
    """One episode, ready to run: the plant at its initial state, the components reset, the record empty."""

    scenario: Scenario
    seed: int
    robot: DeltaRobot
    plant: Plant
    t: np.ndarray  # (n,) s, period start times
    reference: Reference
    sensors: SensorStreams  # both sensors, every random number drawn up front
    observer: Observer
    controller: Controller
    detector: Detector
    diag: Diagnoser
    series: np.ndarray  # (len(SERIES), n, 3): the record, series by series (stages.LOG_SERIES order)
    qpos: np.ndarray  # (n, nq): MuJoCo's qpos at the start of every period
    progress: Callable[[int], None] | None = None

    @property
    def n(self) -> int:
        return len(self.t)


@dataclass(frozen=True)
class LoopOutcome:
    """How the loop ended: status ("ok" / "diverged" / "unrecoverable"), the reason, the number of
    periods recorded, the largest loop-closure violation and tilt seen by the health checks and,
    for an unrecoverable episode, when that was declared (s)."""

    status: str
    reason: str | None
    last: int
    max_violation: float
    max_tilt: float
    declared: float | None = None
