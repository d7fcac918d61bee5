"""The one small interface that controllers and observers share, in both engines.

Per control period the episode loop does (paper §5-6):

    y = encoders + noise                      (what a real controller reads)
    terms = robot.model_terms(y)              (the controller's own analytical model)
    observer.update(y, tau_prev, terms, dt)   -> q_hat, qd_hat, z_hat (eq 51)
    detector.update(...)                      -> alarm, isolated channels
    tau = controller.control(t, est, ref, terms)
    tau_sat = clip(tau, +-100 N)              -> actuator fault -> disturbance -> MuJoCo

A new controller or observer is one new file implementing one of the ABCs below and a line in its
package's registry.  It runs in both engines (`deltaftc.engine`) when it also declares its law as a
*jitable* function (`deltaftc._jit.jitable`) with the fixed signature below; the compiled engine
then compiles that same function into its loop (see controllers/README.md):

    Controller.law(p, s, t, x, ref, m) -> tau            (a 3-tuple, N)
        p   the controller's parameter record (`Controller.law_params()`, a NamedTuple)
        s   its state (`Controller.state_size` floats, updated in place: an array in the compiled
            engine, a list in the Python engine -- the same arithmetic, without numpy scalars)
        t   time (s);  x  `LawInput`;  ref  `RefSample`;  m  `LawTerms`
    Observer.start(p, x, y)                              (initialise from the first reading)
    Observer.step(p, x, y, tau, m, dt)                   (advance one control period)
        p   the observer's parameter record (`Observer.step_params()`)
        x   `ObserverState` (arrays or lists, as s above, updated in place);  y  reading;
            tau  previous command;  m  `LawTerms`;  dt  control period (s)
"""

from __future__ import annotations

import math
from abc import ABC
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from deltaftc.model.robot import DeltaRobot, ModelTerms, mv


@dataclass
class Estimate:
    """What the observer and the detector know at time t."""

    q: np.ndarray  # position used for control (the encoder reading, or its reconstruction)
    qd: np.ndarray  # observer velocity estimate x_hat_2
    z: np.ndarray  # lumped fault + uncertainty estimate z_hat_eq (m/s^2, eq 58)
    f_hat: np.ndarray | None = None  # detector's filtered force-domain estimate LPF(M z_hat) (N)
    detected: bool = False  # an actuator fault is diagnosed (and accommodated) now
    t_detect: float | None = None  # the accommodation's latest switch-on
    qd_true: np.ndarray | None = None  # only for oracle reference controllers (never the default)
    t_release: float | None = None  # the accommodation's latest release (None: never)
    t_unrecoverable: float | None = None  # the fault declared beyond the actuator's authority (None: not)


class RefSample(NamedTuple):
    """Desired joint motion at one instant (arrays, or 3-tuples of floats)."""

    q: Any
    qd: Any
    qdd: Any


class LawTerms(NamedTuple):
    """The analytical model at the reading, flat: 3x3 matrices as row-major 9-tuples (see `ModelTerms`).

    C(q, qd) = L X(qd) and M^-1 C(q, qd) = K X(qd), X(qd) from J and n (`deltaftc.model.robot.xmat`).
    """

    J: Any
    n: Any
    L: Any
    K: Any
    M: Any
    Minv: Any
    G: Any

    @classmethod
    def of(cls, terms: ModelTerms) -> LawTerms:
        """The flat terms of a `ModelTerms`."""
        return cls(terms.f_J, terms.f_n, terms.f_L, terms.f_K, terms.f_M, terms.f_Minv, terms.f_G)


class LawInput(NamedTuple):
    """What a control law knows at time t besides the reference and the model (3-tuples of floats)."""

    q: Any  # the reading used for control
    qd: Any  # observer velocity estimate
    z: Any  # observer lumped estimate (m/s^2)
    f_hat: Any  # detector's filtered force-domain estimate LPF(M z) (N)
    f_raw: Any  # M z (N)
    detected: bool  # an actuator fault is diagnosed (and accommodated) now
    t_detect: float  # the accommodation's latest switch-on (NaN: never)
    t_release: float  # its latest release (NaN: never)
    qd_true: Any  # MuJoCo's true velocity (oracle reference controllers only)
    t_unrecoverable: float  # the fault declared beyond the actuator's authority (NaN: not)

    @classmethod
    def of(cls, est: Estimate, terms: ModelTerms) -> LawInput:
        """The law input of an `Estimate` (f_raw = M z from the model terms)."""
        z = est.z.tolist()
        f_raw = mv(terms.f_M, z[0], z[1], z[2])
        qd = est.qd.tolist()
        return cls(
            est.q.tolist(),
            qd,
            z,
            f_raw if est.f_hat is None else est.f_hat.tolist(),
            f_raw,
            bool(est.detected),
            float("nan") if est.t_detect is None else float(est.t_detect),
            float("nan") if est.t_release is None else float(est.t_release),
            qd if est.qd_true is None else est.qd_true.tolist(),
            float("nan") if est.t_unrecoverable is None else float(est.t_unrecoverable),
        )


class ObserverState(NamedTuple):
    """An observer's estimate (3-arrays q, qd, z) and any further state of its own (`extra`)."""

    q: np.ndarray
    qd: np.ndarray
    z: np.ndarray
    extra: np.ndarray


