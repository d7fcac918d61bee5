"""The compiled control period, written once: its two halves, cut at the controller.

`deltaftc.engine.python_loop.PeriodLoop` is the Python engine's period as ``sense(k)`` then
``act(s, tau)``; this module is the same cut for compiled code, as two jitable functions on the
compiled engine's input records (`deltaftc.engine.kernel`):

    sense(k, ...) -> (code, s)   readings (encoders, camera), sensor diagnosis, model terms,
                                 observer, detector, actuator decision; `Sensed` for the rest
    law_input(s, det, dg)        what the controller's law reads of it (`deltaftc.interface.LawInput`)
    act(k, tau, s, ...) -> code  the beyond-authority decision, saturation, actuator faults,
                                 disturbance, locks, the record's row, MuJoCo's sub-steps, health

Both callers of the compiled period run these: the kernel's chunk loop (`kernel._make_chunk`: for
each period sense, law, act) and the Gymnasium environment's step (`deltaftc.gym.compiled`: act
with the policy's command, then the next period's sense).  A new stage is added here, once.

The observer's two functions are arguments (numba compiles one specialisation per observer), so
this module holds no closure and the on-disk cache keys it by its source like every other stage.
MuJoCo is called through `mj_call`, the intrinsic `kernel.install_intrinsics` binds into this
module's globals before anything here is compiled.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

from deltaftc._jit import jitable
from deltaftc.engine.stages import (
    LogRow,
    all_finite,
    health_due,
    lock_forces,
    log_row,
    plant_health,
    row3,
    saturate,
    vec3,
)
from deltaftc.fdi.actuator import check_authority, diagnose_actuator
from deltaftc.fdi.detection import detect, injection_force
from deltaftc.fdi.diagnosis import diagnose_reading, newly_faulty
from deltaftc.interface import LawInput, LawTerms
from deltaftc.model.robot import mv, terms_core
from deltaftc.sim.faults import fault_env, fault_forces, lock_targets
from deltaftc.sim.plant import apply_locks
from deltaftc.sim.sensors import camera_step, read_encoders

__all__ = ["DONE", "FAULT_NON_FINITE", "MODEL_FAILED", "NON_FINITE", "UNHEALTHY", "Sensed", "act", "law_input", "sense"]

# return codes of a compiled period (and of the kernel's chunk)
DONE, MODEL_FAILED, NON_FINITE, UNHEALTHY, FAULT_NON_FINITE = 0, 1, 2, 3, 4

mj_call: Any = None  # ``void fn(const mjModel*, mjData*)`` at an address: set by kernel.install_intrinsics
borrowed: Any = None  # records -> the same records, their arrays not reference-counted: kernel.install_intrinsics


class Sensed(NamedTuple):
    """What the first half of period k leaves for the controller and for the second half (3-tuples)."""

    q_true: Any  # m, the true slider positions (ground truth: logged, never shown to a controller)
    qd_true: Any  # m/s
    y: Any  # the reading the controller uses (reconstructed where a sensor is faulty)
    m: Any  # LawTerms of the model at y
    qd_hat: Any  # the observer's velocity estimate
    z_hat: Any  # its lumped-uncertainty estimate
    fe: Any  # N, M z_hat
    res: Any  # N, the detector's residual
    j0: int  # camera samples j0..j1-1 delivered this period
    j1: int


@jitable
def sense(k, mj, lay, inp, sen, obs, det, dg, log, w, observer_start, observer_step):
    """The first half of period k; returns (code, Sensed): DONE, or MODEL_FAILED (the reading is
    outside the model: the status record holds the model's error code and the reading)."""
    qpos, qvel, sens, st, x = mj.qpos, mj.qvel, mj.sensordata, log.status[0], obs.state
    sq, sd, ea, pa = lay.slider_qpos, lay.slider_dof, lay.encoder_adr, inp.platform_adr
    tk = inp.t[k]
    q_true = (qpos[sq[0]], qpos[sq[1]], qpos[sq[2]])
    qd_true = (qvel[sd[0]], qvel[sd[1]], qvel[sd[2]])
    # encoders (MuJoCo jointpos sensors), camera (framepos of the platform), diagnosis
    read_encoders(sen, k, tk, (sens[ea[0]], sens[ea[1]], sens[ea[2]]), w.y_raw)
    j0, j1 = 0, 0
    if sen.camera_on:
        j0, j1 = camera_step(sen, k, tk, (sens[pa], sens[pa + 1], sens[pa + 2]))
    diagnose_reading(dg.params, dg.state, k, tk, w.y_raw, x.qd, sen.samples, j0, j1, w.y)
    y = vec3(w.y)
    code, flat = terms_core(inp.model, y[0], y[1], y[2])
    _p, _sinv, J, M, Minv, G, L, K = flat
    m = LawTerms(J, inp.n, L, K, M, Minv, G)
    if code != 0:
        st["terms_error"] = code
        for i in range(3):
            st["y_fail"][i] = y[i]
        nan3 = (math.nan, math.nan, math.nan)
        return MODEL_FAILED, Sensed(q_true, qd_true, y, m, nan3, nan3, nan3, nan3, j0, j1)
    switched = newly_faulty(dg.state)
    if k == 0:
        observer_start(obs.params, x, y)
    else:
        for i in range(3):
            if switched[i]:  # bumpless change of source: faulty reading -> reconstruction
                x.q[i], x.qd[i] = y[i], dg.state.cam_velocity[i]
        observer_step(obs.params, x, y, (w.tau_prev[0], w.tau_prev[1], w.tau_prev[2]), m, inp.dt)
    qd_hat, z_hat = vec3(x.qd), vec3(x.z)
    fe = mv(M, z_hat[0], z_hat[1], z_hat[2])
    inj = injection_force(k, inp.dt, M, L, J, inp.n, G, vec3(w.tau_prev), det.state.prev_qd, qd_hat)
    rose = detect(k, tk, fe, inj, qd_hat, det.params, det.state)
    for i in range(3):
        if rose[i]:
            na = st["n_alarms"]
            if na < log.alarms.shape[0]:
                log.alarms[na, 0], log.alarms[na, 1] = k, i + 1
            st["n_alarms"] = na + 1
    res = vec3(det.state.residual)
    diagnose_actuator(tk, k, dg.params.decision, det.params, det.state, dg.state)
    return DONE, Sensed(q_true, qd_true, y, m, qd_hat, z_hat, fe, res, j0, j1)


@jitable
def law_input(s, det, dg):
    """The controller's input of a sensed period (`deltaftc.interface.LawInput`)."""
    a = dg.state.act[0]
    return LawInput(
        s.y,
        s.qd_hat,
        s.z_hat,
        vec3(det.state.estimate),
        s.fe,
        a["detected"],
        a["t_on"],
        a["t_off"],
        s.qd_true,
        a["t_unrecoverable"],
    )


@jitable
def act(k, tau, s, mj, lay, inp, sen, dg, ft, log, w):
    """The second half of period k with the command tau; returns DONE, NON_FINITE (command or
    estimate), FAULT_NON_FINITE (a fault or disturbance expression) or UNHEALTHY (the status
    record says which limit)."""
    n = inp.t.shape[0]
    qpos, qvel, st = mj.qpos, mj.qvel, log.status[0]
    sq, sd = lay.slider_qpos, lay.slider_dof
    tk = inp.t[k]
    q_true, qd_true = s.q_true, s.qd_true
    check_authority(tk, tau, inp.saturation, dg.params.decision, dg.state)
    ts = saturate(tau, inp.saturation)
    pp = (mj.xpos[lay.platform_body, 0], mj.xpos[lay.platform_body, 1], mj.xpos[lay.platform_body, 2])
    fault_env(w.env, tk, q_true, qd_true, ts, pp, ft, inp.model)
    fault_forces(tk, w.env, ts, ft, w.stack, w.o, w.delta, w.dist, w.active)
    lock_targets(tk, ft, q_true, w.held)
    dl, ds = vec3(w.delta), vec3(w.dist)
    j0, j1 = s.j0, s.j1
    if j1 > j0:
        pc = (sen.samples.p[j1 - 1, 0], sen.samples.p[j1 - 1, 1], sen.samples.p[j1 - 1, 2])
    else:
        pc = (math.nan, math.nan, math.nan)
    pv = (qvel[lay.platform_dof], qvel[lay.platform_dof + 1], qvel[lay.platform_dof + 2])
    row = LogRow(
        q=q_true,
        qd=qd_true,
        q_meas=vec3(w.y_raw),
        q_used=s.y,
        p_cam=pc,
        kin_residual=vec3(dg.state.kin_residual),
        q_d=row3(inp.ref_q, k),
        qd_d=row3(inp.ref_qd, k),
        qd_hat=s.qd_hat,
        z_hat=s.z_hat,
        fault_est=s.fe,
        residual=s.res,
        tau_cmd=tau,
        tau_sat=ts,
        fault=dl,
        dist=ds,
        p=pp,
        p_d=row3(inp.ref_p, k),
        pd=pv,
        fault_active=vec3(w.active),
        lock_force=lock_forces(q_true, qd_true, w.held, lay),
    )
    log_row(log.series, k, row, s.m.J)
    log.qpos[k, :] = qpos
    if not all_finite(tau, s.qd_hat):
        return NON_FINITE
    if not all_finite(dl, ds):  # a fault or disturbance expression is undefined here
        return FAULT_NON_FINITE
    # Plant.step: motor commands, extra slider forces, mj_step2 then mj_step1 per sub-step
    for i in range(3):
        mj.ctrl[i] = ts[i]
        w.base[i] = dl[i] + ds[i]
        mj.qfrc_applied[sd[i]] = w.base[i]
    for _ in range(lay.substeps):
        apply_locks(qpos, qvel, mj.qfrc_applied, sq, sd, w.base, w.held, lay.lock_stiffness, lay.lock_damping)
        mj_call(mj.step2, mj.model, mj.data)
        mj_call(mj.step1, mj.model, mj.data)
    for i in range(3):
        w.tau_prev[i] = ts[i]
    if health_due(k, n):
        hc, viol, tilt = plant_health(qpos, mj.site_xpos, mj.warnings, lay)
        if viol > st["max_violation"]:
            st["max_violation"] = viol
        if tilt > st["max_tilt"]:
            st["max_tilt"] = tilt
        if hc != 0:
            st["health"], st["violation"], st["tilt"] = hc, viol, tilt
            return UNHEALTHY
    return DONE
