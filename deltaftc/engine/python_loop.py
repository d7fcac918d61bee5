"""The Python engine: the episode loop object by object (any controller, observer, sensor).

Each control period dt_c:
    encoder readings (MuJoCo sensors) + noise + faults, camera sample -> sensor diagnosis ->
    observer -> detector -> actuator decision -> controller -> saturation |tau| <= 100 N ->
    actuator fault -> disturbance -> MuJoCo.

Every stage is a function shared with the compiled engine (`deltaftc.engine.stages` and the
components' jitable functions); this loop is their order.
"""

from __future__ import annotations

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
from deltaftc.model.robot import model_constants, mv
from deltaftc.sim.expr import VARIABLES
from deltaftc.sim.faults import fault_env, fault_forces, lock_targets
from deltaftc.sim.sensors import camera_step, read_encoders

_NAN3 = (np.nan, np.nan, np.nan)


def run_python(e: Episode) -> LoopOutcome:
    """Run the episode's loop in Python; fills e.series and e.qpos and leaves the decisions in
    e.detector and e.diag."""
    sc, plant, observer, controller, detector, diag = e.scenario, e.plant, e.observer, e.controller, e.detector, e.diag
    dt, sat, faults, t, n = sc.dt_control, sc.saturation, sc.faults, e.t, e.n
    ref_q, ref_qd, ref_qdd, ref_p = e.reference.q, e.reference.qd, e.reference.qdd, e.reference.p
    sens = e.sensors
    mdata, lay = plant.data, plant.layout()
    warnings = mdata.warning.number  # a view onto MjData's warning counters
    tau_prev = np.zeros(3)
    status, reason, last = "ok", None, n
    max_viol = max_tilt = 0.0
    ft, mc = faults.table, model_constants(e.robot)
    env, stack = [0.0] * len(VARIABLES), [0.0] * (len(ft.ops) + 1)
    delta, dist, active, held = np.zeros(3), np.zeros(3), np.zeros(3), np.full(3, np.nan)
    for k in range(n):
        tk = t[k]
        q_true, qd_true = plant.q, plant.qd
        y_raw = np.empty(3)
        read_encoders(sens, k, tk, plant.encoders(), y_raw)
        j0, j1 = camera_step(sens, k, tk, plant.platform_sensor()) if sens.camera_on else (0, 0)
        y = diag.reading(k, tk, y_raw, observer.qd_hat, sens.samples, j0, j1)
        try:
            terms = e.robot.model_terms(y)
        except Exception as exc:  # reading outside the model's domain: the episode has diverged
            status, reason, last = "diverged", model_failure_reason(tk, exc), k
            break
        switched = newly_faulty(diag.state)
        if k == 0:
            observer.reset(y)
        else:
            for i in range(3):
                if switched[i]:  # bumpless change of source: faulty reading -> reconstruction
                    observer.reset_channel(i, float(y[i]), float(diag.cam_velocity[i]))
            observer.update(y, tau_prev, terms, dt)
        qd_hat, z_hat = observer.qd_hat, observer.z_hat
        fault_est = mv(terms.f_M, *z_hat.tolist())
        residual = detector.update(k, tk, fault_est, qd_hat, tau_prev, terms)
        diag.actuator(k, tk)
        est = Estimate(
            y, qd_hat, z_hat, detector.estimate, diag.actuator_detected, diag.t_on, qd_true, diag.t_off,
            diag.t_unrecoverable,
        )  # fmt: skip
        tau_cmd = controller.control(tk, est, RefSample(ref_q[k], ref_qd[k], ref_qdd[k]), terms)
        diag.authority(tk, tau_cmd.tolist(), sat)
        tau_sat = np.array(saturate(tau_cmd, sat))
        p_true = plant.platform_pos
        fault_env(env, tk, q_true.tolist(), qd_true.tolist(), tau_sat.tolist(), p_true.tolist(), ft, mc)
        fault_forces(tk, env, tau_sat.tolist(), ft, stack, [0.0, 0.0, 0.0], delta, dist, active)
        lock_targets(tk, ft, q_true, held)
        p_cam = sens.samples.p[j1 - 1] if j1 > j0 else _NAN3
        row = LogRow(q_true, qd_true, y_raw, y, p_cam, diag.kin_residual, ref_q[k], ref_qd[k], qd_hat, z_hat,
                     fault_est, residual, tau_cmd, tau_sat, delta, dist, p_true, ref_p[k], plant.platform_vel,
                     active, lock_forces(q_true.tolist(), qd_true.tolist(), held, lay))  # fmt: skip
        log_row(e.series, k, row, terms.f_J)
        e.qpos[k] = mdata.qpos
        if not all_finite(tau_cmd.tolist(), qd_hat.tolist()):
            status, reason, last = "diverged", non_finite_reason(tk), k + 1
            break
        if not all_finite(delta.tolist(), dist.tolist()):  # a fault or disturbance expression is undefined here
            status, reason, last = "error", expression_error_reason(tk, faults, env), k + 1
            break
        plant.step(tau_sat, delta + dist, held)
        tau_prev = tau_sat
        if health_due(k, n):
            code, viol, tilt = plant_health(mdata.qpos, mdata.site_xpos, warnings, lay)
            max_viol, max_tilt = max(max_viol, viol), max(max_tilt, tilt)
            if code:
                status, reason, last = "diverged", health_reason(code, plant, viol, tilt, tk + dt), k + 1
                break
        if e.progress is not None and (k + 1) % 100 == 0:
            e.progress(100)
    return graded(
        LoopOutcome(status, reason, last, max_viol, max_tilt), faults, float(t[last - 1]) + dt if last else 0.0, diag
    )
