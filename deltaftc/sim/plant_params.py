"""The physical parameters of the MuJoCo plant that a scenario (`[plant]`) or a campaign
(`[draw.plant]`) may change, with their units, ranges and nominal values.

The nominal values are those of `models/delta3p2us/params.toml` (sections ``[mass]`` and
``[realistic]``).  Only the MuJoCo plant changes: the controllers and observers keep the nominal
analytical model, so a changed parameter is a model mismatch they must tolerate.  The model of a
variant and its parameters is built by `deltaftc.sim.mjcf.build_model`.

The masses act on both variants; the ``realistic`` effects (payload, friction, armature, hinge
damping) exist only in the realistic plant (`deltaftc.sim.mjcf.build_robot_xml`).

Static capacity (`payload_capacity`): holding the mechanism still at the home pose p0 takes the
slider forces of the gravity term of the reduced model (`deltaftc.model.robot`, eq 27)

    tau_s = -m_q g sin(beta) 1 + m_p g J^T e_z,   m_q = m_a + m_II/2,   m_p = m_e + 3 m_II/2 + payload,

with J = dp/dq at the home pose.  This is exact for the MuJoCo plant too: a static load depends
only on where the masses' centres are (a uniform rod weighs on its two ends as two half masses),
and the payload is a point mass at the platform centre.  The payload is static-feasible when
|tau_s,i| <= the saturation force on every slider; `payload_capacity` is the largest such payload.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from deltaftc.errors import ConfigError
from deltaftc.memo import memo
from deltaftc.model.robot import DeltaRobot, RobotParams, load_params
from deltaftc.resources import PARAMS_FILE


@dataclass(frozen=True)
class ParamInfo:
    """One plant parameter: its params.toml section, unit, lower bound (strict or not), upper bound
    and meaning.  The payload's real upper bound is the static capacity (`payload_capacity`)."""

    section: str  # "mass" or "realistic"
    unit: str
    lo: float
    lo_strict: bool
    hi: float
    meaning: str

    def expect(self) -> str:
        """The accepted values in words: ``"a number in (0, 1000] kg"``."""
        lb = "(" if self.lo_strict else "["
        return f"a number in {lb}{self.lo:g}, {self.hi:g}] {self.unit}"

    def ok(self, v: float) -> bool:
        """Whether ``v`` lies in the range."""
        return (v > self.lo if self.lo_strict else v >= self.lo) and v <= self.hi


PARAMETERS: dict[str, ParamInfo] = {
    "m_a": ParamInfo("mass", "kg", 0.0, True, 1e3, "slider (actuator piston) mass"),
    "m_II": ParamInfo("mass", "kg", 0.0, True, 1e3, "mass of one parallelogram (both rods)"),
    "m_e": ParamInfo("mass", "kg", 0.0, True, 1e3, "end-effector platform mass"),
    "payload": ParamInfo("realistic", "kg", 0.0, False, 1e3, "point mass carried by the platform"),
    "slider_damping": ParamInfo("realistic", "N s/m", 0.0, False, 1e3, "viscous friction of each slide"),
    "slider_frictionloss": ParamInfo("realistic", "N", 0.0, False, 1e3, "dry (Coulomb) friction of each slide"),
    "slider_armature": ParamInfo("realistic", "kg", 0.0, False, 1e3, "reflected rotor/belt inertia of each drive"),
    "hinge_damping": ParamInfo("realistic", "N m s/rad", 0.0, False, 1e3, "damping of each universal-joint hinge"),
}
SCALE_RANGE = (0.0, 100.0)  # a '<name>_scale' factor lies in (0, 100]


@dataclass(frozen=True)
class PlantParams:
    """Absolute values of the plant parameters (`PARAMETERS` gives each one's unit and range)."""

    m_a: float
    m_II: float
    m_e: float
    payload: float
    slider_damping: float
    slider_frictionloss: float
    slider_armature: float
    hinge_damping: float

    @classmethod
    def nominal(cls) -> PlantParams:
        """The values of `models/delta3p2us/params.toml`."""
        return _nominal()

    def replace(self, **changes: float) -> PlantParams:
        """These parameters with ``changes`` (names of `PARAMETERS`, absolute values)."""
        return dataclasses.replace(self, **{k: float(v) for k, v in changes.items()})

    def as_dict(self) -> dict[str, float]:
        """name -> value, in the order of `PARAMETERS`."""
        return {k: getattr(self, k) for k in PARAMETERS}

    def changed(self) -> dict[str, float]:
        """The parameters that differ from the nominal ones."""
        nom = _nominal()
        return {k: v for k, v in self.as_dict().items() if v != getattr(nom, k)}

    def robot_params(self, base: RobotParams) -> RobotParams:
        """``base`` (geometry, gravity, ...) with these masses and realistic effects."""
        mass = {k: getattr(self, k) for k, info in PARAMETERS.items() if info.section == "mass"}
        real = {k: getattr(self, k) for k, info in PARAMETERS.items() if info.section == "realistic"}
        return dataclasses.replace(base, **mass, realistic=dataclasses.replace(base.realistic, **real))


