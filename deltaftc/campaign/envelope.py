"""The fault-tolerance envelope: per controller, the largest fault magnitude (and, for an incipient
fault, the fastest growth rate) under which an episode still meets the success criterion.

    plan = plan_envelope("paper", controllers=["ftc_hinf", "hinf"])   # validates everything
    doc = run_envelope(plan, workers=2)                                # -> envelope.json's document

Its tables: `deltaftc.campaign.envelope_report.envelope_markdown(doc)`; its figure:
`deltaftc.campaign.envelope_plot.plot_envelope(doc, path)`; the command: `deltaftc envelope`.

What is searched.  One *cell* per controller x fault family x channel x onset (x sign for a bias):

* ``bias``: delta_tau_c = beta b on channel c; |b| is searched in [0, saturation] N, for b > 0 and
  b < 0 separately (``sign`` +1 / -1 in the cells);
* ``loe`` (loss of effectiveness): applied_c = (1 - beta k) tau_c, k searched in [0, 1];
* ``expression``: the scenario's expression fault (the paper's eq 48) times a scale factor, as the
  campaign's "expression" draw writes it (`deltaftc.campaign.draws.scaled_expressions`), the scale
  searched in [0, `EXPRESSION_MAX_SCALE`]; its channel is "all" (0: every component, as in the
  scenario), or with ``channels`` given one component alone (the others zero).

Every fault of the magnitude search grows with the same rate nu (default: the scenario's first actuator
fault's, 30 1/s in the paper's scenario; ``inf``: abrupt).  Where that scenario fault is incipient
(finite nu), a *growth* cell per controller x channel x onset of its family searches the fastest nu in
[`NU_MIN`, `NU_MAX`] 1/s, and abrupt, that still succeeds, at the fault's own magnitude (the eq 48
expression at scale 1; a bias or loss of effectiveness at its value).

Success is `deltaftc.campaign.summary.is_success` with the bounds of a campaign spec's [success]
(`DEFAULT_SUCCESS`, rms_error_after_fault <= 2 mm, the paper campaign's, by default): status ok and
every bounded metric within its bound.

How.  Success is *assumed monotone* in the searched quantity (a stronger or faster fault never helps).
Each cell first scans ``scan`` evenly spaced values up to the top of its range (decades for nu, then
abrupt) beside the mildest one (magnitude 0: the fault-free episode, one per controller and onset,
shared by all families; nu = `NU_MIN`), which gives the bracket [last success, first failure]; a
success *above* the first failure is reported (``non_monotone_at``), the bracket kept at the first
failure (the envelope is the magnitude below which everything scanned succeeded).  Then ``steps``
bisections halve the bracket (geometric means for nu); its lower end succeeded, its upper end failed,
both as episodes of this search.  A cell that fails already at the mildest value has status
``fails_at_mildest``; one that succeeds at the top of its range ``beyond_range`` (no upper end).
All cells of a round run as one batch of episodes on the campaign's local worker processes
(`deltaftc.campaign.executors.run_local`, one payload of `deltaftc.campaign.worker` per episode),
so a cell costs at most 1 + scan + steps episodes and the run `max_episodes` in 1 + steps rounds:
its time is known before it starts.  Every episode runs the scenario's noise seed (or ``seed``), so
the search is deterministic and independent of the number of workers; identical episodes run once.
"""

from __future__ import annotations

import copy
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from deltaftc.campaign.draws import scaled_expressions
from deltaftc.campaign.executors import run_local
from deltaftc.campaign.spec import DEFAULT_SUCCESS, TIMEOUT_FLOOR_S, TIMEOUT_PER_S, json_default, load_campaign
from deltaftc.campaign.summary import is_success
from deltaftc.campaign.worker import fail_row, run_task
from deltaftc.errors import ConfigError
from deltaftc.resources import DEFAULT_SCENARIO
from deltaftc.scenario.scenario import Scenario, load_scenario
from deltaftc.sim.fault_kinds import FAULT_KINDS

