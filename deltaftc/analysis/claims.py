"""The paper's claims as measured tests: for one run (report.md) and over a campaign (summary.md).

Each claim is quoted from the paper (§8, Figures 3-11, and its conclusion), with the number that
tests it and a verdict: *holds*, *does not hold on this plant*, or *undecided* (a campaign whose 95 %
interval straddles the bound), or *not tested* (a controller it needs did not run).

Who is compared is the scenario's (or campaign's) ``[claims]`` table, a `Roles` record
(`deltaftc.scenario.roles`): the proposed controller, its FTC rivals (the same diagnosis and
accommodation) and the baselines without accommodation -- by default the paper's, ftc_hinf against
ftc_smc, ftc_fl and smc, fl.

One run: the comparison itself.  A campaign: **paired** over the episodes, each a plant and fault
draw that every controller ran -- the win rate of A over B is the share of the draws on which A's
criterion is lower than B's (an episode that did not end ``ok`` loses to one that did; draws where
neither did are left out), with its Wilson 95 % interval; a claim "A beats B" holds when the
interval lies above 50 %, does not hold when it lies below, and is undecided otherwise.  The
bounds every claim is tested against are fixed here, not fitted to a result:

* "declined significantly" / "maintained its performance": RMS joint error after the fault over
  RMS error before it, > 2 and <= 2 (`DEGRADED`);
* "reasonable control effort compared to" the FTC baselines: at most `REASONABLE` = 1.1x theirs
  in total variation of the force and in its power above the loop's bandwidth (``control_hf_power``).
  The energy int |tau|^2 dt is reported but is no verdict: gravity compensation dominates it, so all
  controllers come within a fraction of a percent of each other and the test could not fail;
  "the lowest criteria": strictly lower, an episode that did not end ``ok`` losing to one that did
  (and its criteria held to the horizon: `deltaftc.analysis.metrics`);
* "high accuracy" of the velocity estimate: RMS error <= 10 % of the RMS true velocity
  (`VELOCITY_ACCURACY`); "no chattering": the estimate's total variation <= 2x the true velocity's
  (`CHATTER_RATIO`);
* "as the fault occurs, the residuals cross the threshold": detected within 0.1 s of the onset
  (`PROMPT`), no false alarm.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from deltaftc.analysis.intervals import wilson
from deltaftc.scenario.roles import PAPER, Roles

DEGRADED = 2.0  # RMS after / RMS before the fault: "declined significantly" above, "maintained" at or below
VELOCITY_ACCURACY = 0.10  # velocity RMSE / RMS true velocity: "high accuracy" at or below
CHATTER_RATIO = 2.0  # TV(qd_hat) / TV(qd): "no chattering" at or below
PROMPT = 0.1  # s from the onset: "as the fault occurs"
REASONABLE = 1.1  # effort of the proposed / effort of a baseline: "reasonable" at or below
EFFORT = ("control_tv", "control_hf_power")  # what "reasonable effort" is tested on (not int tau^2: see above)
CRITERIA = ("ITAE", "ITASE", "IASE")  # eq 62
HOLDS, FAILS, UNDECIDED, UNTESTED = "holds", "does not hold on this plant", "undecided", "not tested"


@dataclass
class Claim:
    """One claim of the paper, the number that tests it and the verdict."""

    key: str
    claim: str  # the paper's words
    source: str  # where the paper makes it
    test: str  # what is measured
    value: str = ""  # the measured number(s)
    verdict: str = UNTESTED
    details: dict[str, Any] = field(default_factory=dict)
    either_way: str = ""  # why the test could come out either way on this plant
    basis: str = ""  # the operating point the comparison is made at (controllers' measured bandwidths)


def _verdict(ok: bool | None) -> str:
    return UNTESTED if ok is None else HOLDS if ok else FAILS


def _all(values: Iterable[bool | None]) -> bool | None:
    v = list(values)
    return None if not v or any(x is None for x in v) else all(v)


def _ratio(m: dict[str, Any]) -> float | None:
    a, b = m.get("rms_error_after_fault"), m.get("rms_error_before_fault")
    return None if a is None or not b else a / b


def _and(names: Iterable[str]) -> str:
    """``a``, ``a and b``, ``a, b and c`` (``none``: no name)."""
    v = list(names)
    return "none" if not v else v[0] if len(v) == 1 else f"{', '.join(v[:-1])} and {v[-1]}"


def _claim_texts(roles: Roles = PAPER) -> list[Claim]:
    """The claims, their tests naming the controllers of ``roles``, and why each could fail."""
    p, ftc, base = roles.proposed, _and(roles.ftc_rivals), _and(roles.baselines)
    ftc_s, base_s = (_and(f"{n}'s" for n in v) for v in (roles.ftc_rivals, roles.baselines))
    return [
        Claim("lowest_criteria_vs_ftc", "the proposed FTC ... compared to conventional SMC- and FL-based FTC schemes "
              "(lowest ITAE, ITASE, IASE)", "§9 conclusion; Figure 9",
              f"{p}'s ITAE, ITASE and IASE against {ftc} (the same diagnosis and accommodation)",
              either_way="at matched measured bandwidth the laws differ only in structure (integral action, "
              "switching term): either can track the faulted path better; a tuning that is not matched decides it "
              "instead (deltaftc compare shows the fronts)"),
        Claim("lowest_criteria_vs_baselines", "FTC on the basis of H∞ has the minimum value for the three criteria",
              "§8, Figure 9", f"{p}'s ITAE, ITASE and IASE against {base} (no accommodation)",
              either_way="a robust law without accommodation can absorb a fault that stays inside its margins; the "
              "accommodation can also cost accuracy (its transient, a wrong isolation)"),
        Claim("baselines_degrade", "under the influence of actuator faults the tracking performance of the SM and "
              "FL controllers is declined significantly", "§8, Figures 3-6",
              f"{base_s} RMS error after the fault > {DEGRADED:g}x before it",
              either_way="a small or slowly growing fault, or high gains, keep the ratio under the bound"),
        Claim("proposed_maintains", "upon occurring fault at 1.5 sec, it has maintained its high performance",
              "§8, Figures 3-4", f"{p}'s RMS error after the fault <= {DEGRADED:g}x before it",
              either_way="a late detection, a wrong isolation or a fault beyond the actuator's authority lets the "
              "error grow past the bound"),
        Claim("reasonable_effort", "for reasonable control effort compared to conventional SMC- and FL-based FTC "
              "schemes", "§9 conclusion; Figure 8",
              f"{p}'s total variation of the force and its power above the loop's bandwidth <= {REASONABLE:g}x "
              f"{ftc_s} (int |tau|^2 dt reported, not tested: gravity dominates it)",
              either_way="the laws put different amounts of sensor noise and switching on the actuators (measured "
              "noise gains differ); at matched bandwidth either can be the busier one"),
        Claim("velocity_no_chattering", "this observer is able to estimate the velocities with high accuracy and "
              "no chattering", "§8, Figure 10",
              f"{p}'s velocity RMSE <= {100 * VELOCITY_ACCURACY:g} % of the RMS true velocity and "
              f"TV(qd_hat) <= {CHATTER_RATIO:g}x TV(qd)",
              either_way="a super-twisting observer chatters when its gains are large against the noise, and lags "
              "when they are small"),
        Claim("residuals_cross", "as the fault occurs, the residuals cross the predefined threshold", "§8, Figure 11",
              f"{p}: detected within {1e3 * PROMPT:g} ms of the onset, no false alarm",
              either_way="the threshold covers the declared uncertainty: a fault below the minimum detectable one, "
              "or a plant outside the declared set, fails it"),
    ]  # fmt: skip


def comparison_basis(operating: dict[str, dict[str, Any]], names: Iterable[str]) -> str:
    """One line naming the operating point of the compared controllers: their measured bandwidths
    (``operating``: controller -> the ``operating_point`` of metrics.json); the front verdicts
    are `deltaftc compare`'s."""
    parts = []
    for n in names:
        bw = (operating.get(n) or {}).get("bandwidths") or {}
        vals = [f"{v:.0f}" if isinstance(v, int | float) else str(v) for v in bw.values()]
        parts.append(f"{n} {' / '.join(vals)}" if vals else f"{n} not measured")
    amps = next((" / ".join(op["bandwidths"]) for op in operating.values() if op and op.get("bandwidths")), "")
    head = f"the default gains, measured -3 dB bandwidth (rad/s at {amps} reference sines, controllers/tuned.toml)"
    return f"{head}: {'; '.join(parts)}; effort-performance fronts: deltaftc compare"


