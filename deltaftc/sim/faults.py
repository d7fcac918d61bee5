"""Actuator faults and disturbances (paper eqs 28-30, 48, 49) and the slider lock.

Faults act on the actuator channel after saturation (eq 30: tau = tau_nominal + delta_tau);
each has a time profile beta(t - T_f) = 1 - exp(-nu (t - T_f)) for t >= T_f (eq 29, with
the minus sign the paper drops; nu -> inf is an abrupt fault, small nu an incipient one).
All applied-force terms are evaluated on the *true* plant state: they are physics.

Every actuator fault is active on its windows [s, e): one window [onset, onset + duration)
(``duration`` defaults to inf: a permanent fault) or, for ``intermittent``, a list of windows.
On a window starting at s, with beta = beta(t - s), the fault types are (channel c, tau the
saturated command, `value` the fault's magnitude):

* ``expression``: delta_tau_i = beta f_i(q, qd, tau, t, x, y, z, J, M, G) per channel (eq 48);
* ``bias``: delta_tau_c = beta value (N);
* ``loss_of_effectiveness``: applied_c = (1 - beta k) tau_c, i.e. delta_tau_c = -beta k tau_c;
* ``stuck``: the actuator delivers a constant force: applied_c = value (N), delta_tau_c = beta (value - tau_c);
* ``gain_drift``: effectiveness drifting with time, bounded at zero:
  applied_c = (1 - min(rate (t - s), 1)) tau_c, delta_tau_c = -beta min(rate (t - s), 1) tau_c (rate in 1/s);
* ``dropout``: the command is lost: applied_c = 0, delta_tau_c = -beta tau_c;
* ``intermittent``: a bias that comes and goes: delta_tau_c = beta value on each window, 0 between;
  the windows are given (``windows``) or drawn from a seeded pattern (exponential on and off
  durations of means ``mean_on`` / ``mean_off``, `intermittent_windows`);
* ``locked``: the slider is mechanically locked: it holds the position q_c(s) it had at the
  window's start, whatever the motor commands.  The lock is a stiff position servo on the slider
  joint, evaluated at every MuJoCo step (h = 0.5 ms) on the true state:
  f_lock = -k (q_c - q_c(s)) - b qd_c with k = m / h^2 and b = m / h (m: the slider's own
  inertia, `sim.plant.lock_gains`): a dead-beat discrete spring-damper that holds within
  0.02 mm against the 100 N saturation; f_lock is the ``lock_force`` series (at each period's start).

Each kind's name, code, keys, ranges, units and description are in one table,
`deltaftc.sim.fault_kinds.FAULT_KINDS`; its force law is its branch of `fault_forces` below.
A `FaultSet` compiles into a `FaultTable` (one row per fault window, the expression programs
concatenated; `fault_arrays`: the same as the compiled engine's arrays); `fault_forces` (jitable)
evaluates it, and `lock_targets` the lock, in both engines.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np

from deltaftc._jit import jitable
from deltaftc.model.robot import terms_core
from deltaftc.sim.expr import MODEL_VARIABLES, VARIABLES, Fn, compile_expr, eval_program
from deltaftc.sim.fault_kinds import (
    BIAS,
    DROPOUT,
    EXPRESSION,
    FAULT_KINDS,
    GAIN_DRIFT,
    INTERMITTENT,
    LOCKED,
    LOSS_OF_EFFECTIVENESS,
    STUCK,
)
from deltaftc.sim.fault_kinds import FAULT_TYPES as FAULT_TYPES  # (the engines import it from here)

Window = tuple[float, float]


@jitable
def profile(t: float, onset: float, nu: float) -> float:
    """beta(t - T_f) of eq 29 (corrected sign); nu = inf gives a step."""
    if t < onset:
        return 0.0
    if math.isinf(nu):
        return 1.0
    return 1.0 - math.exp(-nu * (t - onset))


def intermittent_windows(seed: int, start: float, stop: float, mean_on: float, mean_off: float) -> tuple[Window, ...]:
    """On windows [s, e) of a seeded on/off pattern from `start` to `stop` (s): on first, each on
    and off duration drawn exponentially with means mean_on and mean_off (s)."""
    rng = np.random.default_rng(seed)
    out, s = [], start
    while s < stop:
        e = min(s + float(rng.exponential(mean_on)), stop)
        if e > s:
            out.append((s, e))
        s = e + float(rng.exponential(mean_off))
    return tuple(out)


@dataclass(frozen=True)
class ActuatorFault:
    """One actuator fault (types and equations: the module docstring).

    `channel` is 1-based; expressions cover all three channels.  The fault is active on
    [onset, onset + duration), or on `windows` when given (intermittent faults).
    """

    type: str
    onset: float
    nu: float = math.inf
    channel: int = 0
    value: float = 0.0
    exprs: tuple[Fn, Fn, Fn] | None = None
    texts: tuple[str, ...] = ()
    label: str = ""
    duration: float = math.inf
    windows: tuple[Window, ...] = ()

    @property
    def active_windows(self) -> tuple[Window, ...]:
        """The windows [start, end) (s) on which the fault acts."""
        return self.windows or ((self.onset, self.onset + self.duration),)

    def channels(self) -> list[int]:
        """1-based channels this fault can affect."""
        if self.type == "expression":
            return [i + 1 for i, s in enumerate(self.texts) if s.strip() not in ("", "0", "0.0")]
        return [self.channel]

    def delta(self, t: float, env: dict[str, float], tau: np.ndarray) -> np.ndarray:
        """delta_tau (N) of this fault alone at time t; `env` holds t, q1..q3, qd1..qd3 (tau1..tau3 from tau)."""
        values = [float(env.get(v, 0.0)) for v in VARIABLES[:7]] + np.asarray(tau, float).tolist()
        values += [float(env.get(v, 0.0)) for v in VARIABLES[10:]]
        return FaultSet((self,)).forces(t, values)[0]


@dataclass(frozen=True)
class Disturbance:
    """External disturbance d(q, qd, t) on the sliders (eq 49), always on."""

    exprs: tuple[Fn, Fn, Fn] | None = None
    texts: tuple[str, ...] = ()


class FaultTable(NamedTuple):
    """A `FaultSet` as `fault_forces` reads it (tuples in the Python engine, arrays in the compiled one)."""

    kind: Any  # per fault window: its fault kind's code (`FAULT_KINDS`, e.g. `BIAS`)
    onset: Any  # s, the window's start
    nu: Any  # 1/s
    channel: Any  # 0-based
    value: Any
    start: Any  # per expression (three per window, then three for the disturbance): first instruction
    end: Any  # ... and one past its last
    ops: Any  # the programs' instructions, concatenated
    args: Any
    consts: Any
    disturbance: bool  # whether the disturbance is on
    stop: Any  # s, per window: its end (inf for a permanent fault)
    mask: Any  # per window, three entries: 1 on the channels the fault acts on (ground truth)
    model_terms: bool  # whether an expression reads J, M or G (computed only then)


@dataclass(frozen=True)
class FaultSet:
    actuator: tuple[ActuatorFault, ...] = ()
    disturbance: Disturbance = field(default_factory=Disturbance)

    @property
    def onset(self) -> float | None:
        """Earliest fault onset (s), or None for a fault-free scenario."""
        return min((f.onset for f in self.actuator), default=None)

    def faulty_channels(self) -> list[int]:
        return sorted({c for f in self.actuator for c in f.channels()})

    def locked(self) -> list[ActuatorFault]:
        """The slider locks among the faults."""
        return [f for f in self.actuator if f.type == "locked"]

    @cached_property
    def table(self) -> FaultTable:
        """The fault set compiled for `fault_forces` (ConfigError for an expression that does not compile)."""
        ops: list[int] = []
        args: list[int] = []
        consts: list[float] = []
        start: list[int] = []
        end: list[int] = []
        names: set[str] = set()

        def add(texts: tuple[str, ...]) -> None:
            for text in (*texts, "0", "0", "0")[:3]:
                p = compile_expr(text)
                start.append(len(ops))
                ops.extend(p.ops)
                args.extend(a + len(consts) if op == 0 else a for op, a in zip(p.ops, p.args, strict=True))
                consts.extend(p.consts)
                end.append(len(ops))
                names.update(VARIABLES[a] for op, a in zip(p.ops, p.args, strict=True) if op == 1)

        rows = [(f, w) for f in self.actuator for w in f.active_windows]
        for f, _ in rows:
            add(f.texts if f.type == "expression" else ())
        dist = self.disturbance.exprs is not None
        if dist:
            add(self.disturbance.texts)
        mask = [float(c in f.channels()) for f, _ in rows for c in (1, 2, 3)]
        return FaultTable(
            kind=tuple(FAULT_KINDS[f.type].code for f, _ in rows),
            onset=tuple(float(w[0]) for _, w in rows),
            nu=tuple(float(f.nu) for f, _ in rows),
            channel=tuple(max(f.channel - 1, 0) for f, _ in rows),
            value=tuple(float(f.value) for f, _ in rows),
            start=tuple(start),
            end=tuple(end),
            ops=tuple(ops),
            args=tuple(args),
            consts=tuple(consts),
            disturbance=dist,
            stop=tuple(float(w[1]) for _, w in rows),
            mask=tuple(mask),
            model_terms=bool(names & set(MODEL_VARIABLES)),
        )

    def forces(self, t: float, env: list[float]) -> tuple[np.ndarray, np.ndarray]:
        """(delta_tau, d) at time t for the variable values env (expr.VARIABLES order)."""
        ft = self.table
        env = (list(env) + [0.0] * len(VARIABLES))[: len(VARIABLES)]
        delta, dist, active = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        fault_forces(t, env, env[7:10], ft, [0.0] * (len(ft.ops) + 1), [0.0, 0.0, 0.0], delta, dist, active)
        return np.array(delta), np.array(dist)

    def nonfinite_source(self, t: float, env: Any) -> str:
        """Which expression gave a non-finite force at time t for the variable values env (both
        engines' `fault_env` values of that period): "actuator fault 'label' channel i: expr = value"
        or "disturbance channel i: expr = value"; the first one found, in declaration order."""
        ft = self.table
        env = [float(x) for x in env]
        stack = [0.0] * (len(ft.ops) + 1)
        rows = [(f, w) for f in self.actuator for w in f.active_windows]
        for j, (f, w) in enumerate(rows):
            if f.type != "expression" or not (w[0] <= t < w[1]):
                continue
            for i in range(3):
                v = eval_program(ft.ops, ft.args, ft.consts, ft.start[3 * j + i], ft.end[3 * j + i], env, stack)
                if not math.isfinite(v):
                    name = f"'{f.label}' " if f.label else ""
                    return f"actuator fault {name}channel {i + 1}: {f.texts[i]} = {v}"
        if ft.disturbance:
            m = 3 * len(rows)
            for i in range(3):
                v = eval_program(ft.ops, ft.args, ft.consts, ft.start[m + i], ft.end[m + i], env, stack)
                if not math.isfinite(v):
                    return f"disturbance channel {i + 1}: {self.disturbance.texts[i]} = {v}"
        return "a fault or disturbance force"

    def evaluate(self, t: float, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(delta_tau, d): the actuator-fault force and the disturbance force, both in N (platform
        position and model terms read as 0: the engines fill them with `fault_env`)."""
        return self.forces(t, [t, *np.asarray(q, float).tolist(), *np.asarray(qd, float).tolist(),
                               *np.asarray(tau, float).tolist()])  # fmt: skip

    def active(self, t: np.ndarray) -> np.ndarray:
        """(len(t), 3) ground truth: 1 where some fault acts on the channel at t, else 0."""
        out = np.zeros((len(t), 3))
        for f in self.actuator:
            on = np.zeros(len(t), bool)
            for s, e in f.active_windows:
                on |= (t >= s) & (t < e)
            for c in f.channels():
                out[on, c - 1] = 1.0
        return out


def fault_arrays(ft: FaultTable) -> FaultTable:
    """The fault table as the compiled engine reads it: numpy arrays, int64 for the kinds, channels
    and programs, float64 for the times, rates, values, constants and masks, bools for the flags."""
    i, f = np.int64, np.float64
    return FaultTable(
        kind=np.array(ft.kind, i),
        onset=np.array(ft.onset, f),
        nu=np.array(ft.nu, f),
        channel=np.array(ft.channel, i),
        value=np.array(ft.value, f),
        start=np.array(ft.start, i),
        end=np.array(ft.end, i),
        ops=np.array(ft.ops, i),
        args=np.array(ft.args, i),
        consts=np.array(ft.consts, f),
        disturbance=bool(ft.disturbance),
        stop=np.array(ft.stop, f),
        mask=np.array(ft.mask, f),
        model_terms=bool(ft.model_terms),
    )


@jitable
def fault_env(env, t, q, qd, tau, p, ft, model) -> None:
    """Fill the expression variables env (expr.VARIABLES order) from the true state: time, slider
    positions and velocities, saturated command, platform position p and, only when an expression
    reads them (ft.model_terms), J, M and G of the analytical model (constants `model`) at q."""
    env[0] = t
    for i in range(3):
        env[1 + i], env[4 + i], env[7 + i], env[10 + i] = q[i], qd[i], tau[i], p[i]
    if ft.model_terms:
        _code, flat = terms_core(model, q[0], q[1], q[2])
        J, M, G = flat[2], flat[3], flat[5]
        for i in range(9):
            env[13 + i] = J[i]
            env[22 + i] = M[i]
        for i in range(3):
            env[31 + i] = G[i]


@jitable
def fault_forces(t, env, tau, ft, stack, o, delta, dist, active):
    """delta_tau (actuator faults), d (disturbance) and the per-channel ground truth (1 where a fault
    window is open) at time t, written into delta, dist and active, for the fault table ft, the
    variable values env (expr.VARIABLES order) and the saturated command tau; stack and o are
    scratch (len(ft.ops) + 1 and 3 entries)."""
    for i in range(3):
        delta[i] = 0.0
        dist[i] = 0.0
        active[i] = 0.0
    for j in range(len(ft.kind)):
        if t >= ft.stop[j]:
            continue
        b = profile(t, ft.onset[j], ft.nu[j])
        if t >= ft.onset[j]:
            for i in range(3):
                if ft.mask[3 * j + i] > 0.0:
                    active[i] = 1.0
        if b == 0.0:
            continue
        kind, c = ft.kind[j], ft.channel[j]
        o[0] = o[1] = o[2] = 0.0
        if kind == EXPRESSION:
            for i in range(3):
                o[i] = eval_program(ft.ops, ft.args, ft.consts, ft.start[3 * j + i], ft.end[3 * j + i], env, stack)
        elif kind == BIAS or kind == INTERMITTENT:
            o[c] = ft.value[j]
        elif kind == LOSS_OF_EFFECTIVENESS:
            o[c] = -ft.value[j] * tau[c]
        elif kind == STUCK:
            o[c] = ft.value[j] - tau[c]
        elif kind == GAIN_DRIFT:
            o[c] = -min(ft.value[j] * (t - ft.onset[j]), 1.0) * tau[c]
        elif kind == DROPOUT:
            o[c] = -tau[c]
        # LOCKED: no force here; the plant's lock holds the slider (`lock_targets`)
        for i in range(3):
            delta[i] += b * o[i]
    if ft.disturbance:
        m = 3 * len(ft.kind)
        for i in range(3):
            dist[i] = eval_program(ft.ops, ft.args, ft.consts, ft.start[m + i], ft.end[m + i], env, stack)


@jitable
def lock_targets(t, ft, q, held) -> None:
    """The slider positions the locks hold at time t, written into held (NaN: the slider is free):
    a lock holds the position the slider had at the first period of its window."""
    for i in range(3):
        on = False
        for j in range(len(ft.kind)):
            if ft.kind[j] == LOCKED and ft.channel[j] == i and ft.onset[j] <= t < ft.stop[j]:
                on = True
        if not on:
            held[i] = math.nan
        elif math.isnan(held[i]):
            held[i] = q[i]
