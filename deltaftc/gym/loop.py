"""The Python engine's periods for a step-by-step caller.

`deltaftc.engine.python_loop.PeriodLoop` is the Python engine's control period cut in two at the
controller (`sense(k)`, then `act(s, tau)`), and `run_python` is its loop.  An outside policy chooses
the command between the two, so `Stepper` is that same `PeriodLoop` with the policy's side: `begin`,
`advance` (the action as the command, or added to the episode's controller's in residual mode), the
step's row (`deltaftc.gym.rows`, written by the same functions the compiled stepper compiles), and
`result` (the `EpisodeResult` as `run_episode` builds it).
A whole episode with a zero correction in residual mode is `run_episode(engine="python")` bit for
bit (tests/test_gym.py).
"""

from __future__ import annotations

import time
import traceback
from typing import Any

import numpy as np

from deltaftc.engine.episode import episode_record
from deltaftc.engine.python_loop import PeriodLoop, Sensed
from deltaftc.engine.setup import Episode
from deltaftc.gym.rows import ROW, write_step, write_view
from deltaftc.record import EpisodeResult


class Stepper(PeriodLoop):
    """One episode (`deltaftc.engine.episode.prepare_episode`) run period by period; ``residual``:
    `advance` adds the policy's action to the episode's controller's command.  ``row`` / ``action``:
    as `deltaftc.gym.compiled.CompiledStepper`'s."""

    def __init__(self, e: Episode, label: str, residual: bool = False, row: np.ndarray | None = None,
                 action: np.ndarray | None = None, batch: bool = False):  # fmt: skip
        super().__init__(e)
        self.label, self.residual = label, bool(residual)
        self.row = np.zeros(ROW) if row is None else row
        self.a = np.zeros(3) if action is None else action
        self._held, self._p_hold = np.full(3, np.nan), np.full(3, np.nan)
        self.k = -1
        self.s: Sensed | None = None
        self.traceback: str | None = None
        self.wall0 = time.perf_counter()

    def _sense(self, k: int) -> None:
        self.s = s = self.sense(k)
        if s is None:
            return
        e = self.e
        r = e.reference
        write_view(self.row, k, s.t, s.y_raw, s.y, self._held, r.q, r.qd, r.qdd, self.tau_prev, e.sensors.samples.p,
                   s.j0, s.j1, self._p_hold, r.p[0], s.est.qd, s.est.z, s.residual, np.asarray(s.est.f_hat, float),
                   s.q_true, bool(s.est.detected), e.diag.actuator_state["t_unrecoverable"][0])  # fmt: skip

    def begin(self) -> bool:
        """The first half of period 0; False when the episode cannot start (`reason`)."""
        self.k = 0
        self._sense(0)
        return self.s is not None

    def advance(self, a: Any = None) -> None:
        """The second half of the current period with the action a (None: the one in the action
        buffer; direct: the command; residual: added to the controller's), then the next period's
        first half.  A controller that raises ends the episode as ``error`` (its traceback in
        `traceback`)."""
        if a is not None:
            self.a[:] = a
        s = self.s
        assert s is not None
        tau = self.a.copy()
        if self.residual:
            try:
                tau = np.asarray(self.e.controller.control(s.t, s.est, s.ref, s.terms), float) + self.a
            except Exception as exc:  # noqa: BLE001 - a plug-in's failure ends its episode, not the caller's loop
                self.traceback = traceback.format_exc()
                name = getattr(self.e.controller, "name", type(self.e.controller).__name__)
                self.stop(s.k - 1, "error", f"t={s.t:.3f} s: controller {name!r} raised {type(exc).__name__}: {exc}")
                return
        self.act(s, tau)
        e = self.e
        write_step(self.row, s.k, e.series, e.scenario.dt_control, e.plant.q, e.reference.q)
        k1 = s.k + 1
        if not self.done and k1 < e.n:
            self._sense(k1)
        self.k = k1

    def result(self, last: int | None = None) -> EpisodeResult:
        """The episode's record as `run_episode` returns it (periods 0..last-1)."""
        return episode_record(self.e, self.label, self.outcome(last), self.wall0, {"engine": "python", "gym": True},
                              copy=True)  # fmt: skip
