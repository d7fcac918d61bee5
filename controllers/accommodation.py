"""Accommodation: the fault compensation any controller can wear (ftc_hinf, ftc_smc, ftc_fl).

From the diagnosis' detection at t_d on (`deltaftc.fdi.actuator`), the observer's lumped estimate
(eq 58; in acceleration units, the M^-1 delta_tau of eq 31) is compensated in force units (signs per
eq 31: the plant sees tau + delta_tau, so subtract the estimate):

    tau = tau_base - s(t) LPF(M(q) z_hat),   s(t) = (1 - cos(pi min(1, (t - t_d)/T_r)))/2

The smooth ramp s over T_r (`ramp_time`, default 20 ms) switches the compensation in without a
force step; when the diagnosis releases the accommodation at t_r (every isolated fault cleared) it
ramps out the same way, s(t) = 1 - ramp(t - t_r), and the controller is its base again.  LPF is the
detector's estimate filter (5 ms): in discrete time z_hat moves by +-gamma0*dt every period under
encoder noise, and feeding that ripple straight into the motors multiplied the control total
variation by ~3 (ftc_hinf, f+ = 200: 5060 N vs 1531 N for hinf) without improving tracking.  Set
`filtered = false` to compensate the raw M z_hat.

**An unrecoverable fault** (the diagnosis declares it beyond the actuator's authority at t_u,
`deltaftc.fdi.actuator.check_authority`: a locked or stuck slider, a loss of effectiveness the
remaining gain cannot make up): the scheme stops safely instead of pushing on.  From t_u the
compensation ramps out as on a release, and the base law runs on a reference at rest where the
robot is, q_d = q (the reading), qd_d = qdd_d = 0: it brakes to rest with its model's gravity
compensation, and its error integral (hinf) no longer grows.  No scheme can track a 3-D path on two
actuators of a 3-DoF robot; holding still with nothing wound up is what is left.

`accommodated(Base, name)` makes the accommodated controller of a registered one: its parameters
are the base's plus `ramp_time` and `filtered`, its compiled law the base's law followed by
`compensate` (one jitable closure, so both engines run it and the compiled engine compiles it).
"""

from __future__ import annotations

import dataclasses
import math
import types
from typing import Any, NamedTuple

import numpy as np

from deltaftc._jit import jitable
from deltaftc.interface import Controller, Estimate, RefSample
from deltaftc.model.robot import ModelTerms

RAMP_TIME = 0.02  # s, default switch-in / switch-out ramp


class AccommodatedLaw(NamedTuple):
    """Parameter record of an accommodated law: the base law's record and the compensation's."""

    base: Any  # the base controller's `law_params()`
    ramp_time: float  # s
    filtered: bool  # compensate the detector's filtered estimate (else the raw M z_hat)


@jitable
def switch_in_at(t: float, t_detect: float, ramp: float) -> float:
    """Smooth 0 -> 1 cosine ramp over `ramp` seconds from t_detect."""
    if t < t_detect:
        return 0.0
    if ramp <= 0:
        return 1.0
    x = min(1.0, (t - t_detect) / ramp)
    return 0.5 * (1.0 - math.cos(math.pi * x))


@jitable
def weight(t, detected, t_on, t_off, ramp) -> float:
    """s(t): the compensation's weight (ramped in from t_on while detected, out from t_off once released)."""
    if detected:
        return switch_in_at(t, t_on, ramp)
    if t_off == t_off:  # released: ramp out
        return 1.0 - switch_in_at(t, t_off, ramp)
    return 0.0


@jitable
def minus_estimate(tau, x, sw, filtered):
    """tau minus sw times the fault estimate (x a `LawInput`; filtered: the detector's, else M z_hat)."""
    if sw > 0.0:
        f = x.f_hat if filtered else x.f_raw
        tau = (tau[0] - sw * f[0], tau[1] - sw * f[1], tau[2] - sw * f[2])
    return tau


@jitable
def compensate(tau, t, x, ramp, filtered):
    """tau minus the switched-in fault estimate (x a `LawInput`)."""
    return minus_estimate(tau, x, weight(t, x.detected, x.t_detect, x.t_release, ramp), filtered)


