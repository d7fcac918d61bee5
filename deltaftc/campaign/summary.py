"""A campaign's summary: per controller (and per fault type) the success rate, the criteria
quantiles, detection and isolation rates; as a dict (``summary.json``) and as Markdown."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from deltaftc.analysis.claims import (
    UNTESTED,
    Claim,
    campaign_claims,
    claims_markdown,
    comparison_basis,
    win_rate_markdown,
    win_rates,
)
from deltaftc.analysis.timeline import is_ftc
from deltaftc.campaign.scorecard import diagnosis_scorecard, mdf_summary, scorecard_markdown
from deltaftc.campaign.spec import CampaignSpec
from deltaftc.errors import DeltaFTCError

STATUSES = ("ok", "diverged", "error", "crashed", "unrecoverable")
RAN = ("ok", "diverged", "unrecoverable")  # the episodes that ran (an error or crash did not)
CRITERIA = ("ITAE", "ITASE", "IASE")
WIN_RATE_METRICS = (*CRITERIA, "rms_error_after_fault", "control_tv")  # the paired win-rate tables
LEGACY_ROWS = ("ftc_hinf", "ftc_hinf_table1", "ftc_smc", "ftc_fl")  # the rows of a summary.json without "roles"
# summary groupings: key -> (what it groups by, in words; the group of a row, None for none)
GROUPINGS: dict[str, tuple[str, Callable[[dict[str, Any]], Any]]] = {
    "by_fault_type": ("actuator fault type", lambda r: r.get("fault_type")),
    "by_fault_class": ("fault class", lambda r: r.get("fault_class")),
    "by_sensor_fault": (
        "sensor fault",
        lambda r: f"{r['sensor_fault_sensor']} {r['sensor_fault_type']}" if r.get("sensor_fault_type") else None,
    ),
    "by_fault_count": ("number of faults", lambda r: r.get("fault_count")),
    "by_fault_profile": (
        "actuator fault profile",
        lambda r: (
            None
            if r.get("fault_nu") is None
            else ("incipient (nu < 20 1/s)" if float(r["fault_nu"]) < 20 else "abrupt (nu >= 20 1/s)")
        ),
    ),
}


def is_success(row: dict[str, Any], bounds: dict[str, float]) -> bool:
    """Status ok and every bounded metric within its bound."""
    if row.get("status") != "ok":
        return False
    for k, b in bounds.items():
        v = row.get(k)
        if v is None or not (float(v) <= b):
            return False
    return True


def _q(vals: list[float], q: float) -> float | None:
    return float(np.percentile(vals, q)) if vals else None


def _stats(vals: list[float]) -> dict[str, Any]:
    return {
        "n": len(vals),
        "median": _q(vals, 50),
        "p95": _q(vals, 95),
        "mean": float(np.mean(vals)) if vals else None,
        "min": float(np.min(vals)) if vals else None,
        "max": float(np.max(vals)) if vals else None,
    }


def _rate(num: int, den: int) -> float | None:
    return num / den if den else None


def _group_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts, rates and quantiles over one group of rows (a controller, a fault type)."""
    n = len(rows)
    status = {s: sum(r["status"] == s for r in rows) for s in STATUSES}
    ran = [r for r in rows if r["status"] in RAN]
    faulty = [r for r in ran if r.get("fault_onset") is not None]
    detected = [r for r in faulty if r.get("detection_delay") is not None]
    scored = [r for r in detected if _isolation(r, "scored")]  # a detected fault that had true channels
    iso_exact = sum(_isolation(r, "exact") for r in scored)
    iso_cont = sum(_isolation(r, "contains") for r in scored)
    d: dict[str, Any] = {
        "episodes": n,
        **status,
        "success": sum(bool(r.get("success")) for r in rows),
        "success_rate": _rate(sum(bool(r.get("success")) for r in rows), n),
    }
    for k in (*CRITERIA, "rms_error_after_fault"):  # over every episode that ran: a stopped one is held
        d[k] = _stats([float(r[k]) for r in ran if r.get(k) is not None])
    d["detection_rate"] = _rate(len(detected), len(faulty))
    d["false_alarm_rate"] = _rate(sum((r.get("false_alarms") or 0) > 0 for r in ran), len(ran))
    d["isolation_exact"] = _rate(iso_exact, len(scored))
    d["isolation_contains"] = _rate(iso_cont, len(scored))
    d["detection_delay"] = _stats([float(r["detection_delay"]) for r in detected])
    d["fault_detection"] = _fault_detection(ran)
    d["scorecard"] = diagnosis_scorecard(rows, RAN)
    return d


