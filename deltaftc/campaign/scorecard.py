"""The diagnosis scorecard of a campaign: the per-episode scorecards (`deltaftc.analysis.scorecard`)
pooled per controller, with 95 % intervals (Wilson for rates, exact Poisson for alarms per hour).

* false-alarm episodes: episodes that ran with >= 1 false alarm / episodes that ran;
* false alarms per hour of fault-free operation (each episode's ``fault_free_time``);
* detection and missed detection over the declared actuator faults that became *detectable*;
* delay from onset and from detectability, over the detected detectable faults;
* isolation exact over the detected faults with a non-empty truth; per channel precision,
  recall and F1 over every detectable fault: a channel named is a true positive when it is a
  true channel, a false positive when it is neither true nor possible (a possible channel
  named or not counts neither way), a true channel not named a false negative;
* by position in the episode (first, second, third fault): detection and exact isolation;
* time to recover, over episodes with status ok and an actuator fault;
* components named: of the detected camera (encoder) faults, the share whose first decision named the
  camera (an encoder), and the share left undecided ("encoder or camera");
* out-of-model episodes (a verdict "out of model") and episodes isolating an actuator, over the episodes that ran;
* the share of each criterion's total that comes from episodes with a false alarm.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from deltaftc.analysis.intervals import poisson_rate, wilson


def _prop(k: int, n: int) -> dict[str, Any]:
    return {"k": k, "n": n, "rate": (k / n) if n else None, "ci95": wilson(k, n)}


def _q(vals: list[float], q: float) -> float | None:
    return float(np.percentile(vals, q)) if vals else None


def _stats(vals: list[float]) -> dict[str, Any]:
    return {"n": len(vals), "median": _q(vals, 50), "p95": _q(vals, 95), "max": max(vals) if vals else None}


def diagnosis_scorecard(rows: list[dict[str, Any]], ran_statuses: tuple[str, ...]) -> dict[str, Any]:
    """The scorecard of one controller's rows (module docstring)."""
    ran = [r for r in rows if r.get("status") in ran_statuses]
    fa_eps = [r for r in ran if (r.get("false_alarms") or 0) > 0]
    hours = sum(float(r.get("fault_free_time") or 0.0) for r in ran) / 3600.0
    n_fa = sum(int(r.get("false_alarms") or 0) for r in ran)
    faults = []
    onset_groups = []  # per episode, one entry per group of faults that start together (judged together)
    for r in ran:
        act = sorted((f for f in (r.get("faults") or []) if f.get("class") == "actuator"), key=lambda f: f["onset"])
        faults += [(i, f) for i, f in enumerate(act)]
        seen: set[float] = set()
        for f in act:
            g = f.get("group_onset", f["onset"])
            if f.get("detectable_at") is None or g in seen:
                continue
            seen.add(g)
            onset_groups.append(f)
    detectable = [(i, f) for i, f in faults if f.get("detectable_at") is not None]
    det = [(i, f) for i, f in detectable if f.get("detected_at") is not None]
    iso = [(i, f) for i, f in det if f.get("isolation_exact") is not None]
    per_ch = {}
    for c in (1, 2, 3):  # per onset group: the channels its faults must / may have named
        named = [c in (f.get("isolated_channels") or []) for f in onset_groups]
        must = [c in (f.get("group_true_channels", f.get("true_channels")) or []) for f in onset_groups]
        may = [c in (f.get("group_possible_channels", f.get("possible_channels")) or []) for f in onset_groups]
        tp = sum(n and m for n, m in zip(named, must, strict=True))
        fp = sum(n and not m and not y for n, m, y in zip(named, must, may, strict=True))
        fn = sum(m and not n for n, m in zip(named, must, strict=True))
        prec = tp / (tp + fp) if tp + fp else None
        rec = tp / (tp + fn) if tp + fn else None
        f1 = 2 * prec * rec / (prec + rec) if prec and rec else (0.0 if prec == 0 or rec == 0 else None)
        per_ch[str(c)] = {"tp": tp, "fp": fp, "fn": fn, "precision": prec, "recall": rec, "f1": f1}
    by_pos = {}
    for pos in sorted({i for i, _ in detectable}):
        dd = [f for i, f in detectable if i == pos]
        dt = [f for f in dd if f.get("detected_at") is not None]
        ie = [f for f in dt if f.get("isolation_exact") is not None]
        by_pos[str(pos + 1)] = {
            "detected": _prop(len(dt), len(dd)),
            "isolation_exact": _prop(sum(bool(f["isolation_exact"]) for f in ie), len(ie)),
        }
    ok = [r for r in ran if r.get("status") == "ok"]
    share = {}
    for k in ("ITAE", "ITASE", "IASE"):
        tot = sum(float(r[k]) for r in ok if r.get(k) is not None)
        fa = sum(float(r[k]) for r in ok if r.get(k) is not None and (r.get("false_alarms") or 0) > 0)
        share[k] = fa / tot if tot > 0 else None
    sensor = [
        f
        for r in ran
        for f in (r.get("faults") or [])
        if f.get("class") == "sensor" and f.get("detected_at") is not None
    ]
    naming = {}
    for comp in ("camera", "encoder"):  # detected sensor faults of each component: named it, undecided
        mine = [f for f in sensor if f.get("component") == comp]
        naming[comp] = {
            "named": _prop(sum(f.get("named_component") == comp for f in mine), len(mine)),
            "undecided": _prop(sum(f.get("named_component") == "encoder or camera" for f in mine), len(mine)),
        }
    oom = [r for r in ran if r.get("out_of_model") is not None]
    isolating = [
        r for r in ran if len(r.get("isolated_channels") if r.get("isolated_channels") is not None else []) > 0
    ]
    recover = [float(r["time_to_recover"]) for r in ok if r.get("time_to_recover") is not None]
    not_recovered = sum(r.get("time_to_recover") is None and r.get("fault_onset") is not None for r in ok)
    return {
        "false_alarm_episodes": _prop(len(fa_eps), len(ran)),
        "false_alarms_per_hour": poisson_rate(n_fa, hours),
        "actuator_faults": len(faults),
        "detectable_faults": len(detectable),
        "detected": _prop(len(det), len(detectable)),
        "missed": _prop(len(detectable) - len(det), len(detectable)),
        "delay_from_onset": _stats([float(f["delay"]) for _, f in det]),
        "delay_from_detectable": _stats(
            [float(f["delay_from_detectable"]) for _, f in det if f.get("delay_from_detectable") is not None]
        ),  # fmt: skip
        "isolation_exact": _prop(sum(bool(f["isolation_exact"]) for _, f in iso), len(iso)),
        "isolation_by_channel": per_ch,
        "by_position": by_pos,
        "time_to_recover": {**_stats(recover), "not_recovered": not_recovered},
        "criteria_share_false_alarm_episodes": share,
        "sensor_naming": naming,
        "out_of_model_episodes": _prop(len(oom), len(ran)),
        "isolating_episodes": _prop(len(isolating), len(ran)),
    }


