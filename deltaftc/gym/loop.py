"""The Python engine's control period cut in two at the controller, for a step-by-step caller.

`deltaftc.engine.python_loop.run_python` runs each period as one block: readings -> sensor
diagnosis -> observer -> detector -> actuator decision -> controller -> saturation -> actuator
fault -> disturbance -> MuJoCo.  An outside policy chooses the command *between* the actuator
decision and the saturation, so `Stepper` holds the same period as two calls on the same stage
functions, in the same order:

    sense(k)       readings, diagnosis, model terms, observer, detector, actuator decision
    act(k, tau)    saturation, faults, disturbance, locks, the record's row, MuJoCo, health

A period run as ``sense(k)`` then ``act(k, controller.control(...))`` is the Python engine's period
bit for bit (tests/test_gym.py holds a whole episode equal to `run_episode(engine="python")`).
`result` then builds the `EpisodeResult` as `run_episode` does.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from deltaftc.engine.episode import declared_faults
from deltaftc.engine.setup import Episode, LoopOutcome
from deltaftc.engine.stages import (
    PREPARED_SERIES,
    LogRow,
    all_finite,
    expression_error_reason,
    graded,
    health_due,
    health_reason,
    lock_forces,
    log_row,
    model_failure_reason,
    non_finite_reason,
    plant_health,
    saturate,
)
from deltaftc.fdi.diagnosis import newly_faulty
from deltaftc.interface import Estimate, RefSample
from deltaftc.model.robot import ModelTerms, model_constants, mv
from deltaftc.record import SERIES, EpisodeResult
from deltaftc.sim.expr import VARIABLES
from deltaftc.sim.faults import fault_env, fault_forces, lock_targets
from deltaftc.sim.sensors import camera_step, read_encoders

_NAN3 = (np.nan, np.nan, np.nan)


@dataclass
class Sensed:
    """What `Stepper.sense` leaves for the controller of period k (and for `act` to record)."""

    k: int
    t: float
    q_true: np.ndarray
    qd_true: np.ndarray
    y_raw: np.ndarray  # the encoder reading (NaN: a missing sample)
    y: np.ndarray  # the reading the built-in controllers use (reconstructed where a sensor is faulty)
    j0: int  # camera samples j0..j1-1 delivered this period
    j1: int
    terms: ModelTerms
    est: Estimate
    ref: RefSample
    fault_est: np.ndarray
    residual: np.ndarray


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


class Stepper:
    """One episode (`deltaftc.engine.episode.prepare_episode`) run period by period; ``residual``:
    `advance` adds the policy's action to the episode's controller's command."""

    def __init__(self, e: Episode, label: str, residual: bool = False):
        self.e, self.label, self.residual = e, label, bool(residual)
        self.k = -1
        self.s: Sensed | None = None
        self.traceback: str | None = None
        self.wall0 = time.perf_counter()
        self.tau_prev = np.zeros(3)
        self.status: str = "ok"
        self.reason: str | None = None
        self.last = e.n
        self.max_viol = self.max_tilt = 0.0
        self.env = [0.0] * len(VARIABLES)
        self.stack = [0.0] * (len(e.scenario.faults.table.ops) + 1)
        self.mc = model_constants(e.robot)
        self.delta, self.dist, self.active = np.zeros(3), np.zeros(3), np.zeros(3)
        self.held = np.full(3, np.nan)
        self.warnings = e.plant.data.warning.number  # a view onto MjData's warning counters
        self.lay = e.plant.layout()

    @property
    def done(self) -> bool:
        return self.status != "ok"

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

    def sense(self, k: int) -> Sensed | None:
        """The first half of period k; None when the reading is outside the model's domain (the
        episode has diverged: `status`, `reason`)."""
        e = self.e
        plant, observer, detector, diag, sens = e.plant, e.observer, e.detector, e.diag, e.sensors
        tk = float(e.t[k])
        q_true, qd_true = plant.q, plant.qd
        y_raw = np.empty(3)
        read_encoders(sens, k, tk, plant.encoders(), y_raw)
        j0, j1 = camera_step(sens, k, tk, plant.platform_sensor()) if sens.camera_on else (0, 0)
        y = diag.reading(k, tk, y_raw, observer.qd_hat, sens.samples, j0, j1)
        try:
            terms = e.robot.model_terms(y)
        except Exception as exc:  # reading outside the model's domain: the episode has diverged
            self.status, self.reason, self.last = "diverged", model_failure_reason(tk, exc), k
            return None
        switched = newly_faulty(diag.state)
        if k == 0:
            observer.reset(y)
        else:
            for i in range(3):
                if switched[i]:  # bumpless change of source: faulty reading -> reconstruction
                    observer.reset_channel(i, float(y[i]), float(diag.cam_velocity[i]))
            observer.update(y, self.tau_prev, terms, e.scenario.dt_control)
        qd_hat, z_hat = observer.qd_hat, observer.z_hat
        fault_est = mv(terms.f_M, *z_hat.tolist())
        residual = detector.update(k, tk, fault_est, qd_hat, self.tau_prev, terms)
        diag.actuator(k, tk)
        est = Estimate(
            y, qd_hat, z_hat, detector.estimate, diag.actuator_detected, diag.t_on, qd_true, diag.t_off,
            diag.t_unrecoverable,
        )  # fmt: skip
        r = e.reference
        ref = RefSample(r.q[k], r.qd[k], r.qdd[k])
        return Sensed(k, tk, q_true, qd_true, y_raw, y, j0, j1, terms, est, ref, fault_est, residual)

    def act(self, s: Sensed, tau_cmd: np.ndarray) -> np.ndarray:
        """The second half of period s.k with the command tau_cmd (N, before saturation); returns
        the saturated command.  Sets `status` when the episode ends here."""
        e = self.e
        plant, sc, k, tk = e.plant, e.scenario, s.k, s.t
        e.diag.authority(tk, tau_cmd.tolist(), sc.saturation)
        tau_sat = np.array(saturate(tau_cmd, sc.saturation))
        p_true = plant.platform_pos
        ft = sc.faults.table
        fault_env(self.env, tk, s.q_true.tolist(), s.qd_true.tolist(), tau_sat.tolist(), p_true.tolist(), ft, self.mc)
        fault_forces(tk, self.env, tau_sat.tolist(), ft, self.stack, [0.0, 0.0, 0.0], self.delta, self.dist,
                     self.active)  # fmt: skip
        lock_targets(tk, ft, s.q_true, self.held)
        p_cam = e.sensors.samples.p[s.j1 - 1] if s.j1 > s.j0 else _NAN3
        diag, r = e.diag, e.reference
        row = LogRow(s.q_true, s.qd_true, s.y_raw, s.y, p_cam, diag.kin_residual, r.q[k], r.qd[k], s.est.qd,
                     s.est.z, s.fault_est, s.residual, tau_cmd, tau_sat, self.delta, self.dist, p_true, r.p[k],
                     plant.platform_vel, self.active,
                     lock_forces(s.q_true.tolist(), s.qd_true.tolist(), self.held, self.lay))  # fmt: skip
        log_row(e.series, k, row, s.terms.f_J)
        e.qpos[k] = plant.data.qpos
        if not all_finite(tau_cmd.tolist(), s.est.qd.tolist()):
            self.status, self.reason, self.last = "diverged", non_finite_reason(tk), k + 1
            return tau_sat
        if not all_finite(self.delta.tolist(), self.dist.tolist()):
            self.status, self.reason = "error", expression_error_reason(tk, sc.faults, self.env)
            self.last = k + 1
            return tau_sat
        plant.step(tau_sat, self.delta + self.dist, self.held)
        self.tau_prev = tau_sat
        if health_due(k, e.n):
            code, viol, tilt = plant_health(plant.data.qpos, plant.data.site_xpos, self.warnings, self.lay)
            self.max_viol, self.max_tilt = max(self.max_viol, viol), max(self.max_tilt, tilt)
            if code:
                self.status = "diverged"
                self.reason = health_reason(code, plant, viol, tilt, tk + sc.dt_control)
                self.last = k + 1
        return tau_sat

    def stop(self, k: int, status: str, reason: str) -> None:
        """End the episode after period k for a reason of the caller's (an error bound, a plug-in's error)."""
        self.status, self.reason, self.last = status, reason, k + 1

    def outcome(self, last: int | None = None) -> LoopOutcome:
        """The loop's outcome as `run_python` returns it (graded: a locked slider is unrecoverable);
        ``last``: the periods run so far when the episode has not ended."""
        n = self.last if last is None else last
        out = LoopOutcome("ok" if self.status == "ok" else self.status, self.reason, n, self.max_viol, self.max_tilt)
        t_end = float(self.e.t[n - 1]) + self.e.scenario.dt_control if n else 0.0
        return graded(out, self.e.scenario.faults, t_end, self.e.diag)

    def result(self, last: int | None = None) -> EpisodeResult:
        """The episode's record as `run_episode` returns it (periods 0..last-1)."""
        e, sc = self.e, self.e.scenario
        outcome = self.outcome(last)
        n = outcome.last
        for name, limit in zip(PREPARED_SERIES, e.detector.alarm_limits(), strict=True):
            e.series[list(SERIES).index(name)] = limit
        return EpisodeResult(
            controller=self.label,
            scenario=sc.name,
            plant=sc.plant,
            seed=e.seed,
            dt=sc.dt_control,
            fault_time=sc.fault_time,
            faulty_channels=sc.faults.faulty_channels(),
            threshold=list(sc.detection.margin),
            t=e.t[:n].copy(),
            series={name: e.series[i, :n].copy() for i, name in enumerate(SERIES)},
            qpos=e.qpos[:n].copy(),
            status=outcome.status,
            reason=outcome.reason,
            t_detect=e.diag.t_detect,
            alarms=[(float(a), int(c)) for a, c in e.detector.alarms],
            events=list(e.diag.events),
            faults=declared_faults(sc),
            isolated_channels=sorted(e.diag.isolated),
            max_constraint_violation=outcome.max_violation,
            max_tilt=outcome.max_tilt,
            wall_time=time.perf_counter() - self.wall0,
            extra={"engine": "python", "gym": True},
        )