class Observer(ABC):
    """State and unknown-input observer fed by position readings only.

    A compiled observer sets `start` and `step` (jitable functions, signatures in the module
    docstring) and `step_params`; `reset` and `update` then run them.  Others override both.
    """

    name: ClassVar[str]
    Params: ClassVar[type]
    start: ClassVar[Callable[..., None] | None] = None
    step: ClassVar[Callable[..., None] | None] = None
    extra_size: ClassVar[int] = 0  # length of ObserverState.extra

    def __init__(self, robot: DeltaRobot, params: Any):
        self.robot, self.params = robot, params
        self.q_hat = np.zeros(3)
        self.qd_hat = np.zeros(3)
        self.z_hat = np.zeros(3)
        self.extra = np.zeros(self.extra_size)

    def step_params(self) -> tuple:
        """The parameter record the jitable `start` / `step` read."""
        raise NotImplementedError(f"observer {self.name!r} declares no compiled step")

    def state(self) -> ObserverState:
        """A copy of the observer's state as arrays, as the compiled engine passes it to `start` / `step`."""
        return ObserverState(self.q_hat.copy(), self.qd_hat.copy(), self.z_hat.copy(), self.extra.copy())

    def _lists(self) -> ObserverState:
        """A copy of the state as lists of Python floats (how the Python engine runs `start` / `step`:
        the same arithmetic as on arrays, bit for bit, without numpy scalars)."""
        return ObserverState(self.q_hat.tolist(), self.qd_hat.tolist(), self.z_hat.tolist(), self.extra.tolist())

    def _take(self, x: ObserverState) -> None:
        self.q_hat, self.qd_hat, self.z_hat = np.array(x.q), np.array(x.qd), np.array(x.z)
        if self.extra_size:
            self.extra = np.array(x.extra)

    def reset(self, y0: np.ndarray) -> None:
        """Initialise from the first reading (robot assumed at rest)."""
        start = type(self).start
        if start is None:
            raise NotImplementedError(f"observer {self.name!r} declares neither start nor reset()")
        x = self._lists()
        start(self._step_record(), x, np.asarray(y0, float).tolist())
        self._take(x)

    def update(self, y: np.ndarray, tau: np.ndarray, terms: ModelTerms, dt: float) -> None:
        """Advance over one control period in which `tau` was commanded; `y` is the new reading."""
        step = type(self).step
        if step is None:
            raise NotImplementedError(f"observer {self.name!r} declares neither step nor update()")
        x = self._lists()
        y3, tau3 = np.asarray(y, float).tolist(), np.asarray(tau, float).tolist()
        step(self._step_record(), x, y3, tau3, LawTerms.of(terms), dt)
        self._take(x)

    def _step_record(self) -> tuple:
        """`step_params()` of the current parameters (made once per parameter object)."""
        if self.__dict__.get("_record_of") is not self.params:
            self._record, self._record_of = self.step_params(), self.params
        return self._record

    def reset_channel(self, i: int, q: float, qd: float) -> None:
        """Re-initialise channel i at a change of measurement source (bumpless switch)."""
        self.q_hat = self.q_hat.copy()
        self.qd_hat = self.qd_hat.copy()
        self.q_hat[i], self.qd_hat[i] = q, qd


class Controller(ABC):
    """Tracking controller: returns the (unsaturated) actuator force command in N.

    A compiled controller sets `law` (a jitable function, signature in the module docstring),
    `state_size` and `law_params`; `control` then runs the law.  Others override `control`.
    """

    name: ClassVar[str]
    Params: ClassVar[type]
    law: ClassVar[Callable[..., tuple[float, float, float]] | None] = None
    state_size: ClassVar[int] = 0  # length of the law's state array
    # N, the actuator limit the loop saturates the command at; the episode sets it before running, and
    # a law with integral action holds its integral there (anti-windup)
    saturation: float = math.inf

    def __init__(self, robot: DeltaRobot, params: Any, dt: float):
        self.robot, self.params, self.dt = robot, params, dt
        self.state = np.zeros(self.state_size)

    def reset(self) -> None:
        """Clear internal state (integrators) before an episode."""
        self.state = np.zeros(self.state_size)

    def law_params(self) -> tuple:
        """The parameter record the jitable `law` reads."""
        raise NotImplementedError(f"controller {self.name!r} declares no compiled law")

    def control(self, t: float, est: Estimate, ref: RefSample, terms: ModelTerms) -> np.ndarray:
        """Force command tau (N) from the estimate, the reference and the model terms at est.q."""
        law = type(self).law
        if law is None:
            raise NotImplementedError(f"controller {self.name!r} declares neither a law nor control()")
        if self.__dict__.get("_record_of") is not self.params:  # the record of the current parameters
            self._record, self._record_of = self.law_params(), self.params
        r = RefSample(_floats(ref.q), _floats(ref.qd), _floats(ref.qdd))
        state = self.state.tolist()  # Python floats: the arithmetic of the arrays, without numpy scalars
        tau = law(self._record, state, t, LawInput.of(est, terms), r, LawTerms.of(terms))
        if state:
            self.state = np.array(state)
        return np.array(tau)


def _floats(v: Any) -> list[float]:
    """A 3-vector as a list of Python floats."""
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]