def mdf_summary(rows: list[dict[str, Any]], ran_statuses: tuple[str, ...]) -> dict[str, Any]:
    """Per channel, the distribution over the episodes of the minimum detectable fault each measured."""
    out = {}
    for c in range(3):
        v = [float(r["min_detectable_fault"][c]) for r in rows if r.get("status") in ran_statuses
             and r.get("min_detectable_fault") and r["min_detectable_fault"][c] is not None]  # fmt: skip
        out[str(c + 1)] = {
            "n": len(v),
            "median": _q(v, 50),
            "p95": _q(v, 95),
            "p99": _q(v, 99),
            "max": max(v) if v else None,
        }
    return out


def _pct(p: dict[str, Any]) -> str:
    if p.get("rate") is None:
        return "-"
    lo, hi = p["ci95"]
    return f"{100 * p['rate']:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}] ({p['k']}/{p['n']})"


def _ms(v: float | None) -> str:
    return "-" if v is None else f"{1e3 * v:.0f}"


def scorecard_markdown(doc: dict[str, Any]) -> list[str]:
    """The scorecard sections of summary.md."""
    sc = doc.get("scorecard") or {}
    if not sc:
        return []
    out = ["", "## Diagnosis scorecard", "",
           "95 % intervals in brackets (Wilson; alarms per hour: exact Poisson).  Definitions: "
           "`deltaftc/analysis/scorecard.py`, `deltaftc/campaign/scorecard.py`.", ""]  # fmt: skip
    head = ["controller", "false-alarm episodes", "false alarms / h", "detectable faults", "detected", "missed",
            "delay p50 / p95 from onset [ms]", "from detectable [ms]", "isolation exact", "recover p50 [s]"]  # fmt: skip
    out += ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for c, s in sc.items():
        fh = s["false_alarms_per_hour"]
        fht = (
            "-"
            if fh["rate"] is None
            else f"{fh['rate']:.2f} [{fh['ci95'][0]:.2f}, {fh['ci95'][1]:.2f}] ({fh['events']} in {fh['hours']:.2f} h)"
        )
        d1, d2 = s["delay_from_onset"], s["delay_from_detectable"]
        rec = s["time_to_recover"]["median"]
        out.append("| " + " | ".join([
            c, _pct(s["false_alarm_episodes"]), fht, str(s["detectable_faults"]), _pct(s["detected"]), _pct(s["missed"]),
            f"{_ms(d1['median'])} / {_ms(d1['p95'])}", f"{_ms(d2['median'])} / {_ms(d2['p95'])}",
            _pct(s["isolation_exact"]), "-" if rec is None else f"{rec:.2f}",
        ]) + " |")  # fmt: skip
    out += ["", "Components named, verdicts on the model (every episode that ran):", ""]
    out += ["| controller | camera faults named camera | undecided (encoder or camera) | encoder faults named encoder "
            "| out-of-model episodes | episodes isolating an actuator |", "|---|---|---|---|---|---|"]  # fmt: skip
    for c, s in sc.items():
        nm = s.get("sensor_naming") or {}
        cam, enc = nm.get("camera", {}), nm.get("encoder", {})
        out.append("| " + " | ".join([
            c, _pct(cam.get("named", {})), _pct(cam.get("undecided", {})), _pct(enc.get("named", {})),
            _pct(s.get("out_of_model_episodes", {})), _pct(s.get("isolating_episodes", {})),
        ]) + " |")  # fmt: skip
    out += [
        "",
        "Isolation per channel, over detectable faults (named vs true channels; a *possible* channel -- "
        "true force between the threshold and the minimum detectable fault -- counts neither way):",
        "",
    ]
    out += ["| controller | " + " | ".join(f"ch{c} P / R / F1" for c in (1, 2, 3)) + " |", "|---|---|---|---|"]
    for c, s in sc.items():
        cells = []
        for ch in ("1", "2", "3"):
            m = s["isolation_by_channel"][ch]
            cells.append(" / ".join("-" if m[k] is None else f"{m[k]:.2f}" for k in ("precision", "recall", "f1")))
        out.append(f"| {c} | " + " | ".join(cells) + " |")
    pos = sorted({p for s in sc.values() for p in s["by_position"]})
    if len(pos) > 1:
        out += ["", "By position of the fault in its episode (detection / exact isolation):", ""]
        out += [
            "| controller | " + " | ".join(f"fault {p}" for p in pos) + " |",
            "|---|" + "|".join("---" for _ in pos) + "|",
        ]
        for c, s in sc.items():
            cells = [f"{_pct(s['by_position'][p]['detected'])}; {_pct(s['by_position'][p]['isolation_exact'])}"
                     if p in s["by_position"] else "-" for p in pos]  # fmt: skip
            out.append(f"| {c} | " + " | ".join(cells) + " |")
    out += ["", "Share of each criterion's total from episodes with a false alarm (status ok):", ""]
    out += ["| controller | ITAE | ITASE | IASE |", "|---|---|---|---|"]
    for c, s in sc.items():
        sh = s["criteria_share_false_alarm_episodes"]
        out.append(
            f"| {c} | "
            + " | ".join("-" if sh[k] is None else f"{100 * sh[k]:.1f}%" for k in ("ITAE", "ITASE", "IASE"))
            + " |"
        )
    mdf = doc.get("min_detectable_fault")
    if mdf:
        out += ["", "Minimum detectable fault measured per episode (largest fault-free distance of the residual to an "
                "alarm limit, N), over the episodes:", ""]  # fmt: skip
        out += ["| channel | median | p95 | p99 | max |", "|---|---|---|---|---|"]
        for ch, m in mdf.items():
            out.append(
                f"| {ch} | "
                + " | ".join("-" if m[k] is None else f"{m[k]:.2f}" for k in ("median", "p95", "p99", "max"))
                + " |"
            )
    return out