# family (the kind's `FaultKind.family`: "loe" for loss_of_effectiveness) -> the fault kind it searches
FAULT_TYPE = {FAULT_KINDS[n].family: n for n in ("bias", "loss_of_effectiveness", "expression")}
FAMILIES = tuple(FAULT_TYPE)
# the searched quantity's unit: a kind's magnitude key's; the expression's scale factor; the growth rate's
UNITS = {
    **{f: p.unit for f, n in FAULT_TYPE.items() if (p := FAULT_KINDS[n].magnitude_param) is not None},
    "expression": "x eq",
    "nu": "1/s",
}
_LOE = FAULT_KINDS[FAULT_TYPE["loe"]].magnitude_param  # k, searched over its whole range
assert _LOE is not None
EXPRESSION_MAX_SCALE = 6.0  # top of the expression scale's range
NU_MIN, NU_MAX = 1.0, 1000.0  # 1/s: the growth search's range (then abrupt)
DEFAULT_ONSETS = (1.0, 1.5, 2.0)  # s
DEFAULT_SCAN, DEFAULT_STEPS = 4, 3
FORMAT = 1


@dataclass(frozen=True)
class Cell:
    """One search: ``quantity`` "magnitude" (of ``family``'s fault at growth rate ``nu``) or "nu" (the
    growth rate at magnitude ``at``) for one controller, channel (0: every expression component)
    and onset; ``sign`` is a bias's (+1 / -1), 1 otherwise."""

    controller: str
    family: str
    quantity: str
    channel: int
    onset: float
    sign: int = 1
    nu: float = math.inf
    at: float | None = None  # the growth cell's magnitude

    @property
    def key(self) -> str:
        s = {1: "+", -1: "-"}[self.sign] if self.family == "bias" else ""
        ch = "all" if self.channel == 0 else f"ch{self.channel}"
        return f"{self.controller}/{self.family}{s}/{self.quantity}/{ch}/T{self.onset:g}"

    def scan_values(self, top: float, scan: int) -> list[float]:
        """The mildest value, then the scanned ones, mildest to strongest."""
        if self.quantity == "nu":
            dec = round(math.log10(NU_MAX / NU_MIN))
            return [NU_MIN * 10.0**i for i in range(dec + 1)] + [math.inf]
        return [0.0] + [top * (i + 1) / scan for i in range(scan)]


@dataclass
class Search:
    """A cell's state: its evaluated values -> success, and its bracket."""

    cell: Cell
    top: float
    points: dict[float, bool] = field(default_factory=dict)
    rows: dict[float, dict[str, Any]] = field(default_factory=dict)
    lo: float | None = None
    hi: float | None = None
    status: str = "pending"
    non_monotone_at: list[float] = field(default_factory=list)

    def settle_scan(self, values: list[float]) -> None:
        """The bracket from the scan: [last success before the first failure, first failure]."""
        ok = [self.points[v] for v in values]
        if not ok[0]:
            self.status, self.lo, self.hi = "fails_at_mildest", None, values[0]
            self.non_monotone_at = [v for v, s in zip(values[1:], ok[1:], strict=True) if s]
            return
        j = next((i for i, s in enumerate(ok) if not s), None)
        if j is None:
            self.status, self.lo, self.hi = "beyond_range", values[-1], None
            return
        self.status, self.lo, self.hi = "bracketed", values[j - 1], values[j]
        self.non_monotone_at = [v for v, s in zip(values[j + 1 :], ok[j + 1 :], strict=True) if s]

    def midpoint(self) -> float | None:
        """The next value to evaluate, or None when the bracket cannot be halved."""
        if self.status != "bracketed" or self.lo is None or self.hi is None or math.isinf(self.hi):
            return None
        if self.cell.quantity == "nu":
            return math.sqrt(self.lo * self.hi)
        return 0.5 * (self.lo + self.hi)

    def update(self, v: float) -> None:
        if self.points[v]:
            self.lo = v
        else:
            self.hi = v


