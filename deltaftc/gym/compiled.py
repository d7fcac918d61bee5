"""The compiled control period for a step-by-step caller: one compiled call per env.step.

The period is `deltaftc.engine.period` (``sense`` / ``act``, the same functions the compiled
engine's chunk loop runs); a policy acts between the two, so a step here is the second half of
period k with the policy's command and the first half of period k + 1:

    act(k, command):     saturation, actuator faults, disturbance, locks, the record's row, MuJoCo, health
    sense(k + 1):        readings, sensor diagnosis, model terms, observer, detector, actuator decision,
                         and in residual mode the base controller's law

What is gym-specific is only how the episode's records cross into compiled code.  Passing the ~100
arrays of the records (`kernel.loop_records`) at every call would cost more than the period
itself (numba unboxes each one), so `begin` moves them once into a numba typed List -- one object
to unbox per call -- and keeps the period's `Sensed` record in a second one.  `CompiledStepper`
steps one episode; `CompiledBatch` steps N in one call, in threads (numba's ``prange``) where the
machine has more than one core.  The record is the compiled engine's bit for bit
(tests/test_gym.py).  Supported where the kernel is (`kernel.unsupported_reason`); elsewhere the
environment runs the Python stepper (`deltaftc.gym.loop.Stepper`).
"""

from __future__ import annotations

import threading
import time
import warnings
from typing import Any, NamedTuple

import numpy as np

from deltaftc._jit import jitable
from deltaftc.engine import kernel, period
from deltaftc.engine.episode import episode_record
from deltaftc.engine.kernel import Records, alarms_of, graded_outcome, loop_records, stop_reason
from deltaftc.engine.period import DONE, act, law_input, sense
from deltaftc.engine.setup import Episode
from deltaftc.engine.stages import row3
from deltaftc.gym.rows import ROW, conclude_step, write_step, write_view
from deltaftc.interface import RefSample
from deltaftc.record import EpisodeResult

__all__ = ["CompiledBatch", "CompiledStepper", "GymArrays", "step_functions"]


class GymArrays(NamedTuple):
    """A stepper's own arrays beside the episode's records (boxed with them, `begin`)."""

    row: np.ndarray  # (ROW,) what the step shows (`deltaftc.gym.rows`)
    a: np.ndarray  # (3,) the policy's action of the step
    base: np.ndarray  # (3,) the base controller's command of the sensed period (residual mode)
    held: np.ndarray  # (3,) the last reading of each encoder (the observation holds it over a dropout)
    p_hold: np.ndarray  # (3,) the last camera sample


_FUNCTIONS: dict[tuple[Any, ...], list[Any]] = {}
_LOCK = threading.Lock()


@jitable
def _sensed(k, s, inp, sen, ctl, det, dg, w, g, residual, law):
    """After the first half of period k (`sense` gave s): the row's view blocks and, in residual
    mode, the base law's command into g.base."""
    a = dg.state.act[0]
    write_view(g.row, k, inp.t[k], w.y_raw, w.y, g.held, inp.ref_q, inp.ref_qd, inp.ref_qdd, w.tau_prev,
               sen.samples.p, s.j0, s.j1, g.p_hold, inp.ref_p[0], s.qd_hat, s.z_hat, s.res, det.state.estimate,
               s.q_true, a["detected"], a["t_unrecoverable"])  # fmt: skip
    if residual:
        ref = RefSample(row3(inp.ref_q, k), row3(inp.ref_qd, k), row3(inp.ref_qdd, k))
        tau = law(ctl.params, ctl.state, inp.t[k], law_input(s, det, dg), ref, s.m)
        for i in range(3):
            g.base[i] = tau[i]


@jitable
def _step_one(mj, lay, inp, sen, ctl, obs, det, dg, ft, log, w, g, sb, j, k, residual, law, observer_start,
              observer_step):  # fmt: skip
    """Second half of period k with the action g.a (+ the base law's command in residual mode), then
    the first half of period k + 1, its `Sensed` record kept in sb[j]; returns (code, the period it
    stopped in).  The records come unpacked and borrowed (`kernel.install_intrinsics`): the callers
    take them out of their box once per call (numba increfs each of the records' ~100 arrays at
    every unpacking, ~1.7 us each time) and pass them on without reference counts."""
    s = sb[j]
    a, base = g.a, g.base
    if residual:
        tau = (base[0] + a[0], base[1] + a[1], base[2] + a[2])
    else:
        tau = (a[0], a[1], a[2])
    code = act(k, tau, s, mj, lay, inp, sen, dg, ft, log, w)
    qpos, sq = mj.qpos, lay.slider_qpos
    write_step(g.row, k, log.series, inp.dt, (qpos[sq[0]], qpos[sq[1]], qpos[sq[2]]), inp.ref_q)
    if code != DONE:
        return code, k
    k = k + 1
    if k >= inp.t.shape[0]:
        return DONE, k
    code, s1 = sense(k, mj, lay, inp, sen, obs, det, dg, log, w, observer_start, observer_step)
    if code == DONE:
        _sensed(k, s1, inp, sen, ctl, det, dg, w, g, residual, law)
    sb[j] = s1
    return code, k


