"""The actuator fault kinds: one table, `FAULT_KINDS`, the single home of each kind's name, code,
keys, valid ranges, units and description.

Every reader of a fault kind reads this table: the scenario parser (the keys and ranges of a
``[[faults.actuator]]`` table, `deltaftc.scenario.scenario`), the campaign's ``[draw.fault]``
parser and draws (`deltaftc.campaign.spec`, `deltaftc.campaign.draws`), the report's fault table
(`deltaftc.viz.report.sections`) and the envelope search's families (`deltaftc.campaign.envelope`).
A kind's force law is its branch in `deltaftc.sim.faults.fault_forces`, on the kind's code: one
of the module-level int constants below, which numba compiles as the literal it is (a table of
objects could not be read there).  Adding a kind: scenarios/README.md, "Adding a fault kind".

Besides its own keys (`FaultKind.params`, `FaultKind.other_keys`) every kind takes ``type``,
``onset``, ``duration``, ``nu`` and ``label``, and ``channel`` unless it covers all three
channels (`FaultKind.channel`); those are the parser's.
"""

from __future__ import annotations

from dataclasses import dataclass

# The codes `deltaftc.sim.faults.fault_forces` compares a fault window's kind against
# (`FaultTable.kind`); each is its kind's index in `FAULT_KINDS` (and `FAULT_TYPES`).
EXPRESSION, BIAS, LOSS_OF_EFFECTIVENESS, STUCK, LOCKED, GAIN_DRIFT, DROPOUT, INTERMITTENT = range(8)


@dataclass(frozen=True)
class Param:
    """A numeric key of a ``[[faults.actuator]]`` table: its valid range [lo, hi], its unit ("": a
    dimensionless number) and what it means; ``integer``: an integer key."""

    key: str
    lo: float
    hi: float
    unit: str
    meaning: str
    integer: bool = False

    def shown(self, value: float) -> str:
        """``key = value unit``, as the report writes it."""
        return f"{self.key} = {value:g}" + (f" {self.unit}" if self.unit else "")


@dataclass(frozen=True)
class Draw:
    """A ``[draw.fault]`` key of a kind: a distribution of numbers in [lo, hi] (unit ``unit``)
    whose draw is written to the ``[[faults.actuator]]`` key ``target`` (None: the expression
    scale, which multiplies the template's expressions); ``default`` when the key is absent
    (None: required when the kind can be drawn)."""

    key: str
    lo: float
    hi: float
    unit: str
    target: str | None
    default: float | None = None


def _drawn(key: str, p: Param) -> Draw:
    """The [draw.fault] key ``key`` that draws the fault key ``p`` over its whole valid range."""
    return Draw(key, p.lo, p.hi, p.unit, p.key)


@dataclass(frozen=True)
class FaultKind:
    """One actuator fault kind.

    ``params``: its numeric ``[[faults.actuator]]`` keys; ``magnitude``: the one of them held as
    `ActuatorFault.value` (None: the kind has no magnitude, its value is 0); ``other_keys``: its
    keys that are not numbers; ``draws``: its ``[draw.fault]`` keys, the magnitude's first;
    ``channel``: whether it acts on one channel (``channel`` = 1, 2 or 3); ``short``: the name the
    envelope search calls its family by.
    """

    name: str
    code: int
    description: str
    params: tuple[Param, ...] = ()
    magnitude: str | None = None
    other_keys: tuple[str, ...] = ()
    draws: tuple[Draw, ...] = ()
    channel: bool = True
    short: str = ""

    def param(self, key: str) -> Param:
        """The numeric key ``key`` of this kind (KeyError when it has none of that name)."""
        for p in self.params:
            if p.key == key:
                return p
        raise KeyError(key)

    @property
    def keys(self) -> tuple[str, ...]:
        """Every key of this kind's own (numeric, then the others)."""
        return tuple(p.key for p in self.params) + self.other_keys

    @property
    def magnitude_param(self) -> Param | None:
        """The numeric key held as `ActuatorFault.value`, or None."""
        return None if self.magnitude is None else self.param(self.magnitude)

    @property
    def family(self) -> str:
        """The envelope's name of the kind (``short``, else ``name``)."""
        return self.short or self.name


FORCE = Param("value", -1e4, 1e4, "N", "the force added to the command (bias, intermittent's on windows)")
MEAN_ON = Param("mean_on", 1e-3, 1e4, "s", "the mean duration of the seeded pattern's on windows")
MEAN_OFF = Param("mean_off", 1e-3, 1e4, "s", "the mean duration of the seeded pattern's off windows")
PATTERN_SEED = Param("seed", 0, 2**32 - 1, "", "the seed of the on/off pattern (default: the scenario's)", True)
K = Param("k", 0.0, 1.0, "", "the effectiveness lost: applied = (1 - k) tau")
STUCK_FORCE = Param("value", -1e4, 1e4, "N", "the force the actuator delivers, whatever it is commanded")
RATE = Param("rate", 1e-6, 1e3, "1/s", "the effectiveness lost per second")

_KINDS = (
    FaultKind(
        "expression", EXPRESSION, "delta_tau_i = beta f_i(q, qd, tau, t, x, y, z, J, M, G) on each channel (eq 48)",
        other_keys=("expr", "sign"), channel=False,
        draws=(Draw("scale", -100.0, 100.0, "(factor on the scenario's expression)", None, 1.0),),
    ),
    FaultKind(
        "bias", BIAS, "a force added to the command: delta_tau_c = beta value",
        params=(FORCE,), magnitude="value", draws=(_drawn("bias", FORCE),),
    ),
    FaultKind(
        "loss_of_effectiveness", LOSS_OF_EFFECTIVENESS, "the command delivered in part: applied = (1 - beta k) tau_c",
        params=(K,), magnitude="k", draws=(_drawn("k", K),), short="loe",
    ),
    FaultKind(
        "stuck", STUCK, "the actuator delivers a constant force: applied = value",
        params=(STUCK_FORCE,), magnitude="value", draws=(_drawn("stuck", STUCK_FORCE),),
    ),
    FaultKind(
        "locked", LOCKED, "the slider is held where it was at the window's start",
    ),
    FaultKind(
        "gain_drift", GAIN_DRIFT, "effectiveness drifting away: applied = (1 - min(rate (t - s), 1)) tau_c",
        params=(RATE,), magnitude="rate", draws=(_drawn("rate", RATE),),
    ),
    FaultKind(
        "dropout", DROPOUT, "the command is lost: applied = 0",
        draws=(Draw("dropout_duration", 1e-3, 1e4, "s", "duration"),),
    ),
    FaultKind(
        "intermittent", INTERMITTENT, "a bias that comes and goes: delta_tau_c = beta value on each window, 0 between",
        params=(FORCE, MEAN_ON, MEAN_OFF, PATTERN_SEED), magnitude="value", other_keys=("windows",),
        draws=(_drawn("intermittent", FORCE), _drawn("mean_on", MEAN_ON), _drawn("mean_off", MEAN_OFF)),
    ),
)  # fmt: skip

FAULT_KINDS: dict[str, FaultKind] = {k.name: k for k in _KINDS}
FAULT_TYPES: tuple[str, ...] = tuple(FAULT_KINDS)  # the kinds' names, in code order
assert [k.code for k in _KINDS] == list(range(len(_KINDS))), "a kind's code is its index in FAULT_KINDS"