@dataclass
class EnvelopePlan:
    """A validated envelope search: the scenario, its cells and settings (`plan_envelope`)."""

    scenario: Scenario
    base: dict[str, Any]  # the scenario's raw dict, trajectory resolved, without actuator faults
    controllers: tuple[str, ...]
    families: tuple[str, ...]
    channels: dict[str, tuple[int, ...]]
    onsets: tuple[float, ...]
    nu: float
    success: dict[str, float]
    success_source: str
    seed: int
    duration: float
    scan: int
    steps: int
    template: dict[str, Any] | None
    growth: dict[str, Any] | None  # {"family", "at", "channels"} or None
    cells: list[Cell]
    tops: dict[str, float]

    @property
    def max_episodes(self) -> int:
        """The most episodes the search runs (before identical ones are merged)."""
        zero = len(self.controllers) * len(self.onsets)  # magnitude 0, shared
        return zero + sum(
            len(c.scan_values(1.0, self.scan)) - (c.quantity == "magnitude") + self.steps for c in self.cells
        )

    @property
    def rounds(self) -> int:
        return 1 + self.steps


def _fault(plan: EnvelopePlan, cell: Cell, value: float) -> dict[str, Any]:
    """The [[faults.actuator]] table of ``cell`` at ``value`` (magnitude, or nu for a growth cell);
    magnitude 0 is the shared fault-free episode (a zero bias on channel 1 at the onset)."""
    mag, nu = (cell.at, value) if cell.quantity == "nu" else (value, cell.nu)
    assert mag is not None
    nu_t: float | str = "inf" if math.isinf(nu) else float(nu)
    if mag == 0.0:
        return {"type": "bias", "channel": 1, "value": 0.0, "onset": cell.onset, "nu": nu_t, "label": "none"}
    kind = FAULT_KINDS[FAULT_TYPE[cell.family]]
    fd: dict[str, Any] = {"type": kind.name, "onset": cell.onset, "nu": nu_t}
    if kind.magnitude is not None:  # bias (signed), loss of effectiveness
        fd.update({"channel": cell.channel, kind.magnitude: cell.sign * float(mag), "label": kind.name})
    else:
        assert plan.template is not None
        exprs = list(plan.template["expr"])
        if cell.channel:
            exprs = [e if i == cell.channel - 1 else "0" for i, e in enumerate(exprs)]
        fd["expr"] = scaled_expressions(exprs, float(mag))
        fd["label"] = f"{plan.template.get('label', 'expression')} x{mag:.3g}"
    return fd


def _parse_list(text: str | Sequence[Any] | None, what: str, conv: Callable[[str], Any]) -> list[Any] | None:
    if text is None:
        return None
    items = [s.strip() for s in text.split(",")] if isinstance(text, str) else [str(x) for x in text]
    try:
        out = [conv(s) for s in items if s]
    except ValueError:
        raise ConfigError(f"{what}: expected a comma-separated list, got {text!r}") from None
    if not out:
        raise ConfigError(f"{what}: expected a comma-separated list, got {text!r}")
    return out


def _family(name: str) -> str:
    n = FAULT_KINDS[name].family if name in FAULT_KINDS else name
    if n not in FAMILIES:
        raise ConfigError(f"--fault: unknown fault family {name!r} (expected one of {', '.join(FAMILIES)})")
    return n


