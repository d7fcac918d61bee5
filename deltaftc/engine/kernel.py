"""The compiled engine: one control period of `deltaftc.engine.episode` as a numba kernel (issue "speed").

`deltaftc.engine.episode.run_episode` runs its loop in one of two engines with *bit-identical*
results (tests/test_kernel.py holds them equal):

* ``python`` -- the loop in episode.py, object by object (any controller, observer, sensor);
* ``compiled`` -- this module: the whole period (encoders, model terms, STW-TOSM observer,
  detector, actuator diagnosis, controller, saturation, actuator faults, disturbance, logging)
  and the MuJoCo steps themselves, called through their C entry points, in one jitted
  function that runs a chunk of periods per call.  A period costs about what the bare MuJoCo
  step costs from Python, against ~5x in the Python engine (`deltaftc bench`).

The compiled engine does not re-implement the science: it compiles the same scalar functions the
Python engine calls (`robot._terms_core`, `_xmat`, `_xw`, `_mv`, `stw_tosm_step`, `hinf_law`,
`smc_law`, `fl_law`, `switch_in_at`, `detection.detector_channel`, `faults.profile`,
`plant.loop_violation`, `plant.tilt_angle`, `episode.health_code`; all marked `@jitable`).  What
is written here is the glue -- the order of the loop, the actuator decision of
`Diagnoser.actuator` without a camera, the fault dispatch of `FaultSet.evaluate` and a stack
machine for the expressions (`expr.to_program`) -- and it mirrors those functions line by line:
change both together.

Supported (else `unsupported_reason` names why and the Python engine runs): no camera, no sensor
faults, the ``stw_tosm`` observer, the controllers ``hinf`` / ``ftc_hinf`` / ``smc`` / ``fl``, a
plant with three motors.  Anything the Python engine would treat as a sensor event (a missing or
frozen encoder sample) stops the kernel, and the episode is run again by the Python engine from
the start.

MuJoCo is called from the kernel through its C functions ``mj_step1`` / ``mj_step2`` on the
addresses of the plant's ``MjModel`` / ``MjData`` (the same library the Python bindings wrap);
the plant's health check (loop closure, tilt, MuJoCo warnings) runs in the kernel at the same
steps as in the Python engine.  The kernel releases the GIL, so threads can run several episodes
at once (`deltaftc.engine.batch`).  MuJoCo *warnings* end an episode as in the Python engine; a MuJoCo
*error* (mju_error: a corrupt model, an exhausted arena) raised inside the kernel cannot unwind
through compiled code and aborts the process -- run such a model with ``engine="python"``.
Compiled code is cached on disk (numba ``cache=True``) in a directory keyed by the source of
every compiled module, so an edit recompiles.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import sys
import threading
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from deltaftc._jit import jitable
from deltaftc.controllers.fl import fl_law
from deltaftc.controllers.ftc_hinf import switch_in_at
from deltaftc.controllers.hinf import hinf_law
from deltaftc.controllers.smc import smc_law
from deltaftc.engine.episode import health_code
from deltaftc.errors import DeltaFTCError
from deltaftc.fdi.detection import detector_channel
from deltaftc.model.robot import _mv, _terms_core
from deltaftc.observers.stw_tosm import stw_tosm_step
from deltaftc.sim import expr as _expr
from deltaftc.sim.faults import profile
from deltaftc.sim.plant import loop_violation, tilt_angle

SUPPORTED_CONTROLLERS = {"hinf": 0, "ftc_hinf": 1, "smc": 2, "fl": 3}
FAULT_CODES = {"expression": 0, "bias": 1, "loss_of_effectiveness": 2, "stuck": 3}

# kernel return codes
DONE, MODEL_FAILED, NON_FINITE, NEEDS_PYTHON, UNHEALTHY = 0, 1, 2, 3, 4
CHUNK = 100  # periods per kernel call (progress is reported between calls)

# state vector layout (float64)
_X1, _X2, _Z, _EI, _TAUP, _RES, _ABOVE, _ALARM, _FROZEN, _PREV = 0, 3, 6, 9, 12, 15, 18, 21, 24, 27
_DET, _KDET, _CAND, _ISO, _EVT, _NALARM, _YFAIL, _TERMSERR = 30, 31, 32, 33, 36, 39, 40, 43
_VMAX, _TMAX, _HCODE, _HVIOL, _HTILT = 44, 45, 46, 47, 48
_NSTATE = 49


class EngineUnavailable(DeltaFTCError):
    """The compiled engine was asked for but cannot run (numba missing, or unsupported scenario)."""


def available() -> str | None:
    """None when numba can be imported, else why not."""
    try:
        import numba  # noqa: F401
    except ImportError as exc:  # pragma: no cover - numba is a dependency
        return f"the compiled engine needs numba ({exc})"
    return None


def unsupported_reason(sc: Any, spec: Any, plant: Any = None) -> str | None:
    """Why the compiled engine cannot run this scenario/controller (on this plant), or None."""
    why = available()
    if why:
        return why
    if plant is not None and plant.model.nu != 3:
        return f"the compiled engine drives three motors; this plant's model has {plant.model.nu} actuators"
    where = f"scenario {sc.name!r} ({sc.source})"
    if sc.camera.enabled:
        return f"{where}: the compiled engine does not model the camera ([sensors.camera] enabled)"
    if sc.sensor_faults:
        return f"{where}: the compiled engine does not model sensor faults ([[faults.sensor]])"
    if sc.observer_type != "stw_tosm":
        return f"{where}: the compiled engine supports the stw_tosm observer only, not {sc.observer_type!r}"
    if spec.type not in SUPPORTED_CONTROLLERS:
        return f"controller {spec.name!r} of type {spec.type!r}: the compiled engine supports {', '.join(SUPPORTED_CONTROLLERS)}"
    for f in sc.faults.actuator:
        if f.type not in FAULT_CODES:
            return f"{where}: actuator fault type {f.type!r} is not supported by the compiled engine"
    try:
        _programs(sc.faults)
    except DeltaFTCError as exc:
        return f"{where}: {exc}"
    return None


# -- inputs ---------------------------------------------------------------------------------------
def _programs(faults: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(fault table, ops, args, constants, program table) for FaultSet `faults`.

    fault table rows: (type code, onset, nu, channel-1, value); program table rows (start, end)
    into ops/args: three per actuator fault (expression faults), then three for the disturbance."""
    ops: list[int] = []
    args: list[int] = []
    consts: list[float] = []
    table: list[tuple[int, int]] = []

    def add(texts: tuple[str, ...]) -> None:
        for text in texts:
            code, cs = _expr.to_program(text)
            start = len(ops)
            for op, arg in code:
                ops.append(op)
                args.append(arg + len(consts) if op == _expr.OP_CONST else arg)
            consts.extend(cs)
            table.append((start, len(ops)))

    rows = []
    for f in faults.actuator:
        rows.append((FAULT_CODES[f.type], f.onset, f.nu, max(f.channel - 1, 0), f.value))
        if f.type == "expression":
            add(f.texts)
        else:
            table.extend([(0, 0)] * 3)
    if faults.disturbance.exprs is not None:
        add(faults.disturbance.texts)
    return (
        np.array(rows, float).reshape(-1, 5),
        np.array(ops, np.int64),
        np.array(args, np.int64),
        np.array(consts + [0.0], float),
        np.array(table, np.int64).reshape(-1, 2),
    )