def _make(law: Any, observer_start: Any, observer_step: Any) -> tuple[Any, Any, Any]:
    """The three functions compiled per (controller law, observer): begin, step, step_many."""
    from numba import prange
    from numba.typed import List

    def begin(r, g, residual):
        """The first half of period 0; returns (code, the records' box, the sensed period's box)."""
        mj, lay, inp, sen, ctl, obs, det, dg, _ft, log, w = period.borrowed(r)
        code, s = sense(0, mj, lay, inp, sen, obs, det, dg, log, w, observer_start, observer_step)
        if code == DONE:
            _sensed(0, s, inp, sen, ctl, det, dg, w, g, residual, law)
        rb = List()
        rb.append((r, g))
        sb = List()
        sb.append(s)
        return code, rb, sb

    def step(rb, sb, k, residual):
        r, g = rb[0]
        mj, lay, inp, sen, ctl, obs, det, dg, ft, log, w = period.borrowed(r)
        return _step_one(mj, lay, inp, sen, ctl, obs, det, dg, ft, log, w, g, sb, 0, k, residual, law,
                         observer_start, observer_step)  # fmt: skip

    def step_many(rbs, sbs, ks, live, residual, codes, ns, lock_ks, rule, out):
        """`step` of every live member i (live[i]): codes[i] and ks[i] updated, and the step concluded
        into out[i] (`conclude_step`; ``rule``: max_error, error_scale, effort_weight, saturation,
        worst step reward; ns, lock_ks: each member's periods and first locked period)."""
        for i in prange(len(ks)):
            if live[i]:
                j = int(i)  # prange's index is unsigned; the typed lists take a signed one (CompiledBatch)
                r, g = rbs[j]
                mj, lay, inp, sen, ctl, obs, det, dg, ft, log, w = period.borrowed(r)
                k0 = ks[j]
                code, kk = _step_one(mj, lay, inp, sen, ctl, obs, det, dg, ft, log, w, g, sbs, j, k0, residual, law,
                                     observer_start, observer_step)  # fmt: skip
                codes[j], ks[j] = code, kk
                conclude_step(g.row, k0, ns[j], lock_ks[j], code != DONE, rule[0], rule[1], rule[2], rule[3],
                              rule[4], out[j])  # fmt: skip
            else:  # a member not stepped: nothing concluded (no flag, no reward)
                for c in range(out.shape[1]):
                    out[int(i), c] = 0.0

    return begin, step, step_many


def step_functions(e: Episode, batch: bool = False) -> list[Any]:
    """The compiled [begin, step] (and, with ``batch``, step_many) of the episode's controller law
    and observer: compiled, or loaded from the on-disk cache, once per process."""
    c, o = type(e.controller), type(e.observer)
    key = (c.law, o.start, o.step)
    with _LOCK:
        if key not in _FUNCTIONS:
            begin, step, _many = _make(*key)
            _FUNCTIONS[key] = [kernel.compile_loop(begin, "the Gymnasium reset"),
                               kernel.compile_loop(step, "the Gymnasium step")]  # fmt: skip
        fns = _FUNCTIONS[key]
        if batch and len(fns) == 2:
            fns.append(kernel.compile_loop(_make(*key)[2], "the vector env's batched step", parallel=True))
        return fns


