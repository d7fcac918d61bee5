"""DIR/report.md and DIR/report.html of a run: metrics, figures and parameters.

    write_report(doc, sc, out, figures, results=None) -> (md_path, html_path)

`doc` is the metrics.json dict; the metrics table prints every number of doc["controllers"]
in its unit (from the metrics catalogue, deltaftc.analysis.metrics) with SIG_DIGITS
significant digits, so a value read back from the table equals metrics.json to a relative
REL_TOL.  The figures are embedded by paths relative to DIR, with the captions of
deltaftc.viz.figures.FIGURES.  The HTML is converted from the markdown by
`deltaftc.viz.report.markdown`.

Modules: `tables` (numbers and metric tables), `sections` (scenario, controllers, clearance),
`markdown` (markdown -> HTML).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from deltaftc.analysis.claims import UNTESTED, claims_markdown, episode_claims
from deltaftc.analysis.metrics import run_table
from deltaftc.viz.figures import FIGURES
from deltaftc.viz.report.markdown import markdown_to_html
from deltaftc.viz.report.sections import clearance_section, controllers_section, scenario_section
from deltaftc.viz.report.tables import (
    MISSING,
    REL_TOL,
    SIG_DIGITS,
    fmt_number,
    fmt_param,
    metric_keys,
    metrics_table,
    parse_metrics_table,
    parse_number,
    structured_metrics,
)


def build_markdown(
    doc: dict[str, Any], sc: Any, out: Path, figures: list[Path], results: dict[str, Any] | None = None
) -> str:
    """The report in markdown (see the module docstring)."""
    captions = dict(FIGURES)
    name = getattr(sc, "name", doc.get("scenario", "?"))
    L = [f"# deltaftc report: scenario `{name}`", ""]
    desc = getattr(sc, "description", "")
    if desc:
        L += [desc, ""]
    L += [
        f"Plant `{doc.get('plant')}`, seed {doc.get('seed')}, fault onset T_f = {fmt_param(doc.get('fault_time'))} s, "
        f"controllers: {', '.join(f'`{n}`' for n in doc.get('controllers', {}))}.",
        "",
    ]
    changed = doc.get("plant_params_changed") or {}
    if doc.get("plant_params"):
        what = ", ".join(f"{k} = {fmt_param(v)}" for k, v in changed.items()) or "none (nominal plant)"
        L += [f"MuJoCo plant parameters changed from the nominal (`[plant]`; the controllers keep the nominal "
              f"model): {what}.", ""]  # fmt: skip
    for f in doc.get("actuator_faults", []):
        wins = ", ".join(f"[{fmt_param(a)}, {fmt_param(b) if b is not None else 'end'})" for a, b in f["windows"])
        L += [f"- actuator fault `{f['label']}` ({f['type']}, channels {f['channels']}): active on {wins} s"]
    if doc.get("actuator_faults"):
        L.append("")
    stopped = [(n, m) for n, m in doc.get("controllers", {}).items() if m.get("status") != "ok"]
    for n, m in stopped:
        L += [f"**{n} {m.get('status', 'diverged')}**: {m.get('reason')}", ""]
    if any(m.get("status") == "unrecoverable" for _, m in stopped):
        L += ["A locked or stuck slider (or a fault asking more force than the actuator has) leaves two actuators "
              "for three degrees of freedom: no controller can track the path, so the episode is graded "
              "*unrecoverable* (not diverged) -- from when the diagnosis declared the fault beyond the actuator's "
              "authority (the FTC schemes then stop at rest), else from a lock's onset -- and recorded to its "
              "end.", ""]  # fmt: skip

    L += ["## Summary", "", "As printed by `deltaftc run` (errors in mm, delays in ms):", ""]
    L += ["```", run_table(doc.get("controllers", {})), "```", ""]
    L += ["Scoring: the criteria integrate over the whole horizon; an episode that stopped itself early is held "
          "from there to the end at its last error (a diverged one at the workspace bound, 0.6 m), so stopping "
          "cannot cut its integral short; the table lists the finished episodes first and the claims rank an "
          "episode that did not end ok below one that did.", ""]  # fmt: skip
    claims = episode_claims(doc.get("controllers", {}), getattr(sc, "roles", None))  # the scenario's [claims]
    if any(c.verdict != UNTESTED for c in claims):
        L += claims_markdown(claims) + ["", "Bounds and method: `deltaftc/analysis/claims.py`.  One run decides "
                                        "nothing about a plant set: the campaign summary pairs the controllers over "
                                        "its draws.", ""]  # fmt: skip
    L += [
        "## Metrics",
        "",
        f"Every single-valued metric of `metrics.json`, in its units, to {SIG_DIGITS} significant digits "
        f"(relative rounding error <= {REL_TOL:g}); bold: the best controller where lower is better.  "
        "The structured ones (per-fault diagnosis, events) follow the table.",
        "",
    ]
    L += metrics_table(doc) + [""]
    reasons = [(n, m.get("reason")) for n, m in doc.get("controllers", {}).items() if m.get("reason")]
    for n, r in reasons:
        L += [f"- `{n}`: {r}"]
    if reasons:
        L.append("")
    L += clearance_section(sc, results)
    struct = structured_metrics(doc)
    if struct:
        L += ["## Diagnosis and other structured metrics", ""] + struct

    L += ["## Figures", ""]
    for p in figures:
        p = Path(p)
        rel = _relpath(p, out)
        cap = captions.get(p.stem, p.stem)
        L += [f"### {p.stem}", "", f"![{cap.replace(']', ')')}]({rel})", ""]

    L += scenario_section(sc, doc)
    L += controllers_section(sc, doc, results)
    src = getattr(sc, "source", None)
    if src and Path(src).is_file():
        try:
            L += ["## Scenario file", "", f"`{src}`:", "", "```toml", Path(src).read_text().rstrip(), "```", ""]
        except OSError:
            pass
    return "\n".join(L).rstrip() + "\n"


def _relpath(p: Path, out: Path) -> str:
    try:
        return p.resolve().relative_to(Path(out).resolve()).as_posix()
    except ValueError:
        return Path(os.path.relpath(p.resolve(), Path(out).resolve())).as_posix()


def write_report(
    doc: dict[str, Any], sc: Any, out: Path, figures: list[Path], results: dict[str, Any] | None = None
) -> tuple[Path, Path]:
    """Write OUT/report.md and OUT/report.html; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md = build_markdown(doc, sc, out, list(figures), results)
    md_path, html_path = out / "report.md", out / "report.html"
    md_path.write_text(md)
    title = f"deltaftc report: {getattr(sc, 'name', doc.get('scenario', ''))}"
    html_path.write_text(markdown_to_html(md, title=title))
    return md_path, html_path


__all__ = [
    "MISSING",
    "REL_TOL",
    "SIG_DIGITS",
    "build_markdown",
    "fmt_number",
    "markdown_to_html",
    "metric_keys",
    "metrics_table",
    "parse_metrics_table",
    "parse_number",
    "structured_metrics",
    "write_report",
]