@lru_cache(maxsize=1)
def _mujoco_steps() -> tuple[int, int]:
    """Addresses of mj_step1 / mj_step2 in the MuJoCo library the Python bindings loaded."""
    import mujoco

    lib_dir = Path(mujoco.__file__).parent
    libs = sorted(lib_dir.glob("libmujoco.so*")) + sorted(lib_dir.glob("libmujoco*.dylib"))
    if not libs:  # pragma: no cover - platform without a bundled shared library
        raise EngineUnavailable(f"no libmujoco shared library in {lib_dir}")
    lib = ctypes.CDLL(str(libs[0]))
    return (
        ctypes.cast(lib.mj_step1, ctypes.c_void_p).value or 0,
        ctypes.cast(lib.mj_step2, ctypes.c_void_p).value or 0,
    )


# -- the kernel ------------------------------------------------------------------------------------
_KERNEL = None
_BARE = None
_call_mj = None  # the numba intrinsic calling a MuJoCo step function (made by _build)
_BUILD_LOCK = threading.Lock()


def source_modules() -> list[Any]:
    """Every module whose functions the kernel compiles (their source keys the on-disk cache)."""
    import deltaftc.controllers.fl as m_fl
    import deltaftc.controllers.ftc_hinf as m_ftc
    import deltaftc.controllers.hinf as m_hinf
    import deltaftc.controllers.smc as m_smc
    import deltaftc.observers.stw_tosm as m_obs
    from deltaftc import _jit
    from deltaftc.engine import episode
    from deltaftc.fdi import detection
    from deltaftc.model import robot
    from deltaftc.sim import faults, plant

    return [
        robot,
        faults,
        plant,
        episode,
        detection,
        _jit,
        _expr,
        m_hinf,
        m_ftc,
        m_smc,
        m_fl,
        m_obs,
        sys.modules[__name__],
    ]