def plan_envelope(
    scenario: str | Path | None = None,
    *,
    controllers: Sequence[str] | str | None = None,
    faults: Sequence[str] | str | None = None,
    channel: int | None = None,
    onsets: Sequence[float] | str | None = None,
    nu: float | str | None = None,
    spec: str | Path | None = None,
    seed: int | None = None,
    duration: float | None = None,
    scan: int = DEFAULT_SCAN,
    steps: int = DEFAULT_STEPS,
    growth: bool = True,
) -> EnvelopePlan:
    """Validate an envelope search; ConfigError naming the option on any bad input."""
    sc = load_scenario(scenario if scenario is not None else DEFAULT_SCENARIO)
    names = _parse_list(controllers, "--controllers", str)
    names = names if names is not None else [c.name for c in sc.controllers]
    if len(set(names)) != len(names):
        raise ConfigError(f"--controllers: a controller is named twice in {names!r}")
    sc = sc.with_controllers(names)
    fams = tuple(dict.fromkeys(_family(f) for f in (_parse_list(faults, "--fault", str) or list(FAMILIES))))
    if channel is not None and channel not in (1, 2, 3):
        raise ConfigError(f"--channel must be 1, 2 or 3, got {channel}")
    if duration is not None:
        if not (sc.dt_control < duration <= sc.duration):
            raise ConfigError(f"--duration must be in ({sc.dt_control:g}, {sc.duration:g}] s, got {duration!r}")
        sc_dur = float(duration)
    else:
        sc_dur = sc.duration
    ons = tuple(float(x) for x in (_parse_list(onsets, "--onsets", float) or DEFAULT_ONSETS))
    for t in ons:
        if not (0.0 < t < sc_dur):
            raise ConfigError(f"--onsets: an onset must lie inside the episode (0, {sc_dur:g}) s, got {t:g}")
    ons = tuple(sorted(set(ons)))
    first = (sc.raw.get("faults", {}).get("actuator") or [None])[0]
    template = next((f for f in sc.raw.get("faults", {}).get("actuator", []) if f.get("type") == "expression"), None)
    if "expression" in fams and template is None:
        raise ConfigError(
            f"--fault expression: scenario {sc.source} has no expression actuator fault to scale "
            '([[faults.actuator]] type = "expression")'
        )
    if nu is None:
        nu_v = sc.faults.actuator[0].nu if sc.faults.actuator else math.inf
    else:
        try:
            nu_v = math.inf if str(nu) == "inf" else float(nu)
        except ValueError:
            nu_v = -1.0
        if not nu_v > 0:
            raise ConfigError(f'--nu must be a growth rate > 0 in 1/s or "inf" (abrupt), got {nu!r}')
    if not (isinstance(scan, int) and 1 <= scan <= 20):
        raise ConfigError(f"--scan must be an integer in [1, 20], got {scan!r}")
    if not (isinstance(steps, int) and 0 <= steps <= 20):
        raise ConfigError(f"--steps must be an integer in [0, 20], got {steps!r}")
    if seed is not None and seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {seed}")
    if spec is not None:
        cs = load_campaign(spec)
        success, source = dict(cs.success), f"[success] of {cs.source}"
    else:
        success, source = (
            dict(DEFAULT_SUCCESS),
            "deltaftc.campaign.spec.DEFAULT_SUCCESS (scenarios/campaign_paper.toml)",
        )

    chans = {f: ((channel,) if channel is not None else ((0,) if f == "expression" else (1, 2, 3))) for f in fams}
    tops = {"bias": float(sc.saturation), "loe": _LOE.hi, "expression": EXPRESSION_MAX_SCALE, "nu": NU_MAX}
    g = None
    if growth and first is not None and first.get("nu", "inf") != "inf":
        kind = FAULT_KINDS[first["type"]]
        fam = kind.family if kind.name in FAULT_TYPE.values() else None
        if fam in fams:
            at = 1.0 if kind.magnitude is None else abs(float(first[kind.magnitude]))  # the expression at scale 1
            sign = 1 if fam != "bias" or float(first[kind.magnitude]) >= 0 else -1
            g = {"family": fam, "at": at, "sign": sign, "channels": chans[fam]}
    cells: list[Cell] = []
    for c in names:
        for fam in fams:
            for ch in chans[fam]:
                for t in ons:
                    for s in (1, -1) if fam == "bias" else (1,):
                        cells.append(Cell(c, fam, "magnitude", ch, t, s, nu_v))
        if g is not None:
            for ch in g["channels"]:
                for t in ons:
                    cells.append(Cell(c, g["family"], "nu", ch, t, g["sign"], at=g["at"]))

    base = copy.deepcopy(sc.raw)
    if base.get("trajectory", {}).get("mode", "points") != "points":  # resolved once, as a campaign does
        base["trajectory"] = {"mode": "points", "times": sc.traj_times.tolist(), "points": sc.traj_points.tolist()}
    base.setdefault("faults", {})["actuator"] = []
    base["scenario"]["seed"] = int(seed) if seed is not None else sc.seed
    plan = EnvelopePlan(
        scenario=sc,
        base=base,
        controllers=tuple(names),
        families=fams,
        channels=chans,
        onsets=ons,
        nu=nu_v,
        success=success,
        success_source=source,
        seed=base["scenario"]["seed"],
        duration=sc_dur,
        scan=scan,
        steps=steps,
        template=copy.deepcopy(template),
        growth=g,
        cells=cells,
        tops=tops,
    )
    # every kind of fault this search writes is valid for the scenario (checked here, not in a worker)
    from deltaftc.scenario.scenario import parse_scenario

    for cell in {(c.family, c.quantity, c.channel): c for c in cells}.values():
        raw = copy.deepcopy(base)
        raw["faults"]["actuator"] = [
            _fault(plan, cell, 0.5 * tops[cell.quantity if cell.quantity == "nu" else cell.family])
        ]
        parse_scenario({**raw, "trajectory": _ends(raw["trajectory"])}, sc.source)
    return plan


