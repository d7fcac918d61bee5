"""The compiled engine: the episode loop of `deltaftc.engine.python_loop` as one numba kernel.

`deltaftc.engine.episode.run_episode` runs its loop in one of two engines with *bit-identical*
results (tests/test_kernel.py holds them equal):

* ``python`` -- `deltaftc.engine.python_loop`, object by object (any controller, observer, sensor);
* ``compiled`` -- this module: the whole period (encoders, camera, sensor diagnosis, model terms,
  observer, detector, actuator decision, controller, saturation, actuator faults, disturbance,
  slider locks, logging) and the MuJoCo steps themselves, called through their C entry points, in
  one jitted function that runs a chunk of periods per call.  A period costs about what the bare
  MuJoCo step costs from Python, against ~5x in the Python engine (`deltaftc bench`).

Nothing here re-implements the science or the glue: every stage is a jitable function the Python
engine calls too (`deltaftc.engine.stages`, `sim.sensors.read_encoders` and `camera_step`,
`fdi.diagnosis.diagnose_reading`, `newly_faulty` and `diagnose_actuator`, `fdi.detection.detect`,
`sim.faults.fault_env` / `fault_forces` / `lock_targets`, `sim.plant.apply_locks`,
`model.robot.terms_core`), and the controller's law and the observer's step are the components'
own (`Controller.law`, `Observer.start` / `Observer.step`, see `deltaftc.interface`).  The kernel
is built per (law, observer) pair, as a
closure over the two, and reads its inputs as named records: `Mj` (MjData views and the MuJoCo
step functions), `PlantLayout`, `Inputs`, the episode's `SensorStreams` (every random number of
both sensors drawn up front, `sim.sensors.sensor_streams`), `ControllerInputs`, `ObserverInputs`,
`DetectorInputs`, `DiagnosisInputs`, the scenario's `FaultTable`, `Log` and `Scratch`.

Supported (else `unsupported_reason` names why and the Python engine runs): an observer and a
controller that declare their jitable functions, a plant with three motors, actuator faults of
the compiled types -- with any camera and sensor faults.

MuJoCo is called from the kernel through its C functions ``mj_step1`` / ``mj_step2`` on the
addresses of the plant's ``MjModel`` / ``MjData`` (the same library the Python bindings wrap).
The kernel releases the GIL, so threads can run several episodes at once
(`deltaftc.engine.batch`).  MuJoCo *warnings* end an episode as in the Python engine; a MuJoCo
*error* (mju_error: a corrupt model, an exhausted arena) raised inside the kernel cannot unwind
through compiled code and aborts the process -- run such a model with ``engine="python"``.
Compiled code is cached on disk by the content of the compiled sources (`deltaftc.engine.cache`).
"""

from __future__ import annotations

import ctypes
import math
import sys
import threading
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import numpy as np

from deltaftc.controllers import REGISTRY as CONTROLLERS
from deltaftc.engine import cache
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
from deltaftc.errors import DeltaFTCError
from deltaftc.fdi.actuator import check_authority, diagnose_actuator
from deltaftc.fdi.detection import detect, injection_force
from deltaftc.fdi.diagnosis import diagnose_reading, newly_faulty
from deltaftc.interface import Controller, LawInput, LawTerms, Observer, ObserverState, RefSample
from deltaftc.model.robot import model_constants, mv, terms_core, terms_error
from deltaftc.observers import REGISTRY as OBSERVERS
from deltaftc.sim.expr import VARIABLES
from deltaftc.sim.faults import FAULT_TYPES, FaultTable, fault_env, fault_forces, lock_targets
from deltaftc.sim.plant import PlantLayout, apply_locks
from deltaftc.sim.sensors import camera_step, read_encoders

# kernel return codes
DONE, MODEL_FAILED, NON_FINITE, UNHEALTHY, FAULT_NON_FINITE = 0, 1, 2, 3, 4
CHUNK = 250  # periods per kernel call (progress is reported between calls)
CHUNK_QUIET = 2000  # without progress (a campaign's episodes): fewer calls, Ctrl-C still within ~50 ms