# -- one run -----------------------------------------------------------------------------------
def episode_claims(metrics: dict[str, dict[str, Any]], roles: Roles | None = None) -> list[Claim]:
    """The claims tested on one run: ``metrics`` maps controller -> `episode_metrics`; ``roles``:
    who is compared (the scenario's ``[claims]``; default the paper's)."""
    roles = roles or PAPER
    out = _claim_texts(roles)
    by = {c.key: c for c in out}
    p = metrics.get(roles.proposed)
    if p is None:
        return out
    basis = comparison_basis({n: m.get("operating_point") or {} for n, m in metrics.items()},
                             [n for n in (roles.proposed, *roles.ftc_rivals, *roles.baselines) if n in metrics])  # fmt: skip
    for c in out:
        c.basis = basis

    def beats(others: tuple[str, ...], keys: tuple[str, ...], factor: float = 0.0,
              by_status: bool = False) -> tuple[bool | None, list[str]]:  # fmt: skip
        """Whether the proposed is lower than every other on every key (factor > 0: at most factor x
        theirs); ``by_status``: an episode that did not end ok loses to one that did, whatever its values."""
        oks, vals = [], []
        for o in others:
            m = metrics.get(o)
            if m is None:
                oks.append(None)
                continue
            if by_status and (p["status"] == "ok") != (m["status"] == "ok"):
                oks.append(p["status"] == "ok")
                vals.append(f"{o} {m['status']}" if p["status"] == "ok" else f"{roles.proposed} {p['status']}")
                continue
            for k in keys:
                a, b = p.get(k), m.get(k)
                ok = None if a is None or b is None else (a <= factor * b if factor else a < b)
                oks.append(ok)
                vals.append(f"{k} {a:.3g} vs {o} {b:.3g}" if ok is not None else f"{k}: -")
        return _all(oks), vals

    for key, others in (
        ("lowest_criteria_vs_ftc", roles.ftc_rivals),
        ("lowest_criteria_vs_baselines", roles.baselines),
    ):
        ok, vals = beats(others, CRITERIA, by_status=True)
        by[key].verdict, by[key].value = _verdict(ok), "; ".join(vals)
    oks, vals = [], []
    for o in roles.baselines:
        r = _ratio(metrics[o]) if o in metrics else None
        oks.append(None if r is None else r > DEGRADED)
        vals.append(f"{o} {r:.2f}x" if r is not None else f"{o}: -")
    by["baselines_degrade"].verdict, by["baselines_degrade"].value = _verdict(_all(oks)), "; ".join(vals)
    r = _ratio(p)
    c = by["proposed_maintains"]
    c.verdict, c.value = _verdict(None if r is None else r <= DEGRADED), "-" if r is None else f"{r:.2f}x"
    ok, vals = beats(roles.ftc_rivals, EFFORT, REASONABLE)
    c = by["reasonable_effort"]
    c.verdict, c.value = _verdict(ok), "; ".join(vals)
    c = by["velocity_no_chattering"]
    acc, chat = p.get("velocity_relative_rmse"), p.get("velocity_tv_ratio")
    c.verdict = _verdict(None if acc is None or chat is None else acc <= VELOCITY_ACCURACY and chat <= CHATTER_RATIO)
    c.value = "-" if acc is None or chat is None else f"RMSE {100 * acc:.1f} % of the RMS velocity; TV ratio {chat:.2f}"
    c = by["residuals_cross"]
    d, fa = p.get("detection_delay"), p.get("false_alarms")
    c.verdict = _verdict(None if fa is None else d is not None and d <= PROMPT and fa == 0)
    c.value = f"delay {'-' if d is None else f'{1e3 * d:.0f} ms'}, false alarms {fa}"
    return out


