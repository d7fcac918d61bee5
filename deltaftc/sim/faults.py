"""Actuator faults and disturbances (paper eqs 28-30, 48, 49).

Faults act on the actuator channel after saturation (eq 30: tau = tau_nominal + delta_tau);
each has a time profile beta(t - T_f) = 1 - exp(-nu (t - T_f)) for t >= T_f (eq 29, with
the minus sign the paper drops; nu -> inf is an abrupt fault, small nu an incipient one).
All applied-force terms are evaluated on the *true* plant state: they are physics.

A `FaultSet` compiles into a `FaultTable` (one row per actuator fault, the expression programs
concatenated); `fault_forces` (jitable) evaluates it, in both engines.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np

from deltaftc._jit import jitable
from deltaftc.sim.expr import VARIABLES, Fn, compile_expr, eval_program

FAULT_TYPES = ("expression", "bias", "loss_of_effectiveness", "stuck")


@jitable
def profile(t: float, onset: float, nu: float) -> float:
    """beta(t - T_f) of eq 29 (corrected sign); nu = inf gives a step."""
    if t < onset:
        return 0.0
    if math.isinf(nu):
        return 1.0
    return 1.0 - math.exp(-nu * (t - onset))


@dataclass(frozen=True)
class ActuatorFault:
    """One actuator fault.

    type: ``expression`` (delta_tau given per channel by expressions in q, qd, tau, t),
    ``bias`` (delta_tau = value on `channel`), ``loss_of_effectiveness`` (applied = (1-k) tau),
    ``stuck`` (applied = value).  `channel` is 1-based; expressions cover all three channels.
    """

    type: str
    onset: float
    nu: float = math.inf
    channel: int = 0
    value: float = 0.0
    exprs: tuple[Fn, Fn, Fn] | None = None
    texts: tuple[str, ...] = ()
    label: str = ""

    def channels(self) -> list[int]:
        """1-based channels this fault can affect."""
        if self.type == "expression":
            return [i + 1 for i, s in enumerate(self.texts) if s.strip() not in ("", "0", "0.0")]
        return [self.channel]

    def delta(self, t: float, env: dict[str, float], tau: np.ndarray) -> np.ndarray:
        """delta_tau (N) of this fault alone at time t; `env` holds t, q1..q3, qd1..qd3 (tau1..tau3 from tau)."""
        values = [float(env.get(v, 0.0)) for v in VARIABLES[:7]] + np.asarray(tau, float).tolist()
        return FaultSet((self,)).forces(t, values)[0]


@dataclass(frozen=True)
class Disturbance:
    """External disturbance d(q, qd, t) on the sliders (eq 49), always on."""

    exprs: tuple[Fn, Fn, Fn] | None = None
    texts: tuple[str, ...] = ()


class FaultTable(NamedTuple):
    """A `FaultSet` as `fault_forces` reads it (tuples in the Python engine, arrays in the compiled one)."""

    kind: Any  # per actuator fault: its index in FAULT_TYPES
    onset: Any  # s
    nu: Any  # 1/s
    channel: Any  # 0-based
    value: Any
    start: Any  # per expression (three per fault, then three for the disturbance): first instruction
    end: Any  # ... and one past its last
    ops: Any  # the programs' instructions, concatenated
    args: Any
    consts: Any
    disturbance: bool  # whether the disturbance is on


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

    @cached_property
    def table(self) -> FaultTable:
        """The fault set compiled for `fault_forces` (ConfigError for an expression that does not compile)."""
        ops: list[int] = []
        args: list[int] = []
        consts: list[float] = []
        start: list[int] = []
        end: list[int] = []

        def add(texts: tuple[str, ...]) -> None:
            for text in (*texts, "0", "0", "0")[:3]:
                p = compile_expr(text)
                start.append(len(ops))
                ops.extend(p.ops)
                args.extend(a + len(consts) if op == 0 else a for op, a in zip(p.ops, p.args, strict=True))
                consts.extend(p.consts)
                end.append(len(ops))

        for f in self.actuator:
            add(f.texts if f.type == "expression" else ())
        dist = self.disturbance.exprs is not None
        if dist:
            add(self.disturbance.texts)
        a = self.actuator
        return FaultTable(
            tuple(FAULT_TYPES.index(f.type) for f in a),
            tuple(float(f.onset) for f in a),
            tuple(float(f.nu) for f in a),
            tuple(max(f.channel - 1, 0) for f in a),
            tuple(float(f.value) for f in a),
            tuple(start),
            tuple(end),
            tuple(ops),
            tuple(args),
            tuple(consts),
            dist,
        )

    def forces(self, t: float, env: list[float]) -> tuple[np.ndarray, np.ndarray]:
        """(delta_tau, d) at time t for the variable values env (expr.VARIABLES order)."""
        ft = self.table
        delta, dist = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        fault_forces(t, env, env[7:10], ft, [0.0] * (len(ft.ops) + 1), [0.0, 0.0, 0.0], delta, dist)
        return np.array(delta), np.array(dist)

    def evaluate(self, t: float, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(delta_tau, d): the actuator-fault force and the disturbance force, both in N."""
        return self.forces(t, [t, *np.asarray(q, float).tolist(), *np.asarray(qd, float).tolist(),
                               *np.asarray(tau, float).tolist()])  # fmt: skip


@jitable
def fault_forces(t, env, tau, ft, stack, o, delta, dist):
    """delta_tau (actuator faults) and d (disturbance) at time t, written into delta and dist, for
    the fault table ft, the variable values env (expr.VARIABLES order) and the saturated command
    tau; stack and o are scratch (len(ft.ops) + 1 and 3 entries)."""
    for i in range(3):
        delta[i] = 0.0
        dist[i] = 0.0
    for j in range(len(ft.kind)):
        b = profile(t, ft.onset[j], ft.nu[j])
        if b == 0.0:
            continue
        kind, c = ft.kind[j], ft.channel[j]
        o[0] = o[1] = o[2] = 0.0
        if kind == 0:  # expression
            for i in range(3):
                o[i] = eval_program(ft.ops, ft.args, ft.consts, ft.start[3 * j + i], ft.end[3 * j + i], env, stack)
        elif kind == 1:  # bias
            o[c] = ft.value[j]
        elif kind == 2:  # loss_of_effectiveness
            o[c] = -ft.value[j] * tau[c]
        else:  # stuck
            o[c] = ft.value[j] - tau[c]
        for i in range(3):
            delta[i] += b * o[i]
    if ft.disturbance:
        m = 3 * len(ft.kind)
        for i in range(3):
            dist[i] = eval_program(ft.ops, ft.args, ft.consts, ft.start[m + i], ft.end[m + i], env, stack)