@jitable
def stopped(tau, t, x, ramp, filtered):
    """tau minus the compensation ramping out from the beyond-authority declaration x.t_unrecoverable."""
    sw = weight(t, x.detected, x.t_detect, x.t_release, ramp) * (1.0 - switch_in_at(t, x.t_unrecoverable, ramp))
    return minus_estimate(tau, x, sw, filtered)


# The accommodated laws, one per base law, reachable by name from this module: the compiled engine's
# disk cache keys a kernel by the pickled functions it closes over, and a function reachable by
# module and name pickles by reference -- the same key in every copy of the sources (a closure
# pickles by value, with its file's path, and would miss the cache in every other clone).
LAWS = types.SimpleNamespace()


def accommodated_law(base_law: Any) -> Any:
    """The law of the accommodated controller: base_law, then `compensate` (a jitable closure); once
    the fault is declared beyond authority, base_law at rest where the robot is, then `stopped`.
    One law per base law (`LAWS`): `ftc_hinf` and `ftc_hinf_table1` share theirs."""
    key = f"{base_law.__module__}.{base_law.__qualname__}".replace(".", "_")
    known = getattr(LAWS, key, None)
    if known is not None:
        return known

    def law(p, s, t, x, ref, m):
        tu = x.t_unrecoverable
        if tu == tu and t >= tu:
            rest = RefSample((x.q[0], x.q[1], x.q[2]), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
            return stopped(base_law(p.base, s, t, x, rest, m), t, x, p.ramp_time, p.filtered)
        return compensate(base_law(p.base, s, t, x, ref, m), t, x, p.ramp_time, p.filtered)

    law.__name__, law.__qualname__, law.__module__ = key, f"LAWS.{key}", __name__
    setattr(LAWS, key, law)
    return jitable(law)


def accommodated(base: type[Controller], name: str, module: str, doc: str = "") -> type[Controller]:
    """The accommodated form of the controller class `base`, registered as `name`, defined in the
    module `module` (module docstring)."""

    def post_init(self: Any) -> None:
        base_post = getattr(base.Params, "__post_init__", None)
        if base_post is not None:
            base_post(self)
        if not (self.ramp_time >= 0 and math.isfinite(self.ramp_time)):
            raise ValueError(f"ramp_time must be a finite number >= 0, got {self.ramp_time}")

    params = dataclasses.make_dataclass(  # the base's fields, then ramp_time and filtered
        f"FTC{base.__name__}Params",
        [
            ("ramp_time", float, dataclasses.field(default=RAMP_TIME)),
            ("filtered", bool, dataclasses.field(default=True)),
        ],
        bases=(base.Params,),
        frozen=True,
        namespace={"__post_init__": post_init, "__doc__": f"{base.Params.__name__} plus the accommodation's."},
    )
    params.__module__ = module

    def law_params(self: Any) -> AccommodatedLaw:
        return AccommodatedLaw(base.law_params(self), float(self.params.ramp_time), bool(self.params.filtered))

    def control(self: Any, t: float, est: Estimate, ref: RefSample, terms: ModelTerms) -> np.ndarray:
        tau = base.control(self, t, est, ref, terms)
        if isinstance(terms, ModelTerms):  # the compiled law ran: it compensated already
            return tau
        # a stand-in model (tests): the base's own arithmetic, then the same compensation
        t_off = math.nan if est.t_release is None else est.t_release
        t_on = math.nan if est.t_detect is None else est.t_detect
        s = weight(t, bool(est.detected), t_on, t_off, self.params.ramp_time)
        if s > 0.0:
            f = est.f_hat if self.params.filtered and est.f_hat is not None else terms.M @ est.z
            tau = tau - s * f
        return tau

    namespace = {
        "name": name,
        "Params": params,
        "law": staticmethod(accommodated_law(base.law)),
        "law_params": law_params,
        "control": control,
        "__doc__": doc or f"{base.name} with the accommodation of controllers/accommodation.py.",
        "__module__": module,
    }
    return type(f"FTC{base.__name__}", (base,), namespace)
