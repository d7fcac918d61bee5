"""The compiled engine's control period cut at the controller: one compiled call per env.step.

`deltaftc.engine.kernel` runs whole chunks of periods in one numba function; a step-by-step caller
needs the period cut where the policy acts.  `step_kernel` compiles, per (controller law,
observer), one function that runs the second half of period k with the policy's command and the
first half of period k + 1 -- the same stage functions, in the same order, as the kernel's chunk
(and as `deltaftc.gym.loop.Stepper`, the Python form):

    second half of k:    saturation, actuator faults, disturbance, locks, the record's row, MuJoCo, health
    first half of k+1:   readings, sensor diagnosis, model terms, observer, detector, actuator decision,
                         and in residual mode the base controller's law

`CompiledStepper` drives it with the kernel's own input records (`deltaftc.engine.kernel`), so the
record is the compiled engine's, bit for bit (tests/test_gym.py).  Supported where the kernel is
(`kernel.unsupported_reason`); elsewhere the environment runs the Python stepper.
"""

from __future__ import annotations

import math
import time
from typing import Any, NamedTuple

import numpy as np

from deltaftc.engine import cache, kernel
from deltaftc.engine.episode import episode_record
from deltaftc.engine.kernel import (
    DONE,
    FAULT_NON_FINITE,
    MODEL_FAILED,
    NON_FINITE,
    STATUS,
    UNHEALTHY,
    ControllerInputs,
    DetectorInputs,
    DiagnosisInputs,
    Inputs,
    Log,
    Mj,
    ObserverInputs,
    Scratch,
)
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
    row3,
    saturate,
    vec3,
)
from deltaftc.fdi.actuator import check_authority, diagnose_actuator
from deltaftc.fdi.detection import detect, injection_force
from deltaftc.fdi.diagnosis import diagnose_reading, newly_faulty
from deltaftc.gym.loop import View
from deltaftc.interface import LawInput, LawTerms, RefSample
from deltaftc.model.robot import model_constants, mv, terms_core, terms_error
from deltaftc.record import EpisodeResult
from deltaftc.sim.expr import VARIABLES
from deltaftc.sim.faults import fault_env, fault_forces, lock_targets
from deltaftc.sim.plant import apply_locks
from deltaftc.sim.sensors import camera_step, read_encoders


class Half(NamedTuple):
    """What the first half of a period leaves for its second half (and for the observation)."""

    q_true: np.ndarray  # (3,)
    qd_true: np.ndarray  # (3,)
    J: np.ndarray  # (9,) the model's flat Jacobian at the reading
    qd_hat: np.ndarray  # (3,)
    z_hat: np.ndarray  # (3,)
    fe: np.ndarray  # (3,) M z_hat
    res: np.ndarray  # (3,) the detector's residual
    tau: np.ndarray  # (3,) the base controller's command (residual mode)
    jj: np.ndarray  # (2,) int: camera samples jj[0]..jj[1]-1 delivered this period


_STEPS: dict[tuple[Any, ...], Any] = {}
_call_mj = None  # the kernel's MuJoCo-call intrinsic, a global (a closure over it would not be cached on disk)


def step_kernel(law: Any, observer_start: Any, observer_step: Any) -> Any:
    """The compiled step function of a controller law and an observer (cached like the kernel's)."""
    global _call_mj
    key = (law, observer_start, observer_step)
    if key not in _STEPS:
        kernel._intrinsic()
        _call_mj = kernel._call_mj
        _STEPS[key] = cache.cached_jit(_make_step(law, observer_start, observer_step), nogil=True, error_model="numpy")
    return _STEPS[key]