# what the kernel reports besides its return code (one record, updated in place)
STATUS = np.dtype(
    [
        ("max_violation", np.float64),  # m, largest loop-closure violation seen by the health checks
        ("max_tilt", np.float64),  # rad
        ("health", np.int64),  # the failing health code (stages.HEALTH_*)
        ("violation", np.float64),  # m, at the failing check
        ("tilt", np.float64),  # rad, at the failing check
        ("n_alarms", np.int64),  # detector alarms raised (rows of Log.alarms)
        ("terms_error", np.int64),  # the model's error code at a failed evaluation
        ("y_fail", np.float64, 3),  # the reading it failed at
    ]
)


class EngineUnavailable(DeltaFTCError):
    """The compiled engine was asked for but cannot run (numba missing, or unsupported scenario)."""


class Mj(NamedTuple):
    """The MuJoCo side: step-function and struct addresses, and views onto MjData's arrays."""

    step1: int  # address of mj_step1
    step2: int  # address of mj_step2
    model: int  # address of the MjModel
    data: int  # address of the MjData
    qpos: np.ndarray
    qvel: np.ndarray
    xpos: np.ndarray
    ctrl: np.ndarray
    qfrc_applied: np.ndarray
    sensordata: np.ndarray
    site_xpos: np.ndarray
    warnings: np.ndarray  # MuJoCo's warning counters


class Inputs(NamedTuple):
    """The episode's fixed inputs."""

    t: np.ndarray  # (n,) s
    platform_adr: int  # sensordata address of the platform position (the camera's source)
    ref_q: np.ndarray  # (n, 3) reference
    ref_qd: np.ndarray
    ref_qdd: np.ndarray
    ref_p: np.ndarray
    dt: float  # s, control period
    saturation: float  # N
    model: np.ndarray  # the robot's model constants (`terms_core`)
    n: np.ndarray  # the robot's rail normals, flat


class ControllerInputs(NamedTuple):
    params: Any  # `Controller.law_params()`
    state: np.ndarray  # the law's state


class ObserverInputs(NamedTuple):
    params: Any  # `Observer.step_params()`
    state: ObserverState


class DetectorInputs(NamedTuple):
    params: Any  # `Detector.law` (fdi.detection.DetectorLaw)
    state: Any  # `Detector.state` (fdi.detection.DetectorState)


class DiagnosisInputs(NamedTuple):
    params: Any  # `Diagnoser.law` (fdi.diagnosis.DiagnosisLaw)
    state: Any  # `Diagnoser.state` (fdi.diagnosis.DiagnosisState)


class Log(NamedTuple):
    series: np.ndarray  # (len(SERIES), n, 3)
    qpos: np.ndarray  # (n, nq)
    alarms: np.ndarray  # (rows, 2): (period, 1-based channel) per detector alarm
    status: np.ndarray  # STATUS, one record


class Scratch(NamedTuple):
    """Per-period work arrays (no allocation in the loop)."""

    y_raw: np.ndarray  # the encoder reading
    y: np.ndarray  # the reading the controller uses
    tau_prev: np.ndarray  # the previous period's saturated command
    env: np.ndarray  # expression variables (expr.VARIABLES)
    stack: np.ndarray  # expression stack
    o: np.ndarray  # one fault's force
    delta: np.ndarray  # actuator-fault force
    dist: np.ndarray  # disturbance force
    active: np.ndarray  # fault windows open per channel (ground truth)
    held: np.ndarray  # positions the slider locks hold (NaN: free)
    base: np.ndarray  # the period's extra slider force (fault + disturbance)


def available() -> str | None:
    """None when numba can be imported, else why not."""
    try:
        import numba  # noqa: F401
    except ImportError as exc:  # pragma: no cover - numba is a dependency
        return f"the compiled engine needs numba ({exc})"
    return None


def compiled_controllers() -> list[str]:
    """Registered controller types that declare a compiled law."""
    return [name for name, cls in CONTROLLERS.items() if cls.law is not None]


