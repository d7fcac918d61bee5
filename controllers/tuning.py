"""One tuning protocol for every controller: the same fault-free loop bandwidth, critically damped.

Each controller's error dynamics, linearised at the home pose at rest with a perfect model, is a
linear loop per modal direction of M^-1.  Its closed-loop bandwidth is the -3 dB frequency of the
complementary sensitivity T(jw) (reference -> position, without the feedforward).  The protocol:

1. **One target bandwidth** for all: that of the paper's own design, `hinf` with Table 1's weights
   (`TABLE1`), geometric mean over the three modal directions: B = 53.3 rad/s.  It is taken from
   the paper, not from any run, so no controller is tuned against the plant or a criterion.
2. **The same damping**: every loop critically damped.  `fl` and `smc`'s linear part are PD loops
   (s + w)^2 (K_p = w^2, K_d = 2w; lambda = k = w); `hinf` with the weights of eq 46 is, along a
   modal direction lambda_i of M^-1, exactly (s + lambda_i/wu^2)(s^2 + c s + a) with
   a = w3/w1, c = sqrt(w2^2 + 2 w1 w3)/w1 (eq 47 factorises).  The protocol sets its PD factor to
   (s + w)^2 (a = w^2, c = 2w) and its integral pole to w in the geometric-mean direction
   (wu^2 = lambda_gm / w): a triple pole -- the integral as fast as the loop, no slower, no faster.
3. **Each controller's w gives the target bandwidth B**: w = B / 2.48 = 21.5 rad/s for a PD loop,
   w = 13.4 rad/s for `hinf` (its integral zero widens the band).  w1 = 0.5 stays Table 1's: the
   gains depend only on a and c, so w1 is a scale.

Everything else is shared: the observer velocity, the analytical model, the saturation and the
accommodation (`accommodation.py`).  Table 1's gains stay available as `hinf_table1` /
`ftc_hinf_table1` (their PD factor has poles at 0.6 and 16 rad/s, the slow one rejecting friction
slowly).

Measured, not assumed
---------------------
The steps above match the *linearised* loops.  On the plant the match does not hold: `smc`'s
switching term adds a further linear gain eta / phi inside its boundary layer, friction and
saturation act on every loop, so the bandwidths measured by sine sweeps differ by up to 2x.  The
defaults are therefore the result of a measurement: `deltaftc tune` (`deltaftc.compare.tune`)
sweeps each controller on the MuJoCo plant and solves its **gain scale** for the measured
bandwidth B (the geometric mean of the -3 dB frequencies at the stated amplitudes), and writes
the knobs into ``tuned.toml`` beside this file, with the bandwidths it measured.  One scalar
scale s per family (`scaled_params`): `hinf` w -> s w (its triple pole); `fl` omega -> s omega;
`smc` omega -> s omega and phi -> phi / s (the boundary layer's gain eta / phi scales with the
loop; eta, the declared uncertainty bound, stays).  A parameter left at 0 in a scenario means
"the tuned default" (`protocol_params`, applied when the episode makes its controller); without
``tuned.toml`` (or for a family it does not list) the analytic match above is used.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
from deltaftc.controllers.fl import FLParams
from deltaftc.controllers.hinf import HINF_WEIGHTS, TABLE1, HInfParams
from deltaftc.controllers.smc import SMCParams
from scipy.optimize import brentq

from deltaftc.memo import memo


def _bandwidth(num: np.ndarray, den: np.ndarray) -> float:
    """-3 dB frequency (rad/s) of num(s)/den(s), with |T(0)| = 1."""

    def mag(w: float) -> float:
        s = 1j * w
        return abs(np.polyval(num, s) / np.polyval(den, s)) - 1.0 / math.sqrt(2.0)

    hi = 1.0
    while mag(hi) > 0:
        hi *= 2.0
    return brentq(mag, 1e-6, hi, xtol=1e-10)


def hinf_bandwidths(p: HInfParams, Minv: np.ndarray) -> np.ndarray:
    """Bandwidth of `hinf` along each eigen-direction of M^-1 (at rest, C = 0)."""
    a = p.omega3 / p.omega1
    c = math.sqrt(p.omega2**2 + 2 * p.omega1 * p.omega3) / p.omega1
    out = []
    for lam in np.linalg.eigvalsh(Minv):
        b = lam / p.omega_u**2
        kp, ki, kd = a + c * b, a * b, c + b
        out.append(_bandwidth(np.array([kd, kp, ki]), np.array([1.0, kd, kp, ki])))
    return np.array(out)


PD_BANDWIDTH_RATIO = _bandwidth(np.array([2.0, 1.0]), np.array([1.0, 2.0, 1.0]))  # critically damped, w = 1


def _gm(x: np.ndarray) -> float:
    return float(np.exp(np.mean(np.log(x))))


def target_bandwidth(Minv: np.ndarray) -> float:
    """B (rad/s): the bandwidth of Table 1's `hinf`, geometric mean over the modal directions."""
    return _gm(hinf_bandwidths(TABLE1, Minv))