# -- a campaign: paired over the draws ---------------------------------------------------------
def _interval_verdict(ci: list[float] | None) -> str:
    if ci is None:
        return UNTESTED
    return HOLDS if ci[0] > 0.5 else FAILS if ci[1] < 0.5 else UNDECIDED


def _pairs(rows: list[dict[str, Any]], a: str, b: str, ran: tuple[str, ...]) -> list[tuple[dict, dict]]:
    """(row of a, row of b) per episode both have a row for, both ran."""
    ra = {r["episode"]: r for r in rows if r["controller"] == a}
    rb = {r["episode"]: r for r in rows if r["controller"] == b}
    return [(ra[e], rb[e]) for e in sorted(set(ra) & set(rb)) if ra[e]["status"] in ran and rb[e]["status"] in ran]


def win_rate(
    rows: list[dict[str, Any]], a: str, b: str, key: str, ran: tuple[str, ...], factor: float = 0.0
) -> dict[str, Any]:
    """Paired win rate of controller a over b on metric ``key`` (lower wins; factor > 0: a wins at or
    below factor x b's) over the campaign's draws."""
    wins = losses = ties = 0
    for x, y in _pairs(rows, a, b, ran):
        ok_x, ok_y = x["status"] == "ok", y["status"] == "ok"
        if ok_x != ok_y:
            wins, losses = wins + ok_x, losses + ok_y
            continue
        vx, vy = x.get(key), y.get(key)
        if not ok_x or vx is None or vy is None or not (math.isfinite(vx) and math.isfinite(vy)):
            ties += 1
        elif factor:
            wins, losses = wins + (vx <= factor * vy), losses + (vx > factor * vy)
        elif vx == vy:
            ties += 1
        elif vx < vy:
            wins += 1
        else:
            losses += 1
    n = wins + losses
    return {
        "wins": wins,
        "losses": losses,
        "ties": ties,
        "n": n,
        "rate": wins / n if n else None,
        "ci95": wilson(wins, n),
    }