def _source_key() -> str:
    """Hash of the source of `source_modules`: an edit to any of them recompiles."""
    h = hashlib.sha256()
    for m in source_modules():
        h.update(Path(m.__file__).read_bytes())
    return h.hexdigest()[:16]


def kernel():  # a numba dispatcher
    """The compiled chunk function (compiled, or loaded from the cache, on first use)."""
    global _KERNEL, _BARE
    with _BUILD_LOCK:
        if _KERNEL is None:
            _KERNEL, _BARE = _build()
    return _KERNEL


def warm() -> None:
    """Compile or load the kernel by running ten periods of the paper episode (a worker pool's
    forkserver calls this once, so that every forked worker inherits the loaded code)."""
    import dataclasses

    from deltaftc.engine.episode import run_episode
    from deltaftc.scenario.scenario import load_scenario

    sc = dataclasses.replace(load_scenario(), duration=0.01)
    run_episode(sc, sc.controllers[0], engine="compiled")


def bare_steps(plant: Any, tau: np.ndarray, force: np.ndarray) -> None:
    """The bare plant in compiled code (the bench's physics-only baseline): per period write the
    motor commands ``tau[k]`` and slider forces ``force[k]``, then the MuJoCo sub-steps; nothing else."""
    kernel()
    fn1, fn2 = _mujoco_steps()
    d = plant.data
    _BARE(fn1, fn2, plant.model._address, d._address, d.ctrl, d.qfrc_applied, np.asarray(plant.slider_dof, np.int64),
          np.ascontiguousarray(tau, float), np.ascontiguousarray(force, float), plant.substeps)  # fmt: skip