def _isolation(row: dict[str, Any], how: str) -> bool:
    """Whether every detected actuator fault of the row with true channels is isolated ``"exact"``ly
    (`deltaftc.analysis.scorecard`: every true channel named, none below the threshold) or
    ``"contains"`` its true channels; a row without such a fault: False."""
    fs = [f for f in (row.get("faults") or []) if f.get("class") == "actuator" and f.get("true_channels")
          and f.get("detected_at") is not None]  # fmt: skip
    if how == "scored":
        return bool(fs)
    if how == "exact":
        return bool(fs) and all(bool(f.get("isolation_exact")) for f in fs)
    return bool(fs) and all(set(f["true_channels"]) <= set(f.get("isolated_channels") or []) for f in fs)


def _fault_detection(ran: list[dict[str, Any]]) -> dict[str, Any]:
    """Per fault class (actuator, sensor): of the declared faults of the episodes that ran, how
    many the diagnosis named (class, component and channel: `deltaftc.analysis.metrics`), and the delay."""
    out: dict[str, Any] = {}
    for cls in ("actuator", "sensor"):
        fs = [f for r in ran for f in (r.get("faults") or []) if f.get("class") == cls]
        if not fs:
            continue
        det = [f for f in fs if f.get("detected_at") is not None]
        out[cls] = {
            "faults": len(fs),
            "detected": len(det),
            "rate": _rate(len(det), len(fs)),
            "delay": _stats([float(f["delay"]) for f in det]),
        }
    return out


def operating_points(spec: CampaignSpec) -> dict[str, dict[str, Any]]:
    """Per controller of the campaign, its measured operating point (`deltaftc.controllers.tuning.operating_point`:
    the bandwidths controllers/tuned.toml states for the default gains) -- the claims' comparison basis."""
    from deltaftc.controllers.tuning import operating_point, protocol_params
    from deltaftc.model.robot import DeltaRobot
    from deltaftc.scenario.scenario import parse_scenario

    robot = DeltaRobot.default()
    Minv = robot.model_terms(robot.q0).Minv
    try:
        sc = parse_scenario(spec.scenario_raw, spec.scenario_path, robot).with_controllers(list(spec.controllers))
    except DeltaFTCError:
        return {}
    return {c.name: operating_point(protocol_params(c.params, Minv), Minv) for c in sc.controllers}


def summarize(rows: list[dict[str, Any]], spec: CampaignSpec) -> dict[str, Any]:
    """The summary document of a campaign's rows (with their ``success`` column)."""
    ctrls = [c for c in spec.controllers if any(r["controller"] == c for r in rows)]
    by_c = {c: [r for r in rows if r["controller"] == c] for c in ctrls}
    doc: dict[str, Any] = {
        "campaign": spec.name,
        "source": spec.source,
        "scenario": spec.scenario_path,
        "digest": spec.digest,
        "episodes": len({r["episode"] for r in rows}),
        "duration_s": spec.duration,
        "success_bounds": spec.success,
        "definitions": {
            "success": "status ok and every [success] metric <= its bound",
            "criteria": "ITAE/ITASE/IASE/rms quantiles over the episodes that ran (ok, diverged or unrecoverable); "
            "an episode that stopped itself early is scored over the whole horizon, its error held at its last value "
            "(a diverged one at the 0.6 m workspace bound)",
            "detection_rate": "detected (first true alarm after onset) / episodes that ran (ok, diverged or unrecoverable)",
            "false_alarm_rate": "episodes with a detection matching no declared fault window / episodes that ran",
            "isolation_exact": "every detected actuator fault isolated exactly (its true channels, none under the "
            "threshold: deltaftc/analysis/scorecard.py), over detected episodes whose fault reached the minimum detectable fault",
            "isolation_contains": "every detected actuator fault's true channels within those named, over the same episodes",
            "detection_delay": "s, over detected episodes",
            "fault_detection": "per fault class: declared faults the diagnosis named / faults, over episodes that ran",
        },
        "controllers": {c: _group_summary(rs) for c, rs in by_c.items()},
        "min_detectable_fault": mdf_summary(rows, RAN),
    }
    doc["scorecard"] = {c: s.pop("scorecard") for c, s in doc["controllers"].items()}
    doc["operating_points"] = operating_points(spec)
    names = [n for n in (spec.roles.proposed, *spec.roles.ftc_rivals, *spec.roles.baselines) if n in ctrls]
    basis = comparison_basis(doc["operating_points"], names)
    doc["claims"] = [dataclasses.asdict(c) for c in campaign_claims(rows, RAN, spec.roles, basis)]
    doc["win_rates"] = win_rates(rows, ctrls, RAN, WIN_RATE_METRICS)
    for key, (_, group) in GROUPINGS.items():
        values = sorted({group(r) for r in rows} - {None}, key=str)
        if values or key == "by_fault_type":
            doc[key] = {
                c: {str(v): _group_summary([r for r in rs if group(r) == v]) for v in values} for c, rs in by_c.items()
            }
    r = spec.roles  # [claims]: who the claims compare, and the win-rate tables' rows
    doc["roles"] = {"proposed": r.proposed, "ftc_rivals": list(r.ftc_rivals), "baselines": list(r.baselines),
                    "win_rate_rows": list(win_rate_rows(spec))}  # fmt: skip
    return doc