def win_rates(
    rows: list[dict[str, Any]], controllers: list[str], ran: tuple[str, ...], keys: tuple[str, ...] = CRITERIA
) -> dict[str, dict[str, dict[str, Any]]]:
    """{A: {B: {metric: win_rate}}} for every ordered pair of distinct controllers A, B."""
    return {a: {b: {k: win_rate(rows, a, b, k, ran) for k in keys} for b in controllers if b != a} for a in controllers}


def _share(rows: list[dict[str, Any]], c: str, ran: tuple[str, ...], test: Callable[[dict], bool | None]) -> dict:
    vals = [test(r) for r in rows if r["controller"] == c and r["status"] in ran]
    vals = [v for v in vals if v is not None]
    k, n = sum(vals), len(vals)
    return {"k": k, "n": n, "rate": k / n if n else None, "ci95": wilson(k, n)}


def _fmt_share(name: str, s: dict[str, Any]) -> str:
    if not s["n"]:
        return f"{name}: -"
    lo, hi = s["ci95"]
    return f"{name} {100 * s['rate']:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}] of {s['n']}"


def _combine(verdicts: list[str]) -> str:
    if not verdicts or UNTESTED in verdicts:
        return UNTESTED
    if FAILS in verdicts:
        return FAILS
    return UNDECIDED if UNDECIDED in verdicts else HOLDS


