"""The text of a fault-tolerance envelope (`deltaftc.campaign.envelope`, envelope.json): the
markdown tables a campaign summary or a README includes (`envelope_markdown`) and the look-ups the
figure uses (`envelope_cells`, `criterion_text`).

    from deltaftc.campaign.envelope_report import envelope_markdown
    text = envelope_markdown("docs/envelope/envelope.json")   # or the loaded document

Per fault family a table controller x channel of the largest magnitude that succeeded at every onset
of the grid; a bias as "- / +" (the two signs); `*` where a success was seen above the first failure
(success not monotone there); `none` where the mildest value failed; `>=` where the top of the
range succeeded.  Then the fastest growth rate per onset, where the search ran one.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any


def criterion_text(bounds: dict[str, float]) -> str:
    """The success bounds as text in the metrics' display units (rms_error_after_fault <= 2 mm)."""
    from deltaftc.analysis.metrics import metric

    parts = []
    for k, v in bounds.items():
        try:
            m = metric(k)
            parts.append(f"{k} <= {v * m.scale:g} {m.display_unit or m.unit}".rstrip())
        except KeyError:
            parts.append(f"{k} <= {v:g}")
    return ", ".join(parts)


def envelope_cells(doc: dict[str, Any], **match: Any) -> list[dict[str, Any]]:
    """The cells of an envelope document whose fields equal ``match``."""
    return [c for c in doc["cells"] if all(c.get(k) == v for k, v in match.items())]


def _fmt(c: dict[str, Any]) -> str:
    """A cell's envelope as text: its largest success (>= when beyond the range, none when it fails
    at the mildest value)."""
    star = "*" if c["non_monotone_at"] else ""
    if c["status"] == "fails_at_mildest":
        return "none" + star
    lo = c["largest_success"]
    if c["quantity"] == "nu":
        txt = "abrupt" if lo == "inf" else f"{float(lo):.3g}"
    else:
        txt = f"{float(lo):.3g}"
    return (">=" if c["status"] == "beyond_range" and lo != "inf" else "") + txt + star


def envelope_markdown(doc: dict[str, Any] | str | Path) -> str:
    """A markdown section of an envelope document (for a campaign summary or a README): per fault
    family a table controller x channel of the largest magnitude that succeeded at every onset of
    the grid (the smallest over onsets of each cell's largest success), and the growth rates.
    ``doc``: envelope.json's document, or the path of an envelope.json."""
    if not isinstance(doc, dict):
        doc = json.loads(Path(doc).read_text())
    nu_min = doc["grid"]["ranges"]["nu"][0]
    b = criterion_text(doc["criterion"]["bounds"])
    g = doc["grid"]
    ons = ", ".join(f"{t:g}" for t in g["onsets_s"])
    nu = "inf (abrupt)" if g["nu"] == "inf" else f"{g['nu']:g}"
    lines = [
        f"### Fault-tolerance envelope ({doc['scenario']})",
        "",
        f"Largest fault magnitude with success ({b}) at every onset T_f in {{{ons}}} s, faults growing at "
        f"nu = {nu} 1/s; the lower end of a bracket whose upper end failed, found by a scan of {g['scan']} "
        f"values and {g['steps']} bisections per cell (success assumed monotone; `*`: a success was seen "
        "above the first failure). `none`: fails at the mildest value (without the fault; a growth rate: at "
        f"nu = {nu_min:g} 1/s); `>=`: succeeds at the top of the range. "
        f"{doc['episodes']['run']} episodes, {doc['wall_time_s']:.0f} s with {doc['workers']} worker(s).",
        "",
    ]
    ctrls = doc["controllers"]
    heads = {"bias": "bias |b| (N), - / +", "loe": "loss of effectiveness k", "expression": "expression scale"}
    for fam in g["families"]:
        chans = g["channels"][fam]
        cols = [f"{'all channels' if ch == 'all' else f'channel {ch}'}" for ch in chans]
        lines += [f"**{heads[fam]}**", "", "| controller | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
        for c in ctrls:
            cells_txt = []
            for ch in chans:
                if fam == "bias":
                    parts = [
                        _worst(envelope_cells(doc, controller=c, family=fam, quantity="magnitude", channel=ch, sign=s))
                        for s in (-1, 1)
                    ]
                    cells_txt.append(" / ".join(parts))
                else:
                    cells_txt.append(
                        _worst(envelope_cells(doc, controller=c, family=fam, quantity="magnitude", channel=ch))
                    )
            lines.append(f"| `{c}` | " + " | ".join(cells_txt) + " |")
        lines.append("")
    if g["growth"]:
        gr = g["growth"]
        lines += [
            f"**fastest growth rate nu (1/s) with success, {gr['family']} at magnitude {gr['at']:g}**, per onset",
            "",
            "| controller | " + " | ".join(f"T_f = {t:g} s" for t in g["onsets_s"]) + " |",
            "|---|" + "---:|" * len(g["onsets_s"]),
        ]
        for c in ctrls:
            row = []
            for t in g["onsets_s"]:
                cs = envelope_cells(doc, controller=c, quantity="nu", onset=t)
                row.append(", ".join(_fmt(x) for x in cs) or "-")
            lines.append(f"| `{c}` | " + " | ".join(row) + " |")
        lines.append("")
    return "\n".join(lines)


def _worst(cells: list[dict[str, Any]]) -> str:
    """The envelope over cells (onsets): the one with the smallest largest success."""
    if not cells:
        return "-"

    def rank(c: dict[str, Any]) -> float:
        if c["status"] == "fails_at_mildest":
            return -1.0
        lo = c["largest_success"]
        return math.inf if lo == "inf" else float(lo)

    txt = _fmt(min(cells, key=rank))
    return txt if txt.endswith("*") or not any(c["non_monotone_at"] for c in cells) else txt + "*"


def envelope_summary(path: str | Path, spec: Any) -> dict[str, Any]:
    """What a campaign summary keeps of an envelope.json (`deltaftc campaign --envelope FILE`): its
    source, scenario, controllers and criterion, and its markdown tables; ConfigError naming the file
    when it is not an envelope document."""
    from deltaftc.errors import ConfigError

    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--envelope {p}: not a readable envelope.json ({exc})") from exc
    if not isinstance(doc, dict) or "cells" not in doc or "criterion" not in doc:
        raise ConfigError(f"--envelope {p}: not an envelope.json of `deltaftc envelope` (no 'cells' / 'criterion')")
    scenario = Path(str(getattr(spec, "scenario_path", ""))).stem
    note = None
    if doc.get("scenario") not in (scenario, getattr(spec, "name", None)):
        note = f"the envelope is of scenario {doc.get('scenario')!r}, the campaign's is {scenario!r}"
    return {
        "source": str(p),
        "scenario": doc.get("scenario"),
        "controllers": doc.get("controllers"),
        "criterion": doc.get("criterion"),
        "note": note,
        "markdown": envelope_markdown(doc),
    }