def win_rate_rows(spec: CampaignSpec) -> tuple[str, ...]:
    """The rows of the win-rate tables: the proposed controller ([claims]), the campaign's other FTC
    schemes (`is_ftc`: ftc_hinf_table1 with the paper's), then the proposed's FTC rivals."""
    roles, tables = spec.roles, spec.scenario_raw.get("controller") or {}

    def ftc(name: str) -> bool:  # by its name or its [controller.X] table's type
        t = tables.get(name)
        return is_ftc(name, t.get("type") if isinstance(t, dict) and isinstance(t.get("type"), str) else None)

    others = [c for c in spec.controllers if ftc(c) and c not in roles.ftc_rivals]
    return tuple(dict.fromkeys([roles.proposed, *others, *roles.ftc_rivals]))


def _f(v: Any, fmt: str) -> str:
    """A table cell: ``fmt`` is a format spec, or "%", "mm", "ms" for a rate, a length in m, a time in s."""
    if v is None:
        return "-"
    if fmt == "%":
        return f"{100 * v:.0f}%"
    if fmt == "mm":
        return f"{v * 1e3:.2f}"
    if fmt == "ms":
        return f"{v * 1e3:.0f}"
    return format(v, fmt)


def summary_table(doc: dict[str, Any]) -> str:
    """Markdown table: one row per controller."""
    head = [
        "controller",
        "eps",
        "success",
        "ITAE med",
        "ITAE p95",
        "ITASE med",
        "ITASE p95",
        "IASE med",
        "IASE p95",
        "RMS post med [mm]",
        "RMS post p95 [mm]",
        "detect",
        "false al.",
        "iso exact",
        "iso contains",
        "delay med [ms]",
        "delay p95 [ms]",
        "diverged",
        "error",
        "crashed",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for c, s in doc["controllers"].items():
        cells = [
            c,
            str(s["episodes"]),
            _f(s["success_rate"], "%"),
            _f(s["ITAE"]["median"], ".3e"),
            _f(s["ITAE"]["p95"], ".3e"),
            _f(s["ITASE"]["median"], ".3e"),
            _f(s["ITASE"]["p95"], ".3e"),
            _f(s["IASE"]["median"], ".3e"),
            _f(s["IASE"]["p95"], ".3e"),
            _f(s["rms_error_after_fault"]["median"], "mm"),
            _f(s["rms_error_after_fault"]["p95"], "mm"),
            _f(s["detection_rate"], "%"),
            _f(s["false_alarm_rate"], "%"),
            _f(s["isolation_exact"], "%"),
            _f(s["isolation_contains"], "%"),
            _f(s["detection_delay"]["median"], "ms"),
            _f(s["detection_delay"]["p95"], "ms"),
            str(s["diverged"]),
            str(s["error"]),
            str(s["crashed"]),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summary_markdown(doc: dict[str, Any], figures: list[Path] | None = None) -> str:
    """``summary.md``: the table, the success rate by fault type and the figures."""
    b = ", ".join(f"{k} <= {v:g}" for k, v in doc["success_bounds"].items())
    out = [
        f"# Campaign `{doc['campaign']}`",
        "",
        f"{doc['episodes']} episodes of {doc['duration_s']:g} s from `{doc['scenario']}` (spec `{doc['source']}`, "
        f"digest `{doc['digest']}`).  Success: status ok and {b}.",
        "",
        summary_table(doc),
        "",
        "Criteria quantiles over the episodes that ran (ok, diverged or unrecoverable), an episode that stopped itself early "
        "held at its last error to the horizon (a diverged one at the 0.6 m workspace bound); detection over the same episodes; "
        "isolation over detected episodes whose fault reached the minimum detectable fault.",
    ]
    for key, (what, _) in GROUPINGS.items():
        bt = doc.get(key) or {}
        types = list(next(iter(bt.values()), {}))
        if types:
            out += ["", f"## Success rate by {what}", ""]
            out.append("| controller | " + " | ".join(types) + " |")
            out.append("|---|" + "|".join("---" for _ in types) + "|")
            for c, d in bt.items():
                cells = [f"{_f(d[t]['success_rate'], '%')} ({d[t]['episodes']})" if t in d else "-" for t in types]
                out.append(f"| {c} | " + " | ".join(cells) + " |")
    for key, (what, _) in GROUPINGS.items():
        bt = doc.get(key) or {}
        types = list(next(iter(bt.values()), {}))
        if types and key in ("by_fault_type", "by_fault_profile"):
            out += ["", f"## Diagnosis by {what} (detection of detectable faults; exact isolation)", ""]
            out.append("| controller | " + " | ".join(types) + " |")
            out.append("|---|" + "|".join("---" for _ in types) + "|")
            for c, d in bt.items():
                cells = []
                for t in types:
                    sc = (d.get(t) or {}).get("scorecard")
                    cells.append("-" if sc is None else f"{_f(sc['detected']['rate'], '%')} of {sc['detected']['n']}; "
                                 f"{_f(sc['isolation_exact']['rate'], '%')} of {sc['isolation_exact']['n']}")  # fmt: skip
                out.append(f"| {c} | " + " | ".join(cells) + " |")
    classes = [k for k in ("actuator", "sensor") if any(k in s["fault_detection"] for s in doc["controllers"].values())]
    if classes:
        out += ["", "## Detection of each declared fault, by class", ""]
        head = [f"{k} {h}" for k in classes for h in ("faults", "detected", "delay med [ms]")]
        out.append("| controller | " + " | ".join(head) + " |")
        out.append("|---|" + "|".join("---" for _ in head) + "|")
        for c, s in doc["controllers"].items():
            cells = []
            for k in classes:
                fd = s["fault_detection"].get(k)
                cells += ["-", "-", "-"] if fd is None else [
                    str(fd["faults"]), _f(fd["rate"], "%"), _f(fd["delay"]["median"], "ms")
                ]  # fmt: skip
            out.append(f"| {c} | " + " | ".join(cells) + " |")
    if any(c["verdict"] != UNTESTED for c in doc.get("claims") or ()):
        out += [""] + claims_markdown([Claim(**c) for c in doc["claims"]])
        out += ["", "Paired over the draws (`deltaftc/analysis/claims.py`): a claim holds when the 95 % interval of "
                "the win rate (or of the share) lies above 50 %, does not hold when it lies below, and is undecided "
                "otherwise."]  # fmt: skip
    if doc.get("win_rates"):
        rows_of = tuple(c for c in (doc.get("roles") or {}).get("win_rate_rows", LEGACY_ROWS) if c in doc["win_rates"])
        out += ["", "## Paired win rates", ""]
        out += [f"Row over column on the same draw (plant, fault, noise), per criterion; rows: {', '.join(rows_of)}."]
        out += win_rate_markdown(doc["win_rates"], rows_of, WIN_RATE_METRICS)
    env = doc.get("envelope")
    if env:
        out += ["", "## Fault-tolerance envelope", "", f"From `{env['source']}` (`deltaftc envelope`)"
                + (f"; note: {env['note']}" if env.get("note") else "") + ".", ""]  # fmt: skip
        out += [env["markdown"].replace("### ", "#### ").rstrip()]
    out += scorecard_markdown(doc)
    if figures:
        out += ["", "## Figures", ""]
        out += [f"![{p.stem}](figures/{p.name})" for p in figures]
    return "\n".join(out) + "\n"
