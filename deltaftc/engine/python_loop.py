"""The Python engine: the episode loop object by object (any controller, observer, sensor).

Each control period dt_c:
    encoder readings (MuJoCo sensors) + noise + faults, camera sample -> sensor diagnosis ->
    observer -> detector -> actuator decision -> controller -> saturation |tau| <= 100 N ->
    actuator fault -> disturbance -> MuJoCo.

Every stage is a function shared with the compiled engine (`deltaftc.engine.stages` and the
components' jitable functions); `PeriodLoop` is their order, each period cut in two at the
controller -- `sense(k)` (readings, diagnosis, model terms, observer, detector, actuator decision)
and `act(s, tau)` (the beyond-authority decision, saturation, faults, disturbance, locks, the
record's row, MuJoCo, health) -- so that `run_python` and a step-by-step caller (the Gymnasium
environment, `deltaftc.gym`) run the very same period.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deltaftc.engine.setup import Episode, LoopOutcome
from deltaftc.engine.stages import (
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
from deltaftc.sim.expr import VARIABLES
from deltaftc.sim.faults import fault_env, fault_forces, lock_targets
from deltaftc.sim.sensors import camera_step, read_encoders

_NAN3 = (np.nan, np.nan, np.nan)


@dataclass
class Sensed:
    """What `PeriodLoop.sense` leaves for the controller of period k (and for `act` to record)."""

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


class PeriodLoop:
    """The periods of one prepared episode (`deltaftc.engine.episode.prepare_episode`), each as
    `sense` then `act`; `outcome` is the loop's graded outcome."""

    def __init__(self, e: Episode):
        self.e = e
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


def run_python(e: Episode) -> LoopOutcome:
    """Run the episode's loop in Python; fills e.series and e.qpos and leaves the decisions in
    e.detector and e.diag."""
    loop = PeriodLoop(e)
    for k in range(e.n):
        s = loop.sense(k)
        if s is None:
            break
        loop.act(s, e.controller.control(s.t, s.est, s.ref, s.terms))
        if loop.done:
            break
        if e.progress is not None and (k + 1) % 100 == 0:
            e.progress(100)
    return loop.outcome()
