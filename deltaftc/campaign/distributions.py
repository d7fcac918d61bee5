"""The distributions a campaign spec draws its quantities from, and their validation.

A quantity is given in the spec as a constant, a list (uniform choice) or an inline table
(``{uniform = [lo, hi]}``, ...); `parse_dist` checks it against what the quantity may take (a
`Checker`) and returns a `Dist`, whose `Dist.sample` draws one value.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from deltaftc.config import is_number
from deltaftc.errors import ConfigError


@dataclass(frozen=True)
class Dist:
    """A distribution of one drawn quantity.

    kind: ``const`` (args = (value,)), ``choice`` (args = values, weights), ``uniform``,
    ``loguniform`` (args = (lo, hi)), ``normal`` (args = (mean, std), clip = (lo, hi)),
    ``int`` (args = (lo, hi), inclusive).
    """

    kind: str
    args: tuple[Any, ...]
    weights: tuple[float, ...] | None = None
    clip: tuple[float, float] | None = None

    def sample(self, rng: np.random.Generator) -> Any:
        """One value drawn with ``rng``."""
        k, a = self.kind, self.args
        if k == "const":
            return a[0]
        if k == "choice":
            i = int(rng.choice(len(a), p=None if self.weights is None else np.asarray(self.weights)))
            return a[i]
        if k == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if k == "loguniform":
            return float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        if k == "normal":
            x = float(rng.normal(a[0], a[1]))
            return float(np.clip(x, *self.clip)) if self.clip else x
        if k == "int":
            return int(rng.integers(a[0], a[1], endpoint=True))
        raise AssertionError(k)

    def support(self) -> list[Any]:
        """Values that bound what `sample` can return (all values for const/choice)."""
        if self.kind in ("const", "choice"):
            return list(self.args)
        if self.kind == "normal":
            return list(self.clip) if self.clip else []
        return list(self.args)

    def to_json(self) -> Any:
        """The spec form of this distribution (a constant or an inline table)."""
        if self.kind == "const":
            return self.args[0]
        d: dict[str, Any] = {self.kind: list(self.args)}
        if self.weights is not None:
            d["weights"] = list(self.weights)
        if self.clip is not None:
            d["clip"] = list(self.clip)
        return d


DIST_FORMS = (  # the forms of a drawn quantity, in words, for error messages
    "a constant, a list (uniform choice), {choice = [...], weights = [...]}, {uniform = [lo, hi]}, "
    "{loguniform = [lo, hi]}, {normal = [mean, std], clip = [lo, hi]} or {int = [lo, hi]}"
)


@dataclass(frozen=True)
class Checker:
    """What one drawn quantity may take.

    expect: the accepted values in words ("a number in [0, 1]"), for error messages;
    ok: whether one value is accepted; numeric: ranges (uniform, normal, ...) are allowed;
    integer: only integer ranges (``{int = [lo, hi]}``) are.
    """

    expect: str
    ok: Callable[[Any], bool]
    numeric: bool = True
    integer: bool = False


def num_range(lo: float, hi: float, unit: str = "", lo_strict: bool = False) -> Checker:
    """Numbers in [lo, hi] (in (lo, hi] with ``lo_strict``)."""
    lb = "(" if lo_strict else "["
    return Checker(
        f"a number in {lb}{lo:g}, {hi:g}]{' ' + unit if unit else ''}",
        lambda v: is_number(v) and (v > lo if lo_strict else v >= lo) and v <= hi,
    )


def parse_dist(where: str, v: Any, chk: Checker) -> Dist:
    """The distribution that the spec value ``v`` gives, every value of which ``chk`` accepts;
    ``where`` (the file and key) starts the error messages."""

    def bad(msg: str) -> ConfigError:
        return ConfigError(f"{where} {msg}")

    def check_values(vals: Iterable[Any]) -> None:
        for x in vals:
            if not chk.ok(x):
                raise bad(f"must draw {chk.expect}, but can give {x!r}")

    if isinstance(v, dict):
        forms = [k for k in ("choice", "uniform", "loguniform", "normal", "int") if k in v]
        extra = set(v) - {"choice", "uniform", "loguniform", "normal", "int", "weights", "clip"}
        if len(forms) != 1 or extra:
            raise bad(f"must be {DIST_FORMS}; got {v!r}")
        kind = forms[0]
        a = v[kind]
        if "weights" in v and kind != "choice":
            raise bad(f"'weights' only goes with 'choice', got {v!r}")
        if "clip" in v and kind != "normal":
            raise bad(f"'clip' only goes with 'normal', got {v!r}")
        if kind == "choice":
            if not (isinstance(a, list) and a):
                raise bad(f"choice must be a non-empty list, got {a!r}")
            check_values(a)
            w = v.get("weights")
            weights = None
            if w is not None:
                if not (
                    isinstance(w, list) and len(w) == len(a) and all(is_number(x) and x >= 0 for x in w) and sum(w) > 0
                ):
                    raise bad(f"weights must be {len(a)} numbers >= 0 (not all 0), got {w!r}")
                weights = tuple(float(x) / float(sum(w)) for x in w)
            return Dist("choice", tuple(a), weights)
        if not chk.numeric:
            raise bad(f"must draw {chk.expect}: use a constant, a list or {{choice = [...]}}, got {v!r}")
        if not (isinstance(a, list) and len(a) == 2 and all(is_number(x) for x in a)):
            raise bad(f"{kind} must be a list of 2 numbers, got {a!r}")
        lo, hi = float(a[0]), float(a[1])
        if kind == "normal":
            if hi <= 0:
                raise bad(f"normal = [mean, std] needs std > 0, got {a!r}")
            c = v.get("clip")
            if c is None:
                raise bad(f"normal needs clip = [lo, hi] (values {chk.expect}), got {v!r}")
            if not (isinstance(c, list) and len(c) == 2 and all(is_number(x) for x in c) and c[0] <= c[1]):
                raise bad(f"clip must be [lo, hi] with lo <= hi, got {c!r}")
            check_values([float(c[0]), float(c[1])])
            return Dist("normal", (lo, hi), clip=(float(c[0]), float(c[1])))
        if lo > hi:
            raise bad(f"{kind} = [lo, hi] needs lo <= hi, got {a!r}")
        if kind == "loguniform" and lo <= 0:
            raise bad(f"loguniform = [lo, hi] needs lo > 0, got {a!r}")
        if kind == "int":
            if not all(float(x).is_integer() for x in a):
                raise bad(f"int = [lo, hi] needs integers, got {a!r}")
            check_values([int(lo), int(hi)])
            return Dist("int", (int(lo), int(hi)))
        if chk.integer:
            raise bad(f"must draw {chk.expect}: use a list, {{choice = [...]}} or {{int = [lo, hi]}}, got {v!r}")
        check_values([lo, hi])
        return Dist(kind, (lo, hi))
    if isinstance(v, list):
        if not v:
            raise bad(f"must be {DIST_FORMS}; got an empty list")
        check_values(v)
        return Dist("choice", tuple(v))
    check_values([v])
    return Dist("const", (v,))