def unsupported_reason(sc: Any, spec: Any, plant: Any = None) -> str | None:
    """Why the compiled engine cannot run this scenario/controller (on this plant), or None."""
    why = available()
    if why:
        return why
    if plant is not None and plant.model.nu != 3:
        return f"the compiled engine drives three motors; this plant's model has {plant.model.nu} actuators"
    where = f"scenario {sc.name!r} ({sc.source})"
    ocls = OBSERVERS.get(sc.observer_type)
    if ocls is None or ocls.start is None or ocls.step is None:
        return f"{where}: the compiled engine needs an observer with a compiled step, not {sc.observer_type!r}"
    if getattr(sc, "detector_type", "band") != "band":  # a plug-in detector (deltaftc.fdi.detection)
        return f"{where}: detector {sc.detector_type!r} is a plug-in, which runs in the Python engine only"
    ccls = CONTROLLERS.get(spec.type)
    if ccls is None or ccls.law is None:
        return f"controller {spec.name!r} of type {spec.type!r}: the compiled engine supports {', '.join(compiled_controllers())}"
    for f in sc.faults.actuator:
        if f.type not in FAULT_TYPES:
            return f"{where}: actuator fault type {f.type!r} is not supported by the compiled engine"
    try:
        sc.faults.table  # noqa: B018 - compiles the expressions
    except DeltaFTCError as exc:
        return f"{where}: {exc}"
    return None


@lru_cache(maxsize=1)
def _mujoco_steps() -> tuple[int, int]:
    """Addresses of mj_step1 / mj_step2 in the MuJoCo library the Python bindings loaded."""
    lib_dir = Path(mujoco.__file__).parent
    libs = sorted(lib_dir.glob("libmujoco.so*")) + sorted(lib_dir.glob("libmujoco*.dylib"))
    if not libs:  # pragma: no cover - platform without a bundled shared library
        raise EngineUnavailable(f"no libmujoco shared library in {lib_dir}")
    lib = ctypes.CDLL(str(libs[0]))
    return (
        ctypes.cast(lib.mj_step1, ctypes.c_void_p).value or 0,
        ctypes.cast(lib.mj_step2, ctypes.c_void_p).value or 0,
    )


# -- building the kernels ----------------------------------------------------------------------
_KERNELS: dict[tuple[Any, ...], Any] = {}  # (law, observer start, observer step) -> numba dispatcher
_BARE: list[Any] = []
_call_mj = None  # the numba intrinsic calling a MuJoCo step function (made by `_intrinsic`)
_BUILD_LOCK = threading.Lock()


def _intrinsic() -> None:
    """Make `_call_mj`: ``void fn(const mjModel*, mjData*)`` called at an address."""
    global _call_mj
    if _call_mj is not None:
        return
    from llvmlite import ir
    from numba.core import types
    from numba.extending import intrinsic

    @intrinsic
    def call_mj(typingctx, fn, m, d):  # numba intrinsic signature
        def codegen(context, builder, signature, args):
            i8p = ir.IntType(8).as_pointer()
            fnty = ir.FunctionType(ir.VoidType(), [i8p, i8p])
            f = builder.inttoptr(args[0], fnty.as_pointer())
            builder.call(f, [builder.inttoptr(args[1], i8p), builder.inttoptr(args[2], i8p)])
            return context.get_dummy_value()

        return types.void(types.intp, types.intp, types.intp), codegen

    _call_mj = call_mj


def _jit(fn: Callable[..., Any]) -> Any:
    if not cache.is_cached(fn):
        print(
            f"deltaftc: compiling the episode loop (first use of this code, ~10 s; cached in {cache.cache_dir(fn)})",
            file=sys.stderr,
            flush=True,
        )
    return cache.cached_jit(fn, nogil=True, error_model="numpy")


def kernel(controller_type: str = "ftc_hinf", observer_type: str = "stw_tosm") -> Any:
    """The compiled chunk function for a registered controller type and observer type (compiled,
    or loaded from the cache, on first use)."""
    return kernel_for(CONTROLLERS[controller_type], OBSERVERS[observer_type])


def loop_key(sc: Any, spec: Any) -> tuple[Any, ...] | None:
    """The compiled loop a controller runs in a scenario -- controllers with equal keys share one
    (`kernel_for`) -- or None where it runs in Python (`unsupported_reason`)."""
    if unsupported_reason(sc, spec) is not None:
        return None
    c, o = CONTROLLERS[spec.type], OBSERVERS[sc.observer_type]
    return (c.law, o.start, o.step)


def kernel_for(controller: type[Controller], observer: type[Observer]) -> Any:
    """The compiled chunk function for a controller class and an observer class."""
    key = (controller.law, observer.start, observer.step)  # as `loop_key`
    if None in key:
        raise EngineUnavailable(f"{controller.name!r} / {observer.name!r}: no compiled law or observer step")
    with _BUILD_LOCK:
        if key not in _KERNELS:
            _intrinsic()
            _KERNELS[key] = _jit(_make_chunk(*key))
        return _KERNELS[key]