def _make_step(law: Any, observer_start: Any, observer_step: Any) -> Any:
    def step(k, residual, a, mj, lay, inp, sen, ctl, obs, det, dg, ft, log, w, h):
        """Second half of period k (k >= 0) with the command a (+ the base law's in residual mode),
        then the first half of period k + 1; returns (code, the period it stopped in)."""
        n = inp.t.shape[0]
        qpos, qvel, sens, st, x = mj.qpos, mj.qvel, mj.sensordata, log.status[0], obs.state
        sq, sd, ea, pa = lay.slider_qpos, lay.slider_dof, lay.encoder_adr, inp.platform_adr
        nan3 = (math.nan, math.nan, math.nan)
        if k >= 0:
            tk = inp.t[k]
            q_true, qd_true = vec3(h.q_true), vec3(h.qd_true)
            if residual:
                tau = (h.tau[0] + a[0], h.tau[1] + a[1], h.tau[2] + a[2])
            else:
                tau = (a[0], a[1], a[2])
            check_authority(tk, tau, inp.saturation, dg.params.decision, dg.state)
            ts = saturate(tau, inp.saturation)
            pp = (mj.xpos[lay.platform_body, 0], mj.xpos[lay.platform_body, 1], mj.xpos[lay.platform_body, 2])
            fault_env(w.env, tk, q_true, qd_true, ts, pp, ft, inp.model)
            fault_forces(tk, w.env, ts, ft, w.stack, w.o, w.delta, w.dist, w.active)
            lock_targets(tk, ft, q_true, w.held)
            dl, ds = vec3(w.delta), vec3(w.dist)
            j0, j1 = h.jj[0], h.jj[1]
            pc = (sen.samples.p[j1 - 1, 0], sen.samples.p[j1 - 1, 1], sen.samples.p[j1 - 1, 2]) if j1 > j0 else nan3
            pv = (qvel[lay.platform_dof], qvel[lay.platform_dof + 1], qvel[lay.platform_dof + 2])
            qd_hat, z_hat = vec3(h.qd_hat), vec3(h.z_hat)
            row = LogRow(q_true, qd_true, vec3(w.y_raw), vec3(w.y), pc, vec3(dg.state.kin_residual),
                         row3(inp.ref_q, k), row3(inp.ref_qd, k), qd_hat, z_hat, vec3(h.fe), vec3(h.res), tau, ts,
                         dl, ds, pp, row3(inp.ref_p, k), pv, vec3(w.active),
                         lock_forces(q_true, qd_true, w.held, lay))  # fmt: skip
            log_row(log.series, k, row, h.J)
            log.qpos[k, :] = qpos
            if not all_finite(tau, qd_hat):
                return NON_FINITE, k
            if not all_finite(dl, ds):
                return FAULT_NON_FINITE, k
            for i in range(3):
                mj.ctrl[i] = ts[i]
                w.base[i] = dl[i] + ds[i]
                mj.qfrc_applied[sd[i]] = w.base[i]
            for _ in range(lay.substeps):
                apply_locks(qpos, qvel, mj.qfrc_applied, sq, sd, w.base, w.held, lay.lock_stiffness, lay.lock_damping)
                _call_mj(mj.step2, mj.model, mj.data)
                _call_mj(mj.step1, mj.model, mj.data)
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
                    return UNHEALTHY, k
        k = k + 1
        if k >= n:
            return DONE, k
        tk = inp.t[k]
        for i in range(3):
            h.q_true[i], h.qd_true[i] = qpos[sq[i]], qvel[sd[i]]
        qd_true = vec3(h.qd_true)
        read_encoders(sen, k, tk, (sens[ea[0]], sens[ea[1]], sens[ea[2]]), w.y_raw)
        j0, j1 = 0, 0
        if sen.camera_on:
            j0, j1 = camera_step(sen, k, tk, (sens[pa], sens[pa + 1], sens[pa + 2]))
        h.jj[0], h.jj[1] = j0, j1
        diagnose_reading(dg.params, dg.state, k, tk, w.y_raw, x.qd, sen.samples, j0, j1, w.y)
        y = vec3(w.y)
        code, flat = terms_core(inp.model, y[0], y[1], y[2])
        if code != 0:
            st["terms_error"] = code
            for i in range(3):
                st["y_fail"][i] = y[i]
            return MODEL_FAILED, k
        _p, _sinv, J, M, Minv, G, L, K = flat
        m = LawTerms(J, inp.n, L, K, M, Minv, G)
        switched = newly_faulty(dg.state)
        if k == 0:
            observer_start(obs.params, x, y)
        else:
            for i in range(3):
                if switched[i]:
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
        diagnose_actuator(tk, k, dg.params.decision, det.params, det.state, dg.state)
        for i in range(9):
            h.J[i] = J[i]
        for i in range(3):
            h.qd_hat[i], h.z_hat[i], h.fe[i], h.res[i] = qd_hat[i], z_hat[i], fe[i], det.state.residual[i]
        if residual:
            ac = dg.state.act[0]
            lin = LawInput(y, qd_hat, z_hat, vec3(det.state.estimate), fe, ac["detected"], ac["t_on"], ac["t_off"],
                           qd_true, ac["t_unrecoverable"])  # fmt: skip
            r = RefSample(row3(inp.ref_q, k), row3(inp.ref_qd, k), row3(inp.ref_qdd, k))
            tb = law(ctl.params, ctl.state, tk, lin, r, m)
            for i in range(3):
                h.tau[i] = tb[i]
        return DONE, k

    return step