@memo(maxsize=1)
def _nominal() -> PlantParams:
    P = load_params(PARAMS_FILE)
    return PlantParams(
        **{k: float(getattr(P if info.section == "mass" else P.realistic, k)) for k, info in PARAMETERS.items()}
    )


def _gravity_terms(robot: DeltaRobot, params: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """(a, b): the static slider forces at the home pose are a + payload * b (N, N/kg)."""
    P = robot.params
    jz = robot.jacobian(robot.q0, np.asarray(P.p0, float))[2, :]  # J^T e_z
    m_q = params.m_a + params.m_II / 2.0
    m_p0 = params.m_e + 1.5 * params.m_II
    return -m_q * P.g * math.sin(P.beta) + m_p0 * P.g * jz, P.g * jz


def static_forces(robot: DeltaRobot, params: PlantParams, payload: float | None = None) -> np.ndarray:
    """Slider forces (N) that hold the plant still at the home pose (module docstring);
    ``payload`` defaults to ``params.payload`` (pass 0 for the ideal plant, which has none)."""
    a, b = _gravity_terms(robot, params)
    return a + (params.payload if payload is None else payload) * b


def payload_capacity(robot: DeltaRobot, params: PlantParams, saturation: float) -> float:
    """The largest payload (kg) the sliders hold still at the home pose within +-``saturation`` N
    (module docstring); negative when the plant's own masses already exceed it."""
    a, b = _gravity_terms(robot, params)
    cap = math.inf
    for ai, bi in zip(a, b, strict=True):
        if bi != 0.0:
            cap = min(cap, (math.copysign(saturation, bi) - ai) / bi)
        elif abs(ai) > saturation:
            return -math.inf
    return float(cap)


def parse_plant_table(
    entries: dict[str, Any], where: Callable[[str], str], variant: str, base: PlantParams | None = None
) -> tuple[PlantParams, dict[str, str]]:
    """The `PlantParams` of a ``[plant]`` table: each key a parameter name with an absolute value, or
    ``<name>_scale``, a factor on the nominal value; ``where(key)`` starts the error messages.

    Returns the parameters (``base`` with the table's values, default the nominal ones) and, per
    parameter given, the key that gave it.  Raises `ConfigError` for an unknown key, a parameter
    given twice, a value out of its range, or a realistic-only parameter on the ideal plant.
    """
    nominal = _nominal()
    values: dict[str, float] = {}
    keys: dict[str, str] = {}
    for k, v in entries.items():
        name, scaled = (k[: -len("_scale")], True) if k.endswith("_scale") else (k, False)
        info = PARAMETERS.get(name)
        if info is None:
            raise ConfigError(
                f"{where(k)} is unknown (expected one of {sorted(PARAMETERS)}, each as an absolute value or as "
                "'<name>_scale', a factor on the nominal value of models/delta3p2us/params.toml)"
            )
        if name in keys:
            raise ConfigError(f"{where(k)}: '{name}' is given both absolute and as '{name}_scale'")
        if variant != "realistic" and info.section == "realistic":
            raise ConfigError(f"{where(k)}: the {variant} plant has no {info.meaning} (only the realistic plant)")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise ConfigError(f"{where(k)} must be a number, got {v!r}")
        if scaled:
            if not SCALE_RANGE[0] < float(v) <= SCALE_RANGE[1]:
                raise ConfigError(f"{where(k)} must be a factor in (0, {SCALE_RANGE[1]:g}], got {v!r}")
            x = float(v) * getattr(nominal, name)
        else:
            x = float(v)
        if not info.ok(x):
            raise ConfigError(f"{where(k)} must be {info.expect()} ({info.meaning}), got {v!r}")
        values[name], keys[name] = x, k
    return (base or nominal).replace(**values), keys