def source_modules(controller_type: str = "ftc_hinf", observer_type: str = "stw_tosm") -> list[Any]:
    """Every module whose functions the kernel of this pair compiles (their sources key the cache)."""
    ccls, ocls = CONTROLLERS[controller_type], OBSERVERS[observer_type]
    return cache.compiled_modules(_make_chunk(ccls.law, ocls.start, ocls.step))


def bare_steps(plant: Any, tau: np.ndarray, force: np.ndarray) -> None:
    """The bare plant in compiled code (the bench's physics-only baseline): per period write the
    motor commands ``tau[k]`` and slider forces ``force[k]``, then the MuJoCo sub-steps; nothing else."""
    with _BUILD_LOCK:
        if not _BARE:
            _intrinsic()
            _BARE.append(_jit(_bare))
    fn1, fn2 = _mujoco_steps()
    d = plant.data
    _BARE[0](fn1, fn2, *plant.addresses(), d.ctrl, d.qfrc_applied, np.asarray(plant.slider_dof, np.int64),
             np.ascontiguousarray(tau, float), np.ascontiguousarray(force, float), plant.substeps)  # fmt: skip


def _bare(fn1, fn2, m_ptr, d_ptr, ctrl, qfrc, dof, tau, force, substeps):
    for k in range(tau.shape[0]):
        for i in range(3):
            ctrl[i] = tau[k, i]
            qfrc[dof[i]] = force[k, i]
        for _ in range(substeps):
            _call_mj(fn2, m_ptr, d_ptr)
            _call_mj(fn1, m_ptr, d_ptr)


