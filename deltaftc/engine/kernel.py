"""The compiled engine: the episode loop of `deltaftc.engine.python_loop` as one numba kernel.

`deltaftc.engine.episode.run_episode` runs its loop in one of two engines with *bit-identical*
results (tests/test_kernel.py holds them equal):

* ``python`` -- `deltaftc.engine.python_loop`, object by object (any controller, observer, sensor);
* ``compiled`` -- this module: the whole period (encoders, camera, sensor diagnosis, model terms,
  observer, detector, actuator decision, controller, saturation, actuator faults, disturbance,
  slider locks, logging) and the MuJoCo steps themselves, called through their C entry points, in
  one jitted function that runs a chunk of periods per call.  A period costs about what the bare
  MuJoCo step costs from Python, against ~5x in the Python engine (`deltaftc bench`).

Nothing here re-implements the science or the glue: the period itself is `deltaftc.engine.period`
(``sense``, the law, ``act``: the stages every engine runs, each a jitable function the Python
engine calls too), and the controller's law and the observer's step are the components' own
(`Controller.law`, `Observer.start` / `Observer.step`, see `deltaftc.interface`).  The kernel is
built per (law, observer) pair, as a closure over the two, and reads its inputs as named records
(`Records`, built by `loop_records`): `Mj` (MjData views and the MuJoCo step functions),
`PlantLayout`, `Inputs`, the episode's `SensorStreams` (every random number of both sensors drawn
up front, `sim.sensors.sensor_streams`), `ControllerInputs`, `ObserverInputs`, `DetectorInputs`,
`DiagnosisInputs`, the scenario's `FaultTable`, `Log` and `Scratch`.  `stop_reason` maps a return
code to the episode's outcome; the Gymnasium environment's compiled step (`deltaftc.gym.compiled`)
uses the same records, period and mapping.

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
import sys
import threading
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import numpy as np

from deltaftc.controllers import REGISTRY as CONTROLLERS
from deltaftc.engine import cache, period
from deltaftc.engine.period import DONE, FAULT_NON_FINITE, MODEL_FAILED, NON_FINITE, UNHEALTHY, act, law_input, sense
from deltaftc.engine.setup import Episode, LoopOutcome
from deltaftc.engine.stages import (
    expression_error_reason,
    graded,
    health_reason,
    model_failure_reason,
    non_finite_reason,
    row3,
)
from deltaftc.errors import DeltaFTCError
from deltaftc.interface import Controller, Observer, ObserverState, RefSample
from deltaftc.model.robot import model_constants, terms_error
from deltaftc.observers import REGISTRY as OBSERVERS
from deltaftc.sim.expr import VARIABLES
from deltaftc.sim.faults import FAULT_TYPES, FaultTable, fault_arrays
from deltaftc.sim.plant import PlantLayout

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
def mujoco_steps() -> tuple[int, int]:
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
_BUILD_LOCK = threading.Lock()


def install_intrinsics() -> None:
    """Bind `period.mj_call` and `period.borrowed` (once), the two numba intrinsics of the compiled
    period.  Module globals, not closure variables, so the compiled code that calls them is cached
    on disk.

    * ``mj_call(fn, m, d)`` calls ``void fn(const mjModel*, mjData*)`` at an address: how compiled
      code calls MuJoCo's mj_step1 / mj_step2.
    * ``borrowed(records)`` is the records with every array's reference count switched off (its
      meminfo pointer null): views that the caller's own references keep alive for the call.
      numba increfs and decrefs every array argument of every compiled call (an atomic operation
      each); the period's two halves take ~90 arrays each, which cost ~3 us a period until the
      chunk loop and the gym step passed them borrowed.  A borrowed array must not outlive the
      call that borrowed it (none is returned or stored beyond the episode's own records)."""
    if period.mj_call is not None:
        return
    from llvmlite import ir
    from numba.core import cgutils, types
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

    def strip(context, builder, ty, val):
        if isinstance(ty, types.Array):
            ary = context.make_array(ty)(context, builder, value=val)
            ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
            return ary._getvalue()
        if isinstance(ty, types.BaseTuple):
            for i, t in enumerate(ty.types):
                val = builder.insert_value(val, strip(context, builder, t, builder.extract_value(val, i)), i)
        return val

    @intrinsic
    def borrowed(typingctx, x):  # numba intrinsic signature
        def codegen(context, builder, signature, args):
            return strip(context, builder, signature.args[0], args[0])

        return x(x), codegen

    period.borrowed = borrowed
    period.mj_call = call_mj


def compile_loop(fn: Callable[..., Any], what: str = "the episode loop", **options: Any) -> Any:
    """``fn`` compiled for the compiled engine (nogil, numpy's error model, cached on disk by the
    content of its sources), announcing a first compile on stderr."""
    install_intrinsics()
    if not cache.is_cached(fn):
        print(
            f"deltaftc: compiling {what} (first use of this code; cached in {cache.cache_dir(fn)})",
            file=sys.stderr,
            flush=True,
        )
    return cache.cached_jit(fn, nogil=True, error_model="numpy", **options)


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
            _KERNELS[key] = compile_loop(_make_chunk(*key))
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
            _BARE.append(compile_loop(_bare, "the bare plant loop"))
    fn1, fn2 = mujoco_steps()
    d = plant.data
    _BARE[0](fn1, fn2, *plant.addresses(), d.ctrl, d.qfrc_applied, np.asarray(plant.slider_dof, np.int64),
             np.ascontiguousarray(tau, float), np.ascontiguousarray(force, float), plant.substeps)  # fmt: skip


def _bare(fn1, fn2, m_ptr, d_ptr, ctrl, qfrc, dof, tau, force, substeps):
    for k in range(tau.shape[0]):
        for i in range(3):
            ctrl[i] = tau[k, i]
            qfrc[dof[i]] = force[k, i]
        for _ in range(substeps):
            period.mj_call(fn2, m_ptr, d_ptr)
            period.mj_call(fn1, m_ptr, d_ptr)


# -- running an episode ------------------------------------------------------------------------
class Records(NamedTuple):
    """The compiled period's input records of one prepared episode, in the order the compiled
    functions take them (`loop_records`)."""

    mj: Mj
    lay: PlantLayout
    inp: Inputs
    sen: Any  # the episode's SensorStreams
    ctl: ControllerInputs
    obs: ObserverInputs
    det: DetectorInputs
    dg: DiagnosisInputs
    ft: FaultTable
    log: Log
    w: Scratch


def loop_records(e: Episode) -> Records:
    """The compiled engine's records of a prepared episode (`deltaftc.engine.setup.Episode`): views
    onto its MjData, arrays, state and record (the compiled code writes into e.series, e.qpos,
    the observer's, detector's and diagnosis' states)."""
    sc, plant, n = e.scenario, e.plant, e.n
    d = plant.data
    fn1, fn2 = mujoco_steps()
    m_ptr, d_ptr = plant.addresses()
    ref = e.reference
    inputs = Inputs(
        t=e.t,
        platform_adr=int(plant.platform_pos_adr),
        ref_q=np.ascontiguousarray(ref.q, float),
        ref_qd=np.ascontiguousarray(ref.qd, float),
        ref_qdd=np.ascontiguousarray(ref.qdd, float),
        ref_p=np.ascontiguousarray(ref.p, float),
        dt=float(sc.dt_control),
        saturation=float(sc.saturation),
        model=np.array(model_constants(e.robot)),
        n=e.robot.n.ravel().copy(),
    )
    mj = Mj(
        step1=fn1,
        step2=fn2,
        model=m_ptr,
        data=d_ptr,
        qpos=d.qpos,
        qvel=d.qvel,
        xpos=d.xpos,
        ctrl=d.ctrl,
        qfrc_applied=d.qfrc_applied,
        sensordata=d.sensordata,
        site_xpos=d.site_xpos,
        warnings=d.warning.number,
    )
    ft = fault_arrays(sc.faults.table)
    log = Log(series=e.series, qpos=e.qpos, alarms=np.zeros((3 * n + 3, 2), np.int64), status=np.zeros(1, STATUS))
    w = Scratch(
        y_raw=np.zeros(3),
        y=np.zeros(3),
        tau_prev=np.zeros(3),
        env=np.zeros(len(VARIABLES)),
        stack=np.zeros(len(ft.ops) + 1),
        o=np.zeros(3),
        delta=np.zeros(3),
        dist=np.zeros(3),
        active=np.zeros(3),
        held=np.full(3, np.nan),
        base=np.zeros(3),
    )
    return Records(
        mj=mj,
        lay=plant.layout(),
        inp=inputs,
        sen=e.sensors,
        ctl=ControllerInputs(params=e.controller.law_params(), state=e.controller.state),
        obs=ObserverInputs(params=e.observer.step_params(), state=e.observer.state()),
        det=DetectorInputs(params=e.detector.law, state=e.detector.state),
        dg=DiagnosisInputs(params=e.diag.law, state=e.diag.state),
        ft=ft,
        log=log,
        w=w,
    )


def stop_reason(code: int, kk: int, e: Episode, r: Records) -> tuple[str, str | None, int]:
    """(outcome, reason, periods run) of a compiled period's return code ``code`` in period kk."""
    st = r.log.status[0]
    if code == MODEL_FAILED:
        exc = terms_error(int(st["terms_error"]), tuple(float(x) for x in st["y_fail"]))
        return "diverged", model_failure_reason(e.t[kk], exc), kk
    if code == NON_FINITE:
        return "diverged", non_finite_reason(e.t[kk]), kk + 1
    if code == FAULT_NON_FINITE:
        return "error", expression_error_reason(e.t[kk], e.scenario.faults, r.w.env), kk + 1
    if code == UNHEALTHY:
        t_end = e.t[kk] + e.scenario.dt_control
        return (
            "diverged",
            health_reason(int(st["health"]), e.plant, float(st["violation"]), float(st["tilt"]), t_end),
            kk + 1,
        )
    assert code == DONE, code
    return "ok", None, e.n


def graded_outcome(e: Episode, r: Records, outcome: str, reason: str | None, last: int) -> LoopOutcome:
    """The episode's `LoopOutcome` after ``last`` periods, graded (`stages.graded`)."""
    st = r.log.status[0]
    done = LoopOutcome(outcome, reason, last, float(st["max_violation"]), float(st["max_tilt"]))
    return graded(done, e.scenario.faults, float(e.t[last - 1]) + e.scenario.dt_control if last else 0.0, e.diag)


def alarms_of(e: Episode, r: Records, last: int | None = None) -> list[tuple[float, int]]:
    """The detector's alarms (time, 1-based channel) the compiled code logged (before period ``last``)."""
    rows = r.log.alarms[: int(r.log.status[0]["n_alarms"])]
    return [(float(e.t[int(kk)]), int(c)) for kk, c in rows if last is None or kk < last]


def run_compiled(e: Episode) -> LoopOutcome:
    """Run the episode's loop compiled; fills e.series and e.qpos and leaves the decisions in
    e.detector and e.diag, as the Python engine does."""
    n = e.n
    r = loop_records(e)
    run = kernel_for(type(e.controller), type(e.observer))
    outcome, reason, last = "ok", None, n
    k = 0
    size = CHUNK if e.progress is not None else CHUNK_QUIET
    while k < n:
        k1 = min((k // size + 1) * size, n) - 1
        code, kk = run(k, k1, *r)
        if code != DONE:
            outcome, reason, last = stop_reason(code, int(kk), e, r)
            break
        hundreds = (k1 + 1) // 100 - k // 100  # reported as the Python engine does: per 100 periods done
        if e.progress is not None and hundreds:
            e.progress(100 * hundreds)
        k = k1 + 1
    # the decisions, as the Python engine's objects hold them
    e.detector.alarms = [(e.t[int(kk)], int(c)) for kk, c in r.log.alarms[: int(r.log.status[0]["n_alarms"])]]
    return graded_outcome(e, r, outcome, reason, last)


def _make_chunk(law: Callable[..., Any], observer_start: Callable[..., Any], observer_step: Callable[..., Any]):
    """The chunk function of the kernel for one controller law and one observer."""

    def chunk(k0, k1, mj, lay, inp, sen, ctl, obs, det, dg, ft, log, w):
        """Periods k0..k1 (inclusive) of the episode loop (`python_loop.run_python`); returns (code, k)."""
        mj, lay, inp, sen, ctl, obs, det, dg, ft, log, w = period.borrowed((mj, lay, inp, sen, ctl, obs, det, dg, ft,
                                                                             log, w))  # fmt: skip
        for k in range(k0, k1 + 1):
            code, s = sense(k, mj, lay, inp, sen, obs, det, dg, log, w, observer_start, observer_step)
            if code != DONE:
                return code, k
            r = RefSample(row3(inp.ref_q, k), row3(inp.ref_qd, k), row3(inp.ref_qdd, k))
            tau = law(ctl.params, ctl.state, inp.t[k], law_input(s, det, dg), r, s.m)
            code = act(k, tau, s, mj, lay, inp, sen, dg, ft, log, w)
            if code != DONE:
                return code, k
        return DONE, k1

    return chunk