def _ends(tr: dict[str, Any]) -> dict[str, Any]:
    """A points trajectory cut to its end points (a cheap validation of the rest of a scenario)."""
    if tr.get("mode", "points") == "points" and len(tr.get("times", [])) > 2:
        return {**tr, "times": [tr["times"][0], tr["times"][-1]], "points": [tr["points"][0], tr["points"][-1]]}
    return tr


def _run_episodes(
    plan: EnvelopePlan,
    jobs: list[tuple[str, dict[str, Any]]],
    workers: int,
    batch: int,
    progress: Callable[[int], None] | None = None,
) -> list[dict[str, Any]]:
    """Run (controller, fault table) episodes; returns their results rows, in order.  The controllers
    of one fault share a payload (its scenario is parsed once).  ``workers`` 0 runs them in this
    process (tests), otherwise on local worker processes."""
    from deltaftc.campaign.worker import batch_tasks

    groups: dict[str, tuple[dict[str, Any], list[str]]] = {}
    for ctrl, fd in jobs:
        groups.setdefault(json.dumps(fd, sort_keys=True, default=json_default), (fd, []))[1].append(ctrl)
    payloads = []
    for i, (fd, ctrls) in enumerate(groups.values()):
        raw = copy.deepcopy(plan.base)
        raw["faults"]["actuator"] = [fd]
        payloads.append(
            {
                "index": i,
                "campaign": "envelope",
                "source": f"{plan.scenario.source} (envelope, {fd.get('label')} at T_f = {fd['onset']:g} s)",
                "scenario": raw,
                "controllers": ctrls,
                "duration": plan.duration,
                "columns": {},
            }
        )
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    keys = list(groups)

    def take(msg: dict[str, Any]) -> None:
        for m in msg.get("results", [msg]):
            for row in m["rows"]:
                rows[(keys[m["index"]], row["controller"])] = row
            if progress is not None:
                progress(len(m["rows"]))

    tasks = batch_tasks(payloads, batch, max(1, workers))
    if workers == 0:
        for t in tasks:
            take(run_task(t))
    else:
        per = max(len(c) for _, c in groups.values()) if groups else 1
        timeout = max(TIMEOUT_FLOOR_S, TIMEOUT_PER_S * plan.duration * per)

        def crashed(task: dict[str, Any], reason: str, attempts: int) -> None:
            for p in task.get("batch", [task]):
                for c in p["controllers"]:
                    rows[(keys[p["index"]], c)] = fail_row(c, "crashed", reason)

        run_local(tasks, workers, 2, timeout, lambda task, msg, n: take(msg), crashed)
    return [rows[(json.dumps(fd, sort_keys=True, default=json_default), c)] for c, fd in jobs]