class CompiledStepper:
    """One prepared episode (`prepare_episode`) run step by step in compiled code (module docstring).

    ``row`` and ``action``: arrays to use as the step's row and action buffer (a vector env passes
    its members' rows of one (N, ROW) array); by default the stepper's own."""

    def __init__(self, e: Episode, label: str, residual: bool, row: np.ndarray | None = None,
                 action: np.ndarray | None = None, batch: bool = False):  # fmt: skip
        self.e, self.label, self.residual = e, label, bool(residual)
        self.wall0 = time.perf_counter()
        self.records: Records = loop_records(e)
        self.w = self.records.w
        self.fns = step_functions(e, batch)
        self.g = GymArrays(
            row=np.zeros(ROW) if row is None else row,
            a=np.zeros(3) if action is None else action,
            base=np.zeros(3),
            held=np.full(3, np.nan),
            p_hold=np.full(3, np.nan),
        )
        self.row = self.g.row
        self.rb: Any = None  # the records' box (numba typed List), made by begin()
        self.sb: Any = None  # the sensed period's box
        self.status: str = "ok"
        self.reason: str | None = None
        self.last = e.n
        self.k = -1
        self.traceback: str | None = None
        self._entry: Any = None

    @property
    def done(self) -> bool:
        return self.status != "ok"

    def finish(self, code: int, kk: int) -> int:
        """Take a compiled step's return (code, period): the current period, and the outcome when it ended."""
        self.k = kk
        if code != DONE:
            self.status, self.reason, self.last = stop_reason(code, kk, self.e, self.records)
        return code

    def begin(self) -> bool:
        """The first half of period 0; False when the episode cannot start (`reason`)."""
        code, self.rb, self.sb = self.fns[0](self.records, self.g, self.residual)
        return self.finish(int(code), 0) == DONE

    def advance(self, a: np.ndarray | None = None) -> int:
        """The second half of the current period with the policy's action a (None: the one already
        in the action buffer), then the next period's first half; returns the period's code (DONE:
        it went on)."""
        if a is not None:
            self.g.a[:] = a
        entry = self._entry
        if entry is None:  # the first step: numba's dispatch, then its compiled entry point from now on
            fn = self.fns[1]
            args = (self.rb, self.sb, self.k, self.residual)
            code, kk = fn(*args)
            ov = fn.overloads.get(tuple(fn.typeof_pyval(x) for x in args))
            self._entry = ov.entry_point if ov is not None else fn
        else:
            code, kk = entry(self.rb, self.sb, self.k, self.residual)
        self.k = kk
        if code != DONE:
            self.finish(code, kk)
        return code

    def stop(self, k: int, status: str, reason: str) -> None:
        self.status, self.reason, self.last = status, reason, k + 1

    def result(self, last: int | None = None) -> EpisodeResult:
        """The record as `run_episode(engine="compiled")` returns it (periods 0..last-1)."""
        e = self.e
        n = self.last if last is None else last
        out = graded_outcome(e, self.records, self.status, self.reason, n)
        alarms = alarms_of(e, self.records, n)
        return episode_record(e, self.label, out, self.wall0, {"engine": "compiled", "gym": True}, alarms, copy=True)


class CompiledBatch:
    """N compiled steppers of one (law, observer) stepped in one call (`step_many`, numba threads).

    Each member is a `CompiledStepper` made with ``batch=True`` that has begun; `advance(live)`
    steps the live members with the actions already in their buffers and leaves each member's
    status and outcome as its own `advance` would (the same compiled period, records and rows);
    the members' periods are in `ks` (a member's own ``k`` is set only when its episode stops)."""

    def __init__(self, members: list[CompiledStepper]):
        from numba.typed import List

        self.members = members
        self.many = members[0].fns[2]
        self.rbs, self.sbs = List(), List()
        for m in members:
            self.rbs.append(m.rb[0])
            self.sbs.append(m.sb[0])
        self.residual = members[0].residual
        self.ks = np.array([m.k for m in members], np.int64)
        self.codes = np.zeros(len(members), np.int64)
        self._first = True
        n = len(members)
        self.ns = np.array([m.e.n for m in members], np.int64)  # each member's periods
        self.lock_ks = self.ns.copy()  # each member's first locked period (set_rule)
        self.rule = np.zeros(5)  # max_error, error_scale, effort_weight, saturation, worst step reward
        self.out = np.zeros((n, 5))  # each live member's step concluded (`conclude_step`)

    def set_rule(self, rule: tuple[float, ...], lock_ks: np.ndarray) -> None:
        """The termination rule and reward every member's step is concluded by (`conclude_step`);
        ``lock_ks`` (int64, one per member) is kept, not copied: its owner updates a member's entry
        when that member starts a new episode."""
        self.rule[:] = rule
        self.lock_ks = lock_ks

    def replace(self, i: int, m: CompiledStepper) -> None:
        """Member i is now the stepper m (a new episode of that slot, already begun)."""
        self.members[i] = m
        self.rbs[i] = m.rb[0]
        self.sbs[i] = m.sb[0]
        self.ks[i] = m.k
        self.ns[i] = m.e.n

    def advance(self, live: np.ndarray) -> None:
        if len(self.members) == 1:  # one member: its own step, without the threads' start-up
            self.out[0] = 0.0
            if live[0]:
                m, k0 = self.members[0], int(self.ks[0])
                self.codes[0] = code = m.advance()
                self.ks[0] = m.k
                r = self.rule
                conclude_step(m.row, k0, int(self.ns[0]), int(self.lock_ks[0]), code != DONE, r[0], r[1], r[2], r[3],
                              r[4], self.out[0])  # fmt: skip
            return
        self.codes[:] = DONE
        args = (
            self.rbs,
            self.sbs,
            self.ks,
            live,
            self.residual,
            self.codes,
            self.ns,
            self.lock_ks,
            self.rule,
            self.out,
        )
        if self._first:  # numba compiles prange's unsigned index into the typed lists' signed one: say nothing
            self._first = False
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", "unsafe cast from uint64 to int64")
                self.many(*args)
        else:
            self.many(*args)
        # a member's period stays in ks (the vector env reads it there); the ones that stopped take their outcome
        for i in np.flatnonzero(self.codes != DONE) if (self.codes != DONE).any() else ():
            self.members[i].finish(int(self.codes[i]), int(self.ks[i]))