def run_loop(
    plant: Any, scenario: Any, robot: Any, controller: Any, observer: Any, detector: Any, diag: Any,
    t: np.ndarray, reference: Any, seed: int, S: dict[str, np.ndarray], qpos: np.ndarray, progress: Any,
) -> tuple[str, str | None, int, float, float] | None:  # fmt: skip
    """Run the episode loop compiled; fills S and qpos in place and updates the detector's and the
    diagnoser's decisions.  Returns (status, reason, last, max violation, max tilt), or None when
    the Python engine must run the episode instead (a sensor event)."""
    from deltaftc.engine.episode import health_reason, model_failure_reason, non_finite_reason
    from deltaftc.model.robot import _model_constants, terms_error

    n = len(t)
    m, d = plant.model, plant.data
    fn1, fn2 = _mujoco_steps()
    sc = scenario
    std = sc.encoder_noise_std
    noise = np.random.default_rng(seed).normal(0.0, std, (n, 3)) if std > 0 else np.zeros((n, 3))  # = Encoders.read
    kind = SUPPORTED_CONTROLLERS[controller.name]
    cp = controller.params
    a = b = wu2 = lam = k_s = eta = phi = kd = kp = ramp = 0.0
    if kind <= 1:
        a, b, wu2 = controller._gain_consts()
        ramp = float(getattr(cp, "ramp_time", 0.0))
    elif kind == 2:
        lam, k_s, eta, phi = controller.gains()
    else:
        kd, kp = controller.gains()
    op = observer.params
    g2, g1, g0 = op.gains
    obs_n = int(op.substeps)
    dp = detector.params
    det_a = detector.gain
    thr = np.asarray(dp.threshold, float)
    fp = np.array(
        [controller.dt, sc.saturation, a, b, wu2, lam, k_s, eta, phi, kd, kp, ramp, g2, g1, g0, sc.dt_control / obs_n,
         det_a, thr[0], thr[1], thr[2], dp.hold_time, dp.release_ratio, dp.isolation_window, diag.confirm],
        float,
    )  # fmt: skip
    fa, ops, args, consts, prog = _programs(sc.faults)
    ip = np.array(
        [*plant.slider_qpos, *plant.slider_dof, *plant.encoder_adr, plant.platform_body, plant.platform_dof,
         plant.substeps, kind, obs_n, diag.params.freeze_samples, std > 0, bool(getattr(cp, "filtered", True)),
         bool(getattr(cp, "true_velocity", False)), len(fa), sc.faults.disturbance.exprs is not None,
         plant.platform_qpos + 3],
        np.int64,
    )  # fmt: skip
    K = np.array(_model_constants(robot), float)
    nflat = np.array(robot.n, float).ravel()
    st = np.zeros(_NSTATE)
    st[_ABOVE : _ABOVE + 3] = np.nan
    st[_PREV : _PREV + 3] = np.nan
    st[_CAND] = np.nan
    out = np.full((len(S), n, 3), np.nan)  # every series (SERIES order) as a row of one block
    for i, name in enumerate(S):
        S[name] = out[i]
    alarms = np.zeros((3 * n + 3, 2))
    stack = np.zeros(max(8, len(ops) + 1))
    env = np.zeros(len(_expr.VARIABLES))
    work = np.zeros(12)
    ref_q, ref_qd, ref_qdd, ref_p = (np.ascontiguousarray(x, float) for x in (reference.q, reference.qd,
                                                                            reference.qdd, reference.p))  # fmt: skip
    run = kernel()
    status, reason, last = "ok", None, n
    warn = d.warning.number  # a view onto MjData's warning counters
    loop_a, loop_b = np.asarray(plant._loop_a, np.int64), np.asarray(plant._loop_b, np.int64)
    k = 0
    while k < n:
        k1 = min((k // CHUNK + 1) * CHUNK, n) - 1
        code, kk = run(
            k, k1, fn1, fn2, m._address, d._address, d.qpos, d.qvel, d.xpos, d.ctrl, d.qfrc_applied, d.sensordata,
            d.site_xpos, warn, ip, fp, K, nflat, loop_a, loop_b, plant._q0_platform, t, noise, ref_q, ref_qd, ref_qdd,
            ref_p, fa, ops, args, consts, prog, st, out, qpos, alarms, stack, env, work,
        )  # fmt: skip
        if code == NEEDS_PYTHON:
            return None
        if code == MODEL_FAILED:
            exc = terms_error(int(st[_TERMSERR]), tuple(float(x) for x in st[_YFAIL : _YFAIL + 3]))
            status, reason, last = "diverged", model_failure_reason(t[kk], exc), kk
            break
        if code == NON_FINITE:
            status, reason, last = "diverged", non_finite_reason(t[kk]), kk + 1
            break
        if code == UNHEALTHY:
            reason = health_reason(int(st[_HCODE]), plant, float(st[_HVIOL]), float(st[_HTILT]), t[kk] + sc.dt_control)
            status, last = "diverged", kk + 1
            break
        if progress is not None and (k1 + 1) % 100 == 0:
            progress(100 * ((k1 + 1) // 100 - k // 100))
        k = k1 + 1
    max_viol, max_tilt = float(st[_VMAX]), float(st[_TMAX])
    # the decisions, as the Python engine's objects hold them
    na = int(st[_NALARM])
    detector.alarms = [(t[int(kk)], int(c)) for kk, c in alarms[:na]]
    if st[_DET]:
        kd_ = int(st[_KDET])
        diag.actuator_detected, diag.t_detect = True, t[kd_]
        for c in range(3):
            if st[_EVT + c]:
                diag._event(t[kd_], "actuator", "actuator", c + 1, "observer residual")
        diag.isolated |= {c + 1 for c in range(3) if st[_ISO + c]}
    return status, reason, last, max_viol, max_tilt


def _build():
    import numba
    from llvmlite import ir
    from numba.core import types
    from numba.extending import intrinsic

    @intrinsic
    def call_mj(typingctx, fn, m, d):  # numba intrinsic signature
        """Call ``void fn(const mjModel*, mjData*)`` at address fn."""

        def codegen(context, builder, signature, args):
            i8p = ir.IntType(8).as_pointer()
            fnty = ir.FunctionType(ir.VoidType(), [i8p, i8p])
            f = builder.inttoptr(args[0], fnty.as_pointer())
            builder.call(f, [builder.inttoptr(args[1], i8p), builder.inttoptr(args[2], i8p)])
            return context.get_dummy_value()

        return types.void(types.intp, types.intp, types.intp), codegen

    global _call_mj
    _call_mj = call_mj
    cache_dir = Path(os.environ.get("DELTAFTC_CACHE_DIR") or Path.home() / ".cache" / "deltaftc") / (
        f"numba-{numba.__version__}-{_source_key()}"
    )
    try:
        cache_dir.mkdir(parents=True, exist_ok=True)
        numba.config.CACHE_DIR = str(cache_dir)
        cache = True
    except OSError:  # read-only home: compile in every process
        cache = False
    if not cache or not any(cache_dir.rglob("*.nbi")):
        where = f"cached in {cache_dir}" if cache else "not cached: set DELTAFTC_CACHE_DIR to a writable folder"
        print(f"deltaftc: compiling the episode loop (first use, ~10 s; {where})", file=sys.stderr, flush=True)
    jit = numba.njit(cache=cache, nogil=True, error_model="numpy")
    return jit(_chunk), jit(_bare)


def _bare(fn1, fn2, m_ptr, d_ptr, ctrl, qfrc, dof, tau, force, substeps):
    for k in range(tau.shape[0]):
        for i in range(3):
            ctrl[i] = tau[k, i]
            qfrc[dof[i]] = force[k, i]
        for _ in range(substeps):
            _call_mj(fn2, m_ptr, d_ptr)
            _call_mj(fn1, m_ptr, d_ptr)


@jitable
def _eval_program(ops, args, consts, start, end, env, stack):
    """Evaluate one expression program (mirrors the closures of `expr.compile_expr`)."""
    sp = 0
    for i in range(start, end):
        op = ops[i]
        if op == 0:  # OP_CONST
            stack[sp] = consts[args[i]]
            sp += 1
        elif op == 1:  # OP_VAR
            stack[sp] = env[args[i]]
            sp += 1
        elif op < 8:
            if op == 7:  # OP_NEG
                stack[sp - 1] = -stack[sp - 1]
                continue
            sp -= 1
            a, b = stack[sp - 1], stack[sp]
            if op == 2:
                stack[sp - 1] = a + b
            elif op == 3:
                stack[sp - 1] = a - b
            elif op == 4:
                stack[sp - 1] = a * b
            elif op == 5:
                stack[sp - 1] = a / b
            else:
                stack[sp - 1] = a**b
        elif op == 8:  # OP_MIN: Python's min keeps the first unless a later one is smaller
            sp -= 1
            if stack[sp] < stack[sp - 1]:
                stack[sp - 1] = stack[sp]
        elif op == 9:  # OP_MAX
            sp -= 1
            if stack[sp] > stack[sp - 1]:
                stack[sp - 1] = stack[sp]
        else:  # OP_FUNC + index in expr.FUNC1
            x = stack[sp - 1]
            f = op - 16
            if f == 0:
                x = math.sin(x)
            elif f == 1:
                x = math.cos(x)
            elif f == 2:
                x = math.tan(x)
            elif f == 3:
                x = math.exp(x)
            elif f == 4:
                x = math.log(x)
            elif f == 5:
                x = math.sqrt(x)
            elif f == 6:
                x = abs(x)
            elif f == 7:
                x = math.tanh(x)
            elif f == 8:
                x = float((x > 0.0) - (x < 0.0))
            else:
                x = 1.0 if x >= 0.0 else 0.0
            stack[sp - 1] = x
    return stack[0]


def _chunk(  # the whole period, flat on purpose
    k0, k1, fn1, fn2, m_ptr, d_ptr, qpos, qvel, xpos, ctrl, qfrc, sens, site_xpos, warn,
    ip, fp, K, nflat, loop_a, loop_b, q0p, t, noise, rq, rqd, rqdd, rp,
    fa, ops, args, consts, prog, st, out, qlog, alarms, stack, env, work,
):  # fmt: skip
    """Periods k0..k1 (inclusive) of the episode loop; returns (code, k).  Mirrors episode.run_episode."""
    sq0, sq1, sq2, sd0, sd1, sd2 = ip[0], ip[1], ip[2], ip[3], ip[4], ip[5]
    e0, e1, e2, pbody, pdof, substeps = ip[6], ip[7], ip[8], ip[9], ip[10], ip[11]
    kind, obs_n, freeze_samples, noise_on, filtered, truevel = ip[12], ip[13], ip[14], ip[15], ip[16], ip[17]
    nfaults, dist_on = ip[18], ip[19]
    dt, sat, ga, gb, wu2, lam, kk, eta, phi = fp[0], fp[1], fp[2], fp[3], fp[4], fp[5], fp[6], fp[7], fp[8]
    kd, kp, ramp, g2, g1, g0, h, det_a = fp[9], fp[10], fp[11], fp[12], fp[13], fp[14], fp[15], fp[16]
    hold, release, iso_window, confirm = fp[20], fp[21], fp[22], fp[23]
    n, quat_adr = t.shape[0], ip[20]
    for k in range(k0, k1 + 1):
        tk = t[k]
        # truth at the start of the period (plant.q, plant.qd)
        qt0, qt1, qt2 = qpos[sq0], qpos[sq1], qpos[sq2]
        vt0, vt1, vt2 = qvel[sd0], qvel[sd1], qvel[sd2]
        # encoders: MuJoCo jointpos sensors + noise (Encoders.read)
        y0, y1, y2 = sens[e0], sens[e1], sens[e2]
        if noise_on:
            y0, y1, y2 = y0 + noise[k, 0], y1 + noise[k, 1], y2 + noise[k, 2]
        # Diagnoser.reading without camera: a missing or frozen sample is a sensor event -> Python engine
        if math.isnan(y0) or math.isnan(y1) or math.isnan(y2):
            return NEEDS_PYTHON, k
        for i, yi in enumerate((y0, y1, y2)):
            st[_FROZEN + i] = st[_FROZEN + i] + 1.0 if yi == st[_PREV + i] else 0.0
            st[_PREV + i] = yi
            if noise_on and st[_FROZEN + i] >= freeze_samples:
                return NEEDS_PYTHON, k
        # the controller's model at the reading (robot.model_terms)
        code, flat = _terms_core(K, y0, y1, y2)
        if code != 0:
            st[_YFAIL], st[_YFAIL + 1], st[_YFAIL + 2], st[_TERMSERR] = y0, y1, y2, code
            return MODEL_FAILED, k
        p, _sinv, J, M, Minv, G, L, Km = flat
        # observer (STWTOSM.reset / update with the previous period's command)
        if k == 0:
            x1 = (y0, y1, y2)
            x2 = (0.0, 0.0, 0.0)
            z = (0.0, 0.0, 0.0)
        else:
            x1, x2, z = stw_tosm_step(
                obs_n, h, g2, g1, g0, st[_TAUP : _TAUP + 3], Minv, G, Km, J, nflat, st[_X1 : _X1 + 3],
                st[_X2 : _X2 + 3], st[_Z : _Z + 3], (y0, y1, y2),
            )  # fmt: skip
        for i in range(3):
            st[_X1 + i], st[_X2 + i], st[_Z + i] = x1[i], x2[i], z[i]
        fe = _mv(M, z[0], z[1], z[2])
        # Detector.update (the same per-channel function)
        for i in range(3):
            r, above, on, rose = detector_channel(
                tk, st[_RES + i], fe[i], det_a, fp[17 + i], st[_ABOVE + i], st[_ALARM + i] != 0.0, hold, release
            )
            st[_RES + i], st[_ABOVE + i], st[_ALARM + i] = r, above, 1.0 if on else 0.0
            if rose:
                na = int(st[_NALARM])
                if na < alarms.shape[0]:
                    alarms[na, 0], alarms[na, 1] = k, i + 1
                st[_NALARM] = na + 1
        over = (
            abs(st[_RES]) > fp[17],
            abs(st[_RES + 1]) > fp[18],
            abs(st[_RES + 2]) > fp[19],
        )
        # Diagnoser.actuator without camera (no sensor event can have happened)
        if st[_DET] != 0.0:
            if tk - t[int(st[_KDET])] <= iso_window:
                for i in range(3):
                    if over[i]:
                        st[_ISO + i] = 1.0
        elif st[_ALARM] == 0.0 and st[_ALARM + 1] == 0.0 and st[_ALARM + 2] == 0.0:
            st[_CAND] = math.nan
        else:
            if math.isnan(st[_CAND]):
                st[_CAND] = tk
            if not tk - st[_CAND] < confirm - 1e-12:
                st[_DET], st[_KDET] = 1.0, k
                anyover = over[0] or over[1] or over[2]
                for i in range(3):
                    if over[i] if anyover else st[_ALARM + i] != 0.0:
                        st[_ISO + i] = 1.0
                        st[_EVT + i] = 1.0
        detected = st[_DET] != 0.0
        t_det = t[int(st[_KDET])] if detected else 0.0
        # controller
        r_q, r_qd, r_qdd = rq[k], rqd[k], rqdd[k]
        if kind <= 1:
            vel = (vt0, vt1, vt2) if truevel else x2
            tau, ei = hinf_law(ga, gb, wu2, dt, (y0, y1, y2), vel, r_q, r_qd, r_qdd, st[_EI : _EI + 3], J, nflat, L,
                               Km, M, Minv, G)  # fmt: skip
            for i in range(3):
                st[_EI + i] = ei[i]
            if kind == 1 and detected:
                s = switch_in_at(tk, t_det, ramp)
                if s > 0.0:
                    f = (st[_RES], st[_RES + 1], st[_RES + 2]) if filtered else fe
                    tau = (tau[0] - s * f[0], tau[1] - s * f[1], tau[2] - s * f[2])
        elif kind == 2:
            tau = smc_law(lam, kk, eta, phi, (y0, y1, y2), x2, r_q, r_qd, r_qdd, J, nflat, L, M, G)
        else:
            tau = fl_law(kd, kp, (y0, y1, y2), x2, r_q, r_qd, r_qdd, J, nflat, L, M, G)
        # saturation (ndarray.clip)
        ts, dl, ds, o = work[0:3], work[3:6], work[6:9], work[9:12]  # scratch rows: no allocation per period
        ts[0], ts[1], ts[2] = tau[0], tau[1], tau[2]
        for i in range(3):
            if ts[i] < -sat:
                ts[i] = -sat
            if ts[i] > sat:
                ts[i] = sat
        # actuator faults and disturbance on the true state (FaultSet.evaluate)
        env[0], env[1], env[2], env[3], env[4], env[5], env[6] = tk, qt0, qt1, qt2, vt0, vt1, vt2
        env[7], env[8], env[9] = ts[0], ts[1], ts[2]
        dl[0] = dl[1] = dl[2] = 0.0
        for j in range(nfaults):
            b = profile(tk, fa[j, 1], fa[j, 2])
            if b == 0.0:
                continue
            o[0] = o[1] = o[2] = 0.0
            ftype, c = int(fa[j, 0]), int(fa[j, 3])
            if ftype == 0:
                for i in range(3):
                    o[i] = _eval_program(ops, args, consts, prog[3 * j + i, 0], prog[3 * j + i, 1], env, stack)
            elif ftype == 1:
                o[c] = fa[j, 4]
            elif ftype == 2:
                o[c] = -fa[j, 4] * ts[c]
            else:
                o[c] = fa[j, 4] - ts[c]
            for i in range(3):
                dl[i] += b * o[i]
        ds[0] = ds[1] = ds[2] = 0.0
        if dist_on:
            for i in range(3):
                ds[i] = _eval_program(ops, args, consts, prog[3 * nfaults + i, 0], prog[3 * nfaults + i, 1], env, stack)
        # the record (SERIES order of deltaftc.record)
        pv = _mv(J, x2[0], x2[1], x2[2])
        for i in range(3):
            out[0, k, i] = (qt0, qt1, qt2)[i]
            out[1, k, i] = (vt0, vt1, vt2)[i]
            out[2, k, i] = (y0, y1, y2)[i]
            out[3, k, i] = (y0, y1, y2)[i]
            out[6, k, i] = r_q[i]
            out[7, k, i] = r_qd[i]
            out[8, k, i] = x2[i]
            out[9, k, i] = z[i]
            out[10, k, i] = fe[i]
            out[11, k, i] = st[_RES + i]
            out[12, k, i] = tau[i]
            out[13, k, i] = ts[i]
            out[14, k, i] = dl[i]
            out[15, k, i] = ds[i]
            out[16, k, i] = ts[i] + dl[i] + ds[i]
            out[17, k, i] = xpos[pbody, i]
            out[18, k, i] = rp[k, i]
            out[19, k, i] = qvel[pdof + i]
            out[20, k, i] = pv[i]
        qlog[k, :] = qpos
        if not (
            math.isfinite(tau[0]) and math.isfinite(tau[1]) and math.isfinite(tau[2])
            and math.isfinite(x2[0]) and math.isfinite(x2[1]) and math.isfinite(x2[2])
        ):  # fmt: skip
            return NON_FINITE, k
        # Plant.step: motor commands, extra slider forces, mj_step2 then mj_step1 per sub-step
        ctrl[0], ctrl[1], ctrl[2] = ts[0], ts[1], ts[2]
        qfrc[sd0], qfrc[sd1], qfrc[sd2] = dl[0] + ds[0], dl[1] + ds[1], dl[2] + ds[2]
        for _ in range(substeps):
            _call_mj(fn2, m_ptr, d_ptr)
            _call_mj(fn1, m_ptr, d_ptr)
        for i in range(3):
            st[_TAUP + i] = ts[i]
        # the plant's health every 10th period (episode.health_check)
        if k % 10 == 0 or k == n - 1:
            finite = True
            for v in qpos:
                if not math.isfinite(v):
                    finite = False
            nwarn = 0
            for w in warn:
                nwarn += w
            viol = loop_violation(site_xpos, loop_a, loop_b)
            tilt = tilt_angle(q0p, qpos, quat_adr)
            if viol > st[_VMAX]:
                st[_VMAX] = viol
            if tilt > st[_TMAX]:
                st[_TMAX] = tilt
            hc = health_code(finite, nwarn, viol, tilt)
            if hc != 0:
                st[_HCODE], st[_HVIOL], st[_HTILT] = hc, viol, tilt
                return UNHEALTHY, k
    return DONE, k1