def matched_omega(p: HInfParams, Minv: np.ndarray) -> float:
    """Natural frequency w of a critically damped PD loop with the bandwidth of `hinf` at weights p."""
    return _matched_omega(p, tuple(float(v) for v in np.asarray(Minv).ravel()))


@memo(maxsize=8)
def _matched_omega(p: HInfParams, minv: tuple[float, ...]) -> float:  # every episode asks the same
    return _gm(hinf_bandwidths(p, np.array(minv).reshape(3, 3))) / PD_BANDWIDTH_RATIO


def hinf_weights(w: float, Minv: np.ndarray, omega1: float = TABLE1.omega1) -> HInfParams:
    """The eq 46 weights whose loop is (s + w)^2 (s + lambda_i / wu^2) with lambda_gm / wu^2 = w."""
    lam_gm = _gm(np.linalg.eigvalsh(Minv))
    return HInfParams(omega1, omega1 * w * math.sqrt(2.0), omega1 * w * w, math.sqrt(lam_gm / w))


@memo(maxsize=8)
def _protocol_hinf(minv: tuple[float, ...]) -> HInfParams:
    Minv = np.array(minv).reshape(3, 3)
    B = target_bandwidth(Minv)
    w = brentq(lambda w: _gm(hinf_bandwidths(hinf_weights(w, Minv), Minv)) - B, 1.0, 200.0, xtol=1e-12)
    return hinf_weights(w, Minv)


def protocol_hinf(Minv: np.ndarray) -> HInfParams:
    """`hinf`'s weights by the protocol (critically damped, bandwidth B) at the given M^-1."""
    return _protocol_hinf(tuple(float(v) for v in np.asarray(Minv).ravel()))


# -- the measured defaults: one gain scale per family ----------------------------------------
TUNED_FILE = Path(__file__).with_name("tuned.toml")  # written by `deltaftc tune --write`
FAMILIES: dict[type, str] = {HInfParams: "hinf", SMCParams: "smc", FLParams: "fl"}  # Params class -> family
SMC_PHI = SMCParams.__dataclass_fields__["eta"].default / 100.0  # m/s: the analytic layer (eta / phi = 100 1/s)


def family_of(params: Any) -> str | None:
    """The tuning family of a controller's parameters ("hinf", "smc", "fl"; None: not tuned here)."""
    for cls in type(params).__mro__:
        if cls in FAMILIES:
            return FAMILIES[cls]
    return None


@memo(maxsize=1)
def tuned_table() -> dict[str, Any]:
    """``tuned.toml`` as read ({} when absent): the knobs per family and what `deltaftc tune` measured."""
    if not TUNED_FILE.is_file():
        return {}
    with TUNED_FILE.open("rb") as f:
        return tomllib.load(f)


def analytic_knobs(family: str, Minv: np.ndarray) -> dict[str, float]:
    """The knobs of the analytic protocol (the module docstring's steps 1-3)."""
    if family == "hinf":
        p = protocol_hinf(Minv)
        return {"w": p.omega3 / p.omega2 * math.sqrt(2.0)}  # omega3 = omega1 w^2, omega2 = omega1 w sqrt 2
    w = matched_omega(TABLE1, Minv)
    return {"omega": w, "phi": SMC_PHI} if family == "smc" else {"omega": w}


def default_knobs(family: str, Minv: np.ndarray) -> dict[str, float]:
    """The family's default knobs: ``tuned.toml``'s where it lists the family, else the analytic ones."""
    tuned = tuned_table().get("knobs", {}).get(family)
    return {k: float(v) for k, v in tuned.items()} if tuned else analytic_knobs(family, Minv)


def knob_params(family: str, knobs: dict[str, float], params: Any, Minv: np.ndarray) -> Any:
    """``params`` with the family's gains set from ``knobs``."""
    if family == "hinf":
        w = hinf_weights(knobs["w"], Minv)
        return dataclasses.replace(params, **{k: getattr(w, k) for k in HINF_WEIGHTS})
    if family == "smc":
        return dataclasses.replace(params, omega=knobs["omega"], phi=knobs["phi"])
    return dataclasses.replace(params, omega=knobs["omega"])