def _metrics(row: dict[str, Any], bounds: dict[str, float]) -> dict[str, Any]:
    """What a point keeps of its row: status, the bounded metrics, success."""
    out = {"status": row.get("status"), **{k: row.get(k) for k in bounds}, "success": is_success(row, bounds)}
    if row.get("status") != "ok":
        out["reason"] = row.get("reason")
    return out


def run_envelope(
    plan: EnvelopePlan, workers: int = 1, batch: int = 1, log: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Run the search of ``plan``; returns envelope.json's document (`envelope_doc`)."""
    t0 = time.perf_counter()
    load0 = _loadavg()
    searches = [Search(c, plan.tops["nu" if c.quantity == "nu" else c.family]) for c in plan.cells]
    cache: dict[tuple[str, str], dict[str, Any]] = {}
    ran = {"requested": 0, "run": 0}
    rounds: list[dict[str, Any]] = []

    def evaluate(wanted: list[tuple[Search, float]], name: str) -> None:
        keyed = []
        for s, v in wanted:
            fd = _fault(plan, s.cell, v)
            keyed.append((s, v, (s.cell.controller, json.dumps(fd, sort_keys=True, default=json_default)), fd))
        new = {k: (k[0], fd) for _, _, k, fd in keyed if k not in cache}
        r0 = time.perf_counter()
        with tqdm(
            total=len(new), unit="ep", desc=f"  {name}", disable=log is None, file=sys.stderr, leave=False,
            mininterval=0.5 if sys.stderr.isatty() else 15.0, dynamic_ncols=True,
        ) as bar:  # fmt: skip
            results = _run_episodes(plan, list(new.values()), workers, batch, bar.update) if new else []
        for k, row in zip(new, results, strict=True):
            cache[k] = _metrics(row, plan.success)
        for s, v, k, _ in keyed:
            s.points[v] = bool(cache[k]["success"])
            s.rows[v] = cache[k]
        ran["requested"] += len(keyed)
        ran["run"] += len(new)
        dt = time.perf_counter() - r0
        rounds.append({"round": name, "episodes": len(new), "wall_time_s": round(dt, 3)})
        if log is not None:
            rate = f", {dt / len(new):.2f} s per episode" if new else ""
            left = ""
            if new and remaining():
                left = f"; at most {remaining()} episodes left, ~{remaining() * dt / len(new):.0f} s at this rate"
            log(f"  {name}: {len(new)} episodes in {dt:.1f} s{rate} (total {time.perf_counter() - t0:.0f} s{left})")

    done_steps = [0]

    def remaining() -> int:
        """The most episodes the remaining bisection rounds run."""
        if not done_steps[0] and not any(s.status != "pending" for s in searches):
            return len(searches) * plan.steps
        return sum(s.midpoint() is not None for s in searches) * (plan.steps - done_steps[0])

    scans = {id(s): s.cell.scan_values(s.top, plan.scan) for s in searches}
    evaluate([(s, v) for s in searches for v in scans[id(s)]], f"round 1/{plan.rounds} (scan)")
    for s in searches:
        s.settle_scan(scans[id(s)])
    for k in range(plan.steps):
        wanted = [(s, m) for s in searches if (m := s.midpoint()) is not None]
        if not wanted:
            break
        done_steps[0] = k + 1  # (the log's estimate counts this round as done)
        evaluate(wanted, f"round {k + 2}/{plan.rounds} (bisection)")
        for s, m in wanted:
            s.update(m)
    doc = envelope_doc(plan, searches, ran, rounds, time.perf_counter() - t0, workers, batch)
    doc["load_average"] = {"start": load0, "end": _loadavg()}  # the machine's 1-min load (a shared machine is slower)
    return doc


def _loadavg() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:  # pragma: no cover - not available
        return None


def _num(x: float | None) -> float | str | None:
    return None if x is None else ("inf" if math.isinf(x) else float(x))


def envelope_doc(
    plan: EnvelopePlan,
    searches: list[Search],
    ran: dict[str, int],
    rounds: list[dict[str, Any]],
    wall: float,
    workers: int,
    batch: int,
) -> dict[str, Any]:
    """envelope.json: the criterion, the grid, per cell its bracket and points, episode counts, times."""
    cells = []
    for s in searches:
        c = s.cell
        cells.append(
            {
                "controller": c.controller,
                "family": c.family,
                "quantity": c.quantity,
                "unit": UNITS["nu" if c.quantity == "nu" else c.family],
                "channel": c.channel or "all",
                "onset": c.onset,
                "sign": c.sign if c.family == "bias" else None,
                "nu": _num(c.nu) if c.quantity == "magnitude" else None,
                "at_magnitude": c.at,
                "status": s.status,
                "largest_success": _num(s.lo),
                "smallest_failure": _num(s.hi),
                "non_monotone_at": [_num(v) for v in s.non_monotone_at],
                "episodes": len(s.points),
                "points": [{"value": _num(v), **s.rows[v]} for v in sorted(s.points)],
            }
        )
    return {
        "format": FORMAT,
        "scenario": plan.scenario.name,
        "scenario_source": _shown(plan.scenario.source),
        "controllers": list(plan.controllers),
        "seed": plan.seed,
        "duration_s": plan.duration,
        "criterion": {
            "bounds": plan.success,
            "rule": "status ok and every bounded metric <= its bound (deltaftc.campaign.summary.is_success)",
            "source": plan.success_source,
        },
        "grid": {
            "families": list(plan.families),
            "channels": {f: ["all" if c == 0 else c for c in chs] for f, chs in plan.channels.items()},
            "onsets_s": list(plan.onsets),
            "nu": _num(plan.nu),
            "ranges": {
                "bias": [0.0, plan.tops["bias"]],
                "loe": [_LOE.lo, _LOE.hi],
                "expression": [0.0, plan.tops["expression"]],
                "nu": [NU_MIN, NU_MAX, "inf"],
            },
            "scan": plan.scan,
            "steps": plan.steps,
            "growth": None
            if plan.growth is None
            else {**plan.growth, "channels": ["all" if c == 0 else c for c in plan.growth["channels"]]},
        },
        "method": (
            "success assumed monotone in the searched quantity; per cell a scan of `scan` values up to the top "
            "of the range beside the mildest (magnitude 0 / nu min), bracket [last success, first failure], then "
            "`steps` bisections (geometric for nu); a success above the first failure is listed in non_monotone_at"
        ),
        "cells": cells,
        "episodes": {"requested": ran["requested"], "run": ran["run"], "max": plan.max_episodes},
        "rounds": rounds,
        "workers": workers,
        "batch": batch,
        "wall_time_s": round(wall, 3),
    }


def default_out(plan: EnvelopePlan) -> Path:
    """out/envelope-<scenario name>."""
    import re

    return Path("out") / ("envelope-" + (re.sub(r"[^A-Za-z0-9_-]+", "_", plan.scenario.name).strip("_") or "scenario"))


__all__ = [
    "FAMILIES",
    "Cell",
    "EnvelopePlan",
    "plan_envelope",
    "run_envelope",
    "default_out",
]


def _shown(source: Any) -> Any:
    """A built-in scenario's file as ``scenarios/NAME.toml`` (not this machine's path); others as given."""
    from deltaftc.resources import SCENARIO_DIR

    try:
        return f"scenarios/{Path(source).resolve().relative_to(Path(SCENARIO_DIR).resolve()).as_posix()}"
    except (TypeError, ValueError):
        return source