class CompiledStepper:
    """One prepared episode (`prepare_episode`) run step by step in compiled code (module docstring)."""

    def __init__(self, e: Episode, label: str, residual: bool):
        self.e, self.label, self.residual = e, label, bool(residual)
        self.wall0 = time.perf_counter()
        sc, plant, n = e.scenario, e.plant, e.n
        d = plant.data
        fn1, fn2 = kernel._mujoco_steps()
        ref = e.reference
        rows = (np.ascontiguousarray(x, float) for x in (ref.q, ref.qd, ref.qdd, ref.p))
        inputs = Inputs(e.t, int(plant.platform_pos_adr), *rows, float(sc.dt_control), float(sc.saturation),
                        np.array(model_constants(e.robot)), e.robot.n.ravel().copy())  # fmt: skip
        mj = Mj(fn1, fn2, *plant.addresses(), d.qpos, d.qvel, d.xpos, d.ctrl, d.qfrc_applied, d.sensordata,
                d.site_xpos, d.warning.number)  # fmt: skip
        self.obs_state = e.observer.state()
        ctl = ControllerInputs(e.controller.law_params(), e.controller.state)
        obs = ObserverInputs(e.observer.step_params(), self.obs_state)
        self.status_arr = np.zeros(1, STATUS)
        ft = kernel._arrays(sc.faults.table)
        self.log = Log(e.series, e.qpos, np.zeros((3 * n + 3, 2), np.int64), self.status_arr)
        self.w = Scratch(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(len(VARIABLES)), np.zeros(len(ft.ops) + 1),
                         np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.full(3, np.nan), np.zeros(3))  # fmt: skip
        self.h = Half(*(np.zeros(3) for _ in range(2)), np.zeros(9), *(np.zeros(3) for _ in range(5)),
                      np.zeros(2, np.int64))  # fmt: skip
        self.args = (mj, plant.layout(), inputs, e.sensors, ctl, obs, DetectorInputs(e.detector.law, e.detector.state),
                     DiagnosisInputs(e.diag.law, e.diag.state), ft, self.log, self.w, self.h)  # fmt: skip
        self.fn = step_kernel(type(e.controller).law, type(e.observer).start, type(e.observer).step)
        self.status: str = "ok"
        self.reason: str | None = None
        self.last = n
        self.k = -1
        self._a = np.zeros(3)
        self.traceback: str | None = None
        self._entry: Any = None

    @property
    def done(self) -> bool:
        return self.status != "ok"

    def _run(self, k: int, a: np.ndarray) -> int:
        self._a[:] = a  # one contiguous float64 buffer: the compiled signature never changes
        if self._entry is None:
            code, kk = self.fn(k, self.residual, self._a, *self.args)
            sig = tuple(self.fn.typeof_pyval(x) for x in (k, self.residual, self._a, *self.args))
            ov = self.fn.overloads.get(sig)
            self._entry = ov.entry_point if ov is not None else self.fn  # skip the type dispatch from now on
        else:
            code, kk = self._entry(k, self.residual, self._a, *self.args)
        kk = int(kk)
        e, st = self.e, self.status_arr[0]
        if code == MODEL_FAILED:
            exc = terms_error(int(st["terms_error"]), tuple(float(x) for x in st["y_fail"]))
            self.status, self.reason, self.last = "diverged", model_failure_reason(e.t[kk], exc), kk
        elif code == NON_FINITE:
            self.status, self.reason, self.last = "diverged", non_finite_reason(e.t[kk]), kk + 1
        elif code == FAULT_NON_FINITE:
            self.status, self.reason = "error", expression_error_reason(e.t[kk], e.scenario.faults, self.w.env)
            self.last = kk + 1
        elif code == UNHEALTHY:
            t_end = e.t[kk] + e.scenario.dt_control
            self.reason = health_reason(int(st["health"]), e.plant, float(st["violation"]), float(st["tilt"]), t_end)
            self.status, self.last = "diverged", kk + 1
        else:
            assert code == DONE
        self.k = kk
        return code

    def begin(self) -> bool:
        """The first half of period 0; False when the episode cannot start (`reason`)."""
        return self._run(-1, self._a) == DONE

    def advance(self, a: np.ndarray) -> None:
        """The second half of the current period with the policy's action a, then the next period's first half."""
        self._run(self.k, a)

    @property
    def tau_prev(self) -> np.ndarray:
        return self.w.tau_prev

    def view(self) -> View:
        """The current period's view (arrays shared with the stepper: copy what is kept)."""
        h, w, k = self.h, self.w, self.k
        return View(k, float(self.e.t[k]), w.y_raw, w.y, h.qd_hat, h.z_hat, h.res, self.e.detector.state.estimate,
                    int(h.jj[0]), int(h.jj[1]), h.q_true.copy(), bool(self.e.diag.actuator_detected))  # fmt: skip

    def stop(self, k: int, status: str, reason: str) -> None:
        self.status, self.reason, self.last = status, reason, k + 1

    def result(self, last: int | None = None) -> EpisodeResult:
        """The record as `run_episode(engine="compiled")` returns it (periods 0..last-1)."""
        e, sc, st = self.e, self.e.scenario, self.status_arr[0]
        n = self.last if last is None else last
        out = graded(LoopOutcome(self.status, self.reason, n, float(st["max_violation"]), float(st["max_tilt"])),
                     sc.faults, float(e.t[n - 1]) + sc.dt_control if n else 0.0, e.diag)  # fmt: skip
        alarms = [(float(e.t[int(kk)]), int(c)) for kk, c in self.log.alarms[: int(st["n_alarms"])] if kk < n]
        return episode_record(e, self.label, out, self.wall0, {"engine": "compiled", "gym": True}, alarms, copy=True)