# -- running an episode ------------------------------------------------------------------------
def run_compiled(e: Episode) -> LoopOutcome:
    """Run the episode's loop compiled; fills e.series and e.qpos and leaves the decisions in
    e.detector and e.diag, as the Python engine does."""
    sc, plant, n = e.scenario, e.plant, e.n
    d = plant.data
    fn1, fn2 = _mujoco_steps()
    ref = e.reference
    rows = (np.ascontiguousarray(x, float) for x in (ref.q, ref.qd, ref.qdd, ref.p))
    inputs = Inputs(e.t, int(plant.platform_pos_adr), *rows, float(sc.dt_control),
                    float(sc.saturation), np.array(model_constants(e.robot)), e.robot.n.ravel().copy())  # fmt: skip
    mj = Mj(fn1, fn2, *plant.addresses(), d.qpos, d.qvel, d.xpos, d.ctrl, d.qfrc_applied, d.sensordata,
            d.site_xpos, d.warning.number)  # fmt: skip
    lay: PlantLayout = plant.layout()
    ctl = ControllerInputs(e.controller.law_params(), e.controller.state)
    obs = ObserverInputs(e.observer.step_params(), e.observer.state())
    det = DetectorInputs(e.detector.law, e.detector.state)
    dg = DiagnosisInputs(e.diag.law, e.diag.state)
    ft = _arrays(sc.faults.table)
    status = np.zeros(1, STATUS)
    log = Log(e.series, e.qpos, np.zeros((3 * n + 3, 2), np.int64), status)
    w = Scratch(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(len(VARIABLES)), np.zeros(len(ft.ops) + 1),
                np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.full(3, np.nan), np.zeros(3))  # fmt: skip
    run = kernel_for(type(e.controller), type(e.observer))
    st = status[0]
    outcome, reason, last = "ok", None, n
    k = 0
    size = CHUNK if e.progress is not None else CHUNK_QUIET
    while k < n:
        k1 = min((k // size + 1) * size, n) - 1
        code, kk = run(k, k1, mj, lay, inputs, e.sensors, ctl, obs, det, dg, ft, log, w)
        if code == MODEL_FAILED:
            exc = terms_error(int(st["terms_error"]), tuple(float(x) for x in st["y_fail"]))
            outcome, reason, last = "diverged", model_failure_reason(e.t[kk], exc), kk
            break
        if code == NON_FINITE:
            outcome, reason, last = "diverged", non_finite_reason(e.t[kk]), kk + 1
            break
        if code == FAULT_NON_FINITE:
            outcome, reason, last = "error", expression_error_reason(e.t[kk], sc.faults, w.env), kk + 1
            break
        if code == UNHEALTHY:
            t_end = e.t[kk] + sc.dt_control
            reason = health_reason(int(st["health"]), plant, float(st["violation"]), float(st["tilt"]), t_end)
            outcome, last = "diverged", kk + 1
            break
        hundreds = (k1 + 1) // 100 - k // 100  # reported as the Python engine does: per 100 periods done
        if e.progress is not None and hundreds:
            e.progress(100 * hundreds)
        k = k1 + 1
    # the decisions, as the Python engine's objects hold them
    e.detector.alarms = [(e.t[int(kk)], int(c)) for kk, c in log.alarms[: int(st["n_alarms"])]]
    done = LoopOutcome(outcome, reason, last, float(st["max_violation"]), float(st["max_tilt"]))
    return graded(done, sc.faults, float(e.t[last - 1]) + sc.dt_control if last else 0.0, e.diag)


def _arrays(ft: FaultTable) -> FaultTable:
    """A fault table as arrays (the kernel's types)."""
    i, f = np.int64, np.float64
    return FaultTable(
        np.array(ft.kind, i), np.array(ft.onset, f), np.array(ft.nu, f), np.array(ft.channel, i),
        np.array(ft.value, f), np.array(ft.start, i), np.array(ft.end, i), np.array(ft.ops, i), np.array(ft.args, i),
        np.array(ft.consts, f), bool(ft.disturbance), np.array(ft.stop, f), np.array(ft.mask, f), bool(ft.model_terms),
    )  # fmt: skip


def _make_chunk(law: Callable[..., Any], observer_start: Callable[..., Any], observer_step: Callable[..., Any]):
    """The chunk function of the kernel for one controller law and one observer."""

    def chunk(k0, k1, mj, lay, inp, sen, ctl, obs, det, dg, ft, log, w):
        """Periods k0..k1 (inclusive) of the episode loop (`python_loop.run_python`); returns (code, k)."""
        n = inp.t.shape[0]
        qpos, qvel, sens, st, x = mj.qpos, mj.qvel, mj.sensordata, log.status[0], obs.state
        sq, sd, ea, pa = lay.slider_qpos, lay.slider_dof, lay.encoder_adr, inp.platform_adr
        nan3 = (math.nan, math.nan, math.nan)
        for k in range(k0, k1 + 1):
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
            a = dg.state.act[0]
            lin = LawInput(
                y,
                qd_hat,
                z_hat,
                vec3(det.state.estimate),
                fe,
                a["detected"],
                a["t_on"],
                a["t_off"],
                qd_true,
                a["t_unrecoverable"],
            )
            r = RefSample(row3(inp.ref_q, k), row3(inp.ref_qd, k), row3(inp.ref_qdd, k))
            tau = law(ctl.params, ctl.state, tk, lin, r, m)
            check_authority(tk, tau, inp.saturation, dg.params.decision, dg.state)
            ts = saturate(tau, inp.saturation)
            pp = (mj.xpos[lay.platform_body, 0], mj.xpos[lay.platform_body, 1], mj.xpos[lay.platform_body, 2])
            fault_env(w.env, tk, q_true, qd_true, ts, pp, ft, inp.model)
            fault_forces(tk, w.env, ts, ft, w.stack, w.o, w.delta, w.dist, w.active)
            lock_targets(tk, ft, q_true, w.held)
            dl, ds = vec3(w.delta), vec3(w.dist)
            pc = (sen.samples.p[j1 - 1, 0], sen.samples.p[j1 - 1, 1], sen.samples.p[j1 - 1, 2]) if j1 > j0 else nan3
            pv = (qvel[lay.platform_dof], qvel[lay.platform_dof + 1], qvel[lay.platform_dof + 2])
            row = LogRow(q_true, qd_true, vec3(w.y_raw), y, pc, vec3(dg.state.kin_residual), r.q, r.qd, qd_hat,
                         z_hat, fe, res, tau, ts, dl, ds, pp, row3(inp.ref_p, k), pv, vec3(w.active),
                         lock_forces(q_true, qd_true, w.held, lay))  # fmt: skip
            log_row(log.series, k, row, J)
            log.qpos[k, :] = qpos
            if not all_finite(tau, qd_hat):
                return NON_FINITE, k
            if not all_finite(dl, ds):  # a fault or disturbance expression is undefined here
                return FAULT_NON_FINITE, k
            # Plant.step: motor commands, extra slider forces, mj_step2 then mj_step1 per sub-step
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
        return DONE, k1

    return chunk