def campaign_claims(
    rows: list[dict[str, Any]], ran: tuple[str, ...], roles: Roles | None = None, basis: str = ""
) -> list[Claim]:
    """The claims tested over a campaign's rows (one per controller and episode) -- over the episodes
    with an actuator fault (the paper's claims are about one): none, and every claim is not tested.
    ``roles``: who is compared (the campaign's ``[claims]``; default the paper's)."""
    roles = roles or PAPER
    proposed = roles.proposed
    rows = [r for r in rows if r.get("fault_type") is not None]
    out = _claim_texts(roles)
    for c in out:
        c.basis = basis
    by = {c.key: c for c in out}
    have = {r["controller"] for r in rows}
    if proposed not in have:
        return out

    def paired(key: str, others: tuple[str, ...], metrics: tuple[str, ...], factor: float = 0.0) -> None:
        verdicts, vals, det = [], [], {}
        for o in others:
            if o not in have:
                verdicts.append(UNTESTED)
                continue
            for k in metrics:
                w = win_rate(rows, proposed, o, k, ran, factor)
                det[f"{o}/{k}"] = w
                verdicts.append(_interval_verdict(w["ci95"]))
                if w["n"]:
                    vals.append(
                        f"{k} vs {o}: {100 * w['rate']:.0f} % [{100 * w['ci95'][0]:.0f}, {100 * w['ci95'][1]:.0f}]"
                    )
        c = by[key]
        c.verdict, c.value, c.details = _combine(verdicts), "; ".join(vals), det
        c.test += " -- paired win rate over the draws"

    paired("lowest_criteria_vs_ftc", roles.ftc_rivals, CRITERIA)
    paired("lowest_criteria_vs_baselines", roles.baselines, CRITERIA)
    paired("reasonable_effort", roles.ftc_rivals, EFFORT, REASONABLE)

    def shares(key: str, ctrls: tuple[str, ...], test: Callable[[dict], bool | None]) -> None:
        verdicts, vals, det = [], [], {}
        for name in ctrls:
            if name not in have:
                verdicts.append(UNTESTED)
                continue
            s = det[name] = _share(rows, name, ran, test)
            verdicts.append(_interval_verdict(s["ci95"]))
            vals.append(_fmt_share(name, s))
        c = by[key]
        c.verdict, c.value, c.details = _combine(verdicts), "; ".join(vals), det
        c.test += " -- share of the episodes"

    def ratio_above(r: dict) -> bool | None:  # an episode that did not end ok has declined
        x = _ratio(r)
        return True if r["status"] != "ok" else None if x is None else x > DEGRADED

    def ratio_within(r: dict) -> bool | None:
        x = _ratio(r)
        return False if r["status"] != "ok" else None if x is None else x <= DEGRADED

    def accurate(r: dict) -> bool | None:
        acc, chat = r.get("velocity_relative_rmse"), r.get("velocity_tv_ratio")
        return None if acc is None or chat is None else acc <= VELOCITY_ACCURACY and chat <= CHATTER_RATIO

    def prompt(r: dict) -> bool | None:
        d = r.get("detection_delay")
        return r.get("false_alarms") == 0 and d is not None and d <= PROMPT

    shares("baselines_degrade", roles.baselines, ratio_above)
    shares("proposed_maintains", (proposed,), ratio_within)
    shares("velocity_no_chattering", (proposed,), accurate)
    shares("residuals_cross", (proposed,), prompt)
    return out


# -- markdown ----------------------------------------------------------------------------------
def claims_markdown(claims: list[Claim], heading: str = "## The paper's claims, measured") -> list[str]:
    """A markdown table of the claims (lines)."""
    out = [heading, ""]
    basis = next((c.basis for c in claims if c.basis), "")
    if basis:
        out += [f"Comparison basis: {basis}.", ""]
    out += [
        "| claim (the paper) | where | test | could fail because | measured | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for c in claims:
        verdict = f"**{c.verdict}**" if c.verdict == FAILS else c.verdict
        cells = (c.claim, c.source, c.test, c.either_way or "-", c.value or "-", verdict)
        out.append("| " + " | ".join(str(x).replace("|", "\\|") for x in cells) + " |")  # |tau| inside a cell
    return out


def win_rate_markdown(
    rates: dict[str, dict[str, dict[str, Any]]], rows_of: tuple[str, ...], keys: tuple[str, ...] = CRITERIA
) -> list[str]:
    """The paired win-rate tables (one per metric) of the controllers ``rows_of`` against every other (lines)."""
    rows_of = tuple(a for a in rows_of if a in rates)
    cols = [b for b in rates if any(b in rates[a] for a in rows_of)]
    out: list[str] = []
    for key in keys:
        out += ["", f"**{key}**: share of the draws on which the row's controller is lower than the column's "
                "(95 % interval; an episode not `ok` loses to one that is)", ""]  # fmt: skip
        out.append("| | " + " | ".join(f"`{b}`" for b in cols) + " |")
        out.append("|---|" + "|".join("---:" for _ in cols) + "|")
        for a in rows_of:
            cells = []
            for b in cols:
                w = rates[a].get(b, {}).get(key)
                if w is None or not w["n"]:
                    cells.append("-")
                else:
                    lo, hi = w["ci95"]
                    cells.append(f"{100 * w['rate']:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]")
            out.append(f"| `{a}` | " + " | ".join(cells) + " |")
    return out
