"""The roles of the controllers in the paper's claims (`deltaftc.analysis.claims`): which one is
proposed, which are its FTC rivals (the same diagnosis and accommodation) and which are the
baselines without accommodation -- the ``[claims]`` table of a scenario or a campaign spec
(`scenarios/README.md`).  Without one, the paper's: ftc_hinf against ftc_smc, ftc_fl and smc, fl.

    [claims]
    proposed = "my_pd"             # default: "ftc_hinf"
    ftc_rivals = ["ftc_smc"]       # default: ["ftc_smc", "ftc_fl"], less the proposed
    baselines = ["smc", "fl"]      # default: ["smc", "fl"], less the proposed

A name given must be one of the controllers of the scenario (campaign); a default names the
paper's controllers whether they run or not (a claim whose controller did not run is *not tested*).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from deltaftc.config import Table
from deltaftc.errors import ConfigError

LISTS = ("ftc_rivals", "baselines")


@dataclass(frozen=True)
class Roles:
    """Who the claims compare: the proposed controller, its FTC rivals and the baselines."""

    proposed: str = "ftc_hinf"
    ftc_rivals: tuple[str, ...] = ("ftc_smc", "ftc_fl")  # the conclusion's "SMC- and FL-based FTC schemes"
    baselines: tuple[str, ...] = ("smc", "fl")  # Figures 3-9: the baselines as the paper simulates them


PAPER = Roles()


def parse_roles(t: Table, known: Sequence[str], base: Roles = PAPER, whose: str = "the scenario's") -> Roles:
    """``[claims]`` (the Table ``t``) over ``base`` (the roles of a key not given; the names given
    leave its lists); every name given must be one of ``known`` (``whose`` controllers, in errors)."""
    if not t.data:
        t.finish()
        return base
    names = list(dict.fromkeys(known))

    def check(key: str, v: object) -> None:
        if not (isinstance(v, str) and v in names):
            raise ConfigError(f"{t.where(key)} must name one of {whose} controllers {names}, got {v!r}")

    proposed = t.get("proposed", None, "a controller name")
    if proposed is None:
        proposed = base.proposed
    else:
        check("proposed", proposed)
    given: dict[str, tuple[str, ...]] = {}
    for key in LISTS:
        v = t.get(key, None, "a list of controller names")
        if v is None:
            continue
        if not isinstance(v, list):
            raise ConfigError(f"{t.where(key)} must be a list of {whose} controllers {names}, got {v!r}")
        for x in v:
            check(key, x)
        if len(set(v)) != len(v):
            raise ConfigError(f"{t.where(key)} lists a controller twice: {v}")
        if proposed in v:
            raise ConfigError(f"{t.where(key)} must not name the proposed controller {proposed!r}, got {v}")
        given[key] = tuple(v)
    if len(given) == 2 and set(given["ftc_rivals"]) & set(given["baselines"]):
        both = sorted(set(given["ftc_rivals"]) & set(given["baselines"]))
        raise ConfigError(f"{t.where('baselines')} must not name an FTC rival ('{t.path}.ftc_rivals') too: {both}")
    t.finish()
    taken = {proposed, *(n for v in given.values() for n in v)}
    lists = {k: given.get(k, tuple(n for n in getattr(base, k) if n not in taken)) for k in LISTS}
    return Roles(proposed, **lists)