def scaled_knobs(family: str, knobs: dict[str, float], scale: float) -> dict[str, float]:
    """The knobs at gain scale ``scale`` (> 0): hinf w, fl omega, smc omega times s and smc phi over s."""
    if not scale > 0 or not math.isfinite(scale):
        raise ValueError(f"a gain scale must be a finite number > 0, got {scale}")
    if family == "hinf":
        return {"w": knobs["w"] * scale}
    if family == "smc":
        return {"omega": knobs["omega"] * scale, "phi": knobs["phi"] / scale}
    return {"omega": knobs["omega"] * scale}


def scaled_params(params: Any, scale: float) -> Any:
    """Resolved ``params`` with every closed-loop pole moved by the factor ``scale`` (> 0) -- the
    gain scale of `scaled_knobs`, for any gains of the family (Table 1's too): hinf
    (omega2, omega3, omega_u) -> (s omega2, s^2 omega3, omega_u / sqrt s), which scales the factors
    (s + lambda/wu^2)(s^2 + c s + a) of eq 47 by s; smc omega -> s omega, phi -> phi / s; fl
    omega -> s omega.  ValueError for parameters of no family (a plug-in's) or a bad scale."""
    family = family_of(params)
    if family is None:
        raise ValueError(f"{type(params).__name__}: no gain scale is defined for these parameters")
    if not scale > 0 or not math.isfinite(scale):
        raise ValueError(f"a gain scale must be a finite number > 0, got {scale}")
    if family == "hinf":
        return dataclasses.replace(params, omega2=params.omega2 * scale, omega3=params.omega3 * scale * scale,
                                   omega_u=params.omega_u / math.sqrt(scale))  # fmt: skip
    if family == "smc":
        return dataclasses.replace(params, omega=params.omega * scale, phi=params.phi / scale)
    return dataclasses.replace(params, omega=params.omega * scale)


def _left_at_zero(params: Any, family: str) -> bool:
    if family == "hinf":
        return all(getattr(params, k) == 0.0 for k in HINF_WEIGHTS)
    return params.omega == 0.0


def protocol_params(params: Any, Minv: np.ndarray) -> Any:
    """``params`` with every gain left at 0 resolved to its default (at the model's M^-1 at home):
    the tuned knobs of ``tuned.toml`` for hinf, smc and fl (smc's phi too where it is left at 0);
    a plug-in's ``omega`` left at 0 by the analytic match of a PD loop."""
    family = family_of(params)
    if family is None:
        if hasattr(params, "omega") and params.omega == 0.0:
            params = dataclasses.replace(params, omega=matched_omega(TABLE1, Minv))
        return params
    knobs = default_knobs(family, Minv)
    if family == "smc" and params.phi == 0.0:
        params = dataclasses.replace(params, phi=knobs["phi"])
    if _left_at_zero(params, family):
        keep = {"phi": params.phi} if family == "smc" else {}
        params = knob_params(family, {**knobs, **keep}, params, Minv)
    return params


def operating_point(params: Any, Minv: np.ndarray) -> dict[str, Any]:
    """What is known of the operating point of a controller with (resolved) ``params``: the
    bandwidths, compliance and noise gain `deltaftc tune` measured, where the params are the tuned
    defaults of their family; else a status saying they were not measured."""
    family = family_of(params)
    if family is None:
        return {"status": "not measured (no gain scale is defined for this controller)"}
    tuned = tuned_table()
    knobs, meas = tuned.get("knobs", {}).get(family), tuned.get("measured", {}).get(family)
    if not knobs or not meas:
        return {"status": "not measured (controllers/tuned.toml has no measurement of this family)"}
    keys = HINF_WEIGHTS if family == "hinf" else ("omega", "phi") if family == "smc" else ("omega",)
    current = {k: getattr(params, k) for k in keys}
    expected = {k: float(v) for k, v in knobs.items()}
    if family == "hinf":
        w = hinf_weights(expected["w"], Minv)
        expected = {k: getattr(w, k) for k in HINF_WEIGHTS}
    if any(not math.isclose(current[k], expected[k], rel_tol=1e-12) for k in keys):
        return {"status": "not measured (gains differ from the tuned defaults: deltaftc tune --measure measures them)"}
    return {
        "status": "measured",
        "source": "controllers/tuned.toml (deltaftc tune)",
        "target_bandwidth": float(tuned.get("target_bandwidth", math.nan)),
        "bandwidths": {
            k.removeprefix("bandwidth_").replace("mm", " mm"): v for k, v in meas.items() if k.startswith("bandwidth_")
        },  # fmt: skip
        "compliance": meas.get("compliance"),
        "noise_gain": meas.get("noise_gain"),
    }
