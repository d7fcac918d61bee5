"""The Python engine's periods for a step-by-step caller.

`deltaftc.engine.python_loop.PeriodLoop` is the Python engine's control period cut in two at the
controller (`sense(k)`, then `act(s, tau)`), and `run_python` is its loop.  An outside policy chooses
the command between the two, so `Stepper` is that same `PeriodLoop` with the policy's side: `begin`,
`advance` (the action as the command, or added to the episode's controller's in residual mode), the
`view` the observation is made of, and `result` (the `EpisodeResult` as `run_episode` builds it).
A whole episode with a zero correction in residual mode is `run_episode(engine="python")` bit for
bit (tests/test_gym.py).
"""

from __future__ import annotations

import time
import traceback
from typing import NamedTuple

import numpy as np

from deltaftc.engine.episode import episode_record
from deltaftc.engine.python_loop import PeriodLoop, Sensed
from deltaftc.engine.setup import Episode
from deltaftc.record import EpisodeResult


class View(NamedTuple):
    """What a step-by-step caller reads after a period's first half (either stepper's `view`)."""

    k: int
    t: float
    y_raw: np.ndarray  # encoder reading (NaN: missing sample)
    y: np.ndarray  # the reading the built-in controllers use
    qd_hat: np.ndarray
    z_hat: np.ndarray
    residual: np.ndarray
    f_hat: np.ndarray
    j0: int  # camera samples j0..j1-1 delivered this period
    j1: int
    q_true: np.ndarray
    detected: bool


class Stepper(PeriodLoop):
    """One episode (`deltaftc.engine.episode.prepare_episode`) run period by period; ``residual``:
    `advance` adds the policy's action to the episode's controller's command."""

    def __init__(self, e: Episode, label: str, residual: bool = False):
        super().__init__(e)
        self.label, self.residual = label, bool(residual)
        self.k = -1
        self.s: Sensed | None = None
        self.traceback: str | None = None
        self.wall0 = time.perf_counter()

    def begin(self) -> bool:
        """The first half of period 0; False when the episode cannot start (`reason`)."""
        self.k, self.s = 0, self.sense(0)
        return self.s is not None

    def advance(self, a: np.ndarray) -> None:
        """The second half of the current period with the action a (direct: the command; residual:
        added to the controller's), then the next period's first half.  A controller that raises
        ends the episode as ``error`` (its traceback in `traceback`)."""
        s = self.s
        assert s is not None
        tau = a
        if self.residual:
            try:
                tau = np.asarray(self.e.controller.control(s.t, s.est, s.ref, s.terms), float) + a
            except Exception as exc:  # noqa: BLE001 - a plug-in's failure ends its episode, not the caller's loop
                self.traceback = traceback.format_exc()
                name = getattr(self.e.controller, "name", type(self.e.controller).__name__)
                self.stop(s.k - 1, "error", f"t={s.t:.3f} s: controller {name!r} raised {type(exc).__name__}: {exc}")
                return
        self.act(s, tau)
        k1 = s.k + 1
        if not self.done and k1 < self.e.n:
            self.s = self.sense(k1)
        self.k = k1

    def view(self) -> View:
        s = self.s
        assert s is not None
        return View(s.k, s.t, s.y_raw, s.y, s.est.qd, s.est.z, s.residual, np.asarray(s.est.f_hat, float), s.j0, s.j1,
                    s.q_true, bool(s.est.detected))  # fmt: skip

    def result(self, last: int | None = None) -> EpisodeResult:
        """The episode's record as `run_episode` returns it (periods 0..last-1)."""
        return episode_record(self.e, self.label, self.outcome(last), self.wall0, {"engine": "python", "gym": True},
                              copy=True)  # fmt: skip
