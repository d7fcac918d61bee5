"""DIR/report.md and DIR/report.html of a `deltaftc run`: metrics, figures and parameters.

    write_report(doc, sc, out, figures, results=None) -> (md_path, html_path)

`doc` is the metrics.json dict; the metrics table prints every number of doc["controllers"]
in the units of metrics.json (doc["units"]) with SIG_DIGITS significant digits, so a value
read back from the table equals metrics.json to a relative REL_TOL.  The figures are
embedded by paths relative to DIR.  The HTML is converted from the markdown by the tiny
converter below (headings, paragraphs, bullet lists, tables, images, fenced code, inline
code and bold: the constructs this module emits), so no extra dependency is needed.
"""

from __future__ import annotations

import dataclasses
import html
import math
import os
import re
from pathlib import Path
from typing import Any

SIG_DIGITS = 5
REL_TOL = 0.5 * 10.0 ** (1 - SIG_DIGITS)  # worst-case relative rounding error of the table (5e-5)
MISSING = "-"  # table cell of a metric that is undefined (None in metrics.json)

# Metrics that are better when smaller: the best controller's value is printed in bold.
LOWER_IS_BETTER = {
    "ITAE",
    "ITASE",
    "IASE",
    "ITAE_task",
    "ITASE_task",
    "IASE_task",
    "rms_error_before_fault",
    "rms_error_after_fault",
    "rms_task_error_before_fault",
    "rms_task_error_after_fault",
    "max_error",
    "max_task_error",
    "control_effort",
    "control_tv",
    "velocity_rmse",
    "fault_estimate_rmse",
    "detection_delay",
}
DESCRIPTIONS = {
    "ITAE": "eq 62, int t |q - q_d| dt",
    "ITASE": "eq 62, int t |q - q_d|^2 dt",
    "IASE": "eq 62, int |q - q_d|^2 dt",
    "ITAE_task": "eq 62 on the task error p - p_d",
    "ITASE_task": "eq 62 on the task error p - p_d",
    "IASE_task": "eq 62 on the task error p - p_d",
    "rms_error_before_fault": "RMS |q - q_d| before T_f",
    "rms_error_after_fault": "RMS |q - q_d| from T_f",
    "rms_task_error_before_fault": "RMS |p - p_d| before T_f",
    "rms_task_error_after_fault": "RMS |p - p_d| from T_f",
    "max_error": "max |q - q_d|",
    "max_task_error": "max |p - p_d|",
    "control_effort": "int |tau_sat|^2 dt",
    "control_tv": "total variation of tau_sat",
    "saturated_fraction": "fraction of steps with a clipped command",
    "velocity_rmse": "RMS |qd_hat - qd|",
    "fault_estimate_rmse": "RMS |M z_hat - (delta_tau + d)| from T_f",
    "detection_time": "first alarm at or after T_f",
    "detection_delay": "detection_time - T_f",
    "isolated_channels": "channels alarmed within 0.1 s of detection",
    "false_alarms": "alarms before T_f",
    "residual_peak_before_fault": "max |r| in [0.1 s, T_f)",
    "max_constraint_violation": "MuJoCo loop-closure violation",
    "max_tilt": "platform tilt (MuJoCo)",
    "false_alarm_times": "times of the false alarms",
    "faults": "per declared fault: when it was detected and how it was classified",
    "events": "every diagnosis decision",
}
EXTRA_UNITS = {
    "rms_task_error_before_fault": "m",
    "rms_task_error_after_fault": "m",
    "max_task_error": "m",
    "saturated_fraction": "1",
    "isolated_channels": "-",
    "false_alarms": "count",
    "max_constraint_violation": "m",
    "max_tilt": "rad",
}


# ------------------------------------------------------------------------------------------
# formatting
# ------------------------------------------------------------------------------------------
def fmt_number(v: Any) -> str:
    """A metric value as printed in the table (SIG_DIGITS significant digits)."""
    if v is None:
        return MISSING
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.{SIG_DIGITS}g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt_number(x) for x in v) + "]"
    return str(v)


def parse_number(cell: str) -> Any:
    """Inverse of fmt_number (bold stripped): bool, float, int, list or None."""
    s = cell.strip().strip("*").strip()
    if s == MISSING:
        return None
    if s in ("True", "False"):
        return s == "True"
    if s.startswith("[") and s.endswith("]"):
        inner = s[1:-1].strip()
        return [parse_number(x) for x in inner.split(",")] if inner else []
    try:
        return int(s)
    except ValueError:
        return float(s)


def _unit(key: str, units: dict[str, str]) -> str:
    if key in units:
        return units[key]
    if key.endswith("_task") and key[: -len("_task")] in units:
        return units[key[: -len("_task")]]
    return EXTRA_UNITS.get(key, "")


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _table(header: list[str], rows: list[list[str]], align: list[str] | None = None) -> list[str]:
    align = align or ["l"] + ["r"] * (len(header) - 1)
    sep = [":---" if a == "l" else "---:" for a in align]
    out = ["| " + " | ".join(_cell(h) for h in header) + " |", "| " + " | ".join(sep) + " |"]
    out += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return out


MAX_LIST_IN_TABLE = 6  # longer lists of numbers go to the "structured metrics" section


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_tabular(v: Any) -> bool:
    """A value the metrics table prints in a cell: None, a number, a bool or a short list of numbers."""
    if v is None or isinstance(v, (bool, int, float)):
        return True
    return isinstance(v, (list, tuple)) and len(v) <= MAX_LIST_IN_TABLE and all(_is_number(x) for x in v)


def metric_keys(doc: dict[str, Any], tabular: bool | None = True) -> list[str]:
    """The metrics of doc["controllers"] (first-seen order; status and reason excepted):
    tabular=True those printed in the metrics table, False the structured ones, None all."""
    ctrls = doc.get("controllers", {})
    keys: list[str] = []
    for m in ctrls.values():
        for k in m:
            if k not in ("status", "reason") and k not in keys:
                keys.append(k)
    if tabular is None:
        return keys
    is_tab = {k: all(_is_tabular(m.get(k)) for m in ctrls.values()) for k in keys}
    return [k for k in keys if is_tab[k] == tabular]


def metrics_table(doc: dict[str, Any]) -> list[str]:
    """Markdown lines: one row per metric, one column per controller (bold: the best)."""
    ctrls = doc.get("controllers", {})
    names = list(ctrls)
    units = doc.get("units", {})
    rows = [["status", "", ""] + [str(ctrls[n].get("status", "?")) for n in names]]
    for key in metric_keys(doc):
        vals = [ctrls[n].get(key) for n in names]
        cells = [fmt_number(v) for v in vals]
        if key in LOWER_IS_BETTER:
            finite = [v for v in vals if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)]
            if len(finite) >= 2:
                best = min(finite)
                cells = [f"**{c}**" if v == best else c for c, v in zip(cells, vals, strict=True)]
        rows.append([f"`{key}`", _unit(key, units), DESCRIPTIONS.get(key, "")] + cells)
    return _table(["metric", "unit", "definition"] + names, rows, ["l", "l", "l"] + ["r"] * len(names))


def parse_metrics_table(md: str) -> dict[str, dict[str, Any]]:
    """Read the metrics table of a report back: {controller: {metric: value}} (for tests)."""
    lines = md.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| metric | unit | definition |"))
    header = _split_row(lines[start])
    names = header[3:]
    out: dict[str, dict[str, Any]] = {n: {} for n in names}
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        cells = _split_row(line)
        key = cells[0].strip("`")
        for n, c in zip(names, cells[3:], strict=True):
            out[n][key] = c if key == "status" else parse_number(c)
    return out


def _compact(v: Any) -> str:
    """A nested metric value on one line (dicts as k=v, lists joined)."""
    if isinstance(v, dict):
        return ", ".join(f"{k}={_compact(x)}" for k, x in v.items())
    if isinstance(v, (list, tuple)):
        if all(_is_number(x) or x is None for x in v):
            return fmt_number(list(v))
        return "; ".join(_compact(x) for x in v) or "[]"
    return fmt_number(v)


MAX_STRUCT_ROWS = 30  # rows per controller in a structured-metric table


def structured_metrics(doc: dict[str, Any]) -> list[str]:
    """Markdown for the metrics that are not single numbers (per-fault diagnosis, events, long lists)."""
    ctrls = doc.get("controllers", {})
    L: list[str] = []
    for key in metric_keys(doc, tabular=False):
        L += [f"### `{key}`", ""]
        if key in DESCRIPTIONS:
            L += [DESCRIPTIONS[key] + ".", ""]
        dict_rows = all(
            isinstance(m.get(key), list) and all(isinstance(x, dict) for x in m.get(key)) for m in ctrls.values()
        )
        if dict_rows:
            cols: list[str] = []
            for m in ctrls.values():
                for item in m[key]:
                    cols += [c for c in item if c not in cols]
            rows, more = [], []
            for n, m in ctrls.items():
                items = m[key]
                for item in items[:MAX_STRUCT_ROWS]:
                    rows.append([f"`{n}`"] + [_compact(item.get(c)) for c in cols])
                if len(items) > MAX_STRUCT_ROWS:
                    more.append(f"{n}: {len(items) - MAX_STRUCT_ROWS} more")
            if rows:
                L += _table(["controller"] + cols, rows, ["l"] * (len(cols) + 1)) + [""]
            else:
                L += ["None.", ""]
            if more:
                L += [f"Not shown ({', '.join(more)}): see `metrics.json`.", ""]
        else:
            for n, m in ctrls.items():
                v = m.get(key)
                text = _compact(v)
                if len(text) > 600:
                    text = text[:600] + " ... (see metrics.json)"
                L.append(f"- `{n}`: {text}")
            L.append("")
    return L


def _fmt_param(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt_param(x) for x in v) + "]"
    return str(v)


def _params_rows(d: dict[str, Any]) -> list[list[str]]:
    return [[f"`{k}`", _fmt_param(v)] for k, v in d.items()]


def _asdict(p: Any) -> dict[str, Any]:
    if dataclasses.is_dataclass(p) and not isinstance(p, type):
        return {f.name: getattr(p, f.name) for f in dataclasses.fields(p)}
    return dict(p) if isinstance(p, dict) else {"value": p}


# ------------------------------------------------------------------------------------------
# the report
# ------------------------------------------------------------------------------------------
def _scenario_section(sc: Any, doc: dict[str, Any]) -> list[str]:
    L = ["## Scenario", ""]
    rows = [
        ["name", str(getattr(sc, "name", doc.get("scenario")))],
        ["source", f"`{getattr(sc, 'source', doc.get('source'))}`"],
        ["description", str(getattr(sc, "description", "")) or "-"],
        ["plant (MuJoCo variant)", str(getattr(sc, "plant", doc.get("plant")))],
        ["duration", f"{_fmt_param(getattr(sc, 'duration', None))} s"],
        ["control period dt_control", f"{_fmt_param(getattr(sc, 'dt_control', None))} s"],
        ["noise seed", str(getattr(sc, "seed", doc.get("seed")))],
        ["encoder noise std", f"{_fmt_param(getattr(sc, 'encoder_noise_std', None))} m"],
        ["actuator saturation", f"±{_fmt_param(getattr(sc, 'saturation', None))} N"],
        ["fault onset T_f", f"{_fmt_param(doc.get('fault_time'))} s"],
        ["faulty channels", _fmt_param(doc.get("faulty_channels"))],
        ["detection threshold", f"{_fmt_param(doc.get('threshold_N'))} N"],
    ]
    L += _table(["parameter", "value"], rows, ["l", "l"]) + [""]

    faults = getattr(sc, "faults", None)
    L += ["### Faults and disturbance", ""]
    rows = []
    for i, f in enumerate(getattr(faults, "actuator", ()) or ()):
        nu = "abrupt (inf)" if math.isinf(f.nu) else f"{f.nu:g} 1/s"
        if f.type == "expression":
            what = "; ".join(f"delta_tau{j + 1} = `{t}`" for j, t in enumerate(f.texts))
        elif f.type == "loss_of_effectiveness":
            what = f"channel {f.channel}: k = {f.value:g}"
        else:
            what = f"channel {f.channel}: {f.value:g} N"
        rows.append([str(i + 1), f.type, f.label or "-", f"{f.onset:g} s", nu, what])
    if rows:
        L += _table(["#", "type", "label", "onset", "growth nu", "definition"], rows, ["l"] * 6) + [""]
    else:
        L += ["No actuator fault.", ""]
    dist = getattr(faults, "disturbance", None)
    texts = getattr(dist, "texts", ()) if dist is not None else ()
    if texts:
        L += ["Disturbance (always on, N): " + "; ".join(f"d{j + 1} = `{t}`" for j, t in enumerate(texts)), ""]
    else:
        L += ["No disturbance.", ""]

    L += ["### Observer", ""]
    obs = {"type": getattr(sc, "observer_type", "?"), **_asdict(getattr(sc, "observer_params", {}))}
    L += _table(["parameter", "value"], _params_rows(obs), ["l", "l"]) + [""]
    L += ["### Detection", ""]
    L += _table(["parameter", "value"], _params_rows(_asdict(getattr(sc, "detection", {}))), ["l", "l"]) + [""]
    L += _trajectory_section(sc)
    return L


def _trajectory_section(sc: Any) -> list[str]:
    info = getattr(sc, "trajectory_info", {}) or {}
    L = ["### Trajectory", "", f"Mode: `{info.get('mode', 'points')}`.", ""]
    if info.get("mode") == "obstacles":
        rows = [[k, _fmt_param(info[k])] for k in ("z0", "margin", "buffer", "hold", "duration", "length") if k in info]
        L += _table(["parameter", "value (m, s)"], rows, ["l", "l"]) + [""]
        obstacles = info.get("obstacles") or []
        for i, o in enumerate(obstacles):
            desc = o.describe() if hasattr(o, "describe") else str(o)
            L.append(f"- obstacle {i + 1}: {desc}")
        if obstacles:
            L.append("")
    times = list(getattr(sc, "traj_times", []))
    pts = getattr(sc, "traj_points", [])
    if len(times):
        if len(times) <= 40:
            rows = [
                [f"P{i}", f"{t:.4g}", f"{p[0] * 1e3:.2f}", f"{p[1] * 1e3:.2f}", f"{p[2] * 1e3:.2f}"]
                for i, (t, p) in enumerate(zip(times, pts, strict=False))
            ]
            L += ["Accuracy points:", ""]
            L += _table(["point", "t (s)", "x (mm)", "y (mm)", "z (mm)"], rows) + [""]
        else:
            L += [f"{len(times)} accuracy points from t = {times[0]:.3f} s to {times[-1]:.3f} s.", ""]
    return L


def _controllers_section(sc: Any, doc: dict[str, Any], results: dict[str, Any] | None) -> list[str]:
    L = ["## Controllers", ""]
    specs = {c.name: c for c in getattr(sc, "controllers", ())}
    for name in doc.get("controllers", {}):
        spec = specs.get(name)
        params = None
        if results is not None and name in results:
            params = (getattr(results[name], "extra", {}) or {}).get("controller_params")
        if params is None and spec is not None:
            params = _asdict(spec.params)
        ctype = spec.type if spec is not None else name
        L += [f"### {name} (type `{ctype}`)", ""]
        if params:
            L += _table(["parameter", "value"], _params_rows(params), ["l", "l"]) + [""]
        else:
            L += ["No parameters.", ""]
    return L


def _summary_table(doc: dict[str, Any]) -> list[str]:
    try:
        from deltaftc.cli.run import format_table

        return ["```", format_table(doc), "```", ""]
    except Exception:  # the console summary is a convenience; the full table follows anyway
        return []


def build_markdown(
    doc: dict[str, Any], sc: Any, out: Path, figures: list[Path], results: dict[str, Any] | None = None
) -> str:
    from deltaftc.viz.figures import FIGURES

    captions = dict(FIGURES)
    name = getattr(sc, "name", doc.get("scenario", "?"))
    L = [f"# deltaftc report: scenario `{name}`", ""]
    desc = getattr(sc, "description", "")
    if desc:
        L += [desc, ""]
    L += [
        f"Plant `{doc.get('plant')}`, seed {doc.get('seed')}, fault onset T_f = {_fmt_param(doc.get('fault_time'))} s, "
        f"controllers: {', '.join(f'`{n}`' for n in doc.get('controllers', {}))}.",
        "",
    ]
    diverged = [(n, m) for n, m in doc.get("controllers", {}).items() if m.get("status") != "ok"]
    for n, m in diverged:
        L += [f"**{n} diverged**: {m.get('reason')}", ""]

    L += ["## Summary", "", "As printed by `deltaftc run` (errors in mm, delays in ms):", ""]
    L += _summary_table(doc)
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
    L += _clearance_section(sc, results)
    struct = structured_metrics(doc)
    if struct:
        L += ["## Diagnosis and other structured metrics", ""] + struct

    L += ["## Figures", ""]
    for p in figures:
        p = Path(p)
        rel = _relpath(p, out)
        cap = captions.get(p.stem, p.stem)
        L += [f"### {p.stem}", "", f"![{cap.replace(']', ')')}]({rel})", ""]

    L += _scenario_section(sc, doc)
    L += _controllers_section(sc, doc, results)
    src = getattr(sc, "source", None)
    if src and Path(src).is_file():
        try:
            L += ["## Scenario file", "", f"`{src}`:", "", "```toml", Path(src).read_text().rstrip(), "```", ""]
        except OSError:
            pass
    return "\n".join(L).rstrip() + "\n"


def _clearance_section(sc: Any, results: dict[str, Any] | None) -> list[str]:
    """Obstacles mode: how close each end-effector path came to an obstacle (figure 7's numbers)."""
    if not results:
        return []
    from deltaftc.viz.figures import min_clearance

    clear = min_clearance(results, sc)
    if not clear:
        return []
    margin = float((getattr(sc, "trajectory_info", {}) or {}).get("margin", 0.0) or 0.0)
    rows = []
    for n, (c, j, t) in clear.items():
        verdict = "collision" if c < 0 else ("inside the margin" if c < margin else "clear")
        rows.append([f"`{n}`", f"{c * 1e3:.2f}", str(j), f"{t:.3f}", verdict])
    return [
        "### Obstacle clearance",
        "",
        f"Smallest distance of the platform centre's xy path to an obstacle (safety margin {margin * 1e3:g} mm; "
        "negative: inside the obstacle).",
        "",
        *_table(["controller", "min clearance (mm)", "obstacle", "at t (s)", "verdict"], rows),
        "",
    ]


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


# ------------------------------------------------------------------------------------------
# a tiny markdown -> HTML converter (for the constructs above)
# ------------------------------------------------------------------------------------------
_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1em; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; }
th { background: #f2f2f2; }
td.r, th.r { text-align: right; font-variant-numeric: tabular-nums; }
pre { background: #f6f8fa; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
code { background: #f3f3f3; padding: 0 0.2em; }
pre code { background: none; padding: 0; }
figure { margin: 0.5em 0 1.5em; }
img { max-width: 100%; border: 1px solid #ddd; }
"""


def _inline(text: str) -> str:
    """Escape, then `code`, **bold** and [text](url)."""
    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for part in parts:
        if len(part) >= 2 and part.startswith("`") and part.endswith("`"):
            out.append(f"<code>{html.escape(part[1:-1])}</code>")
            continue
        s = html.escape(part.replace("\\|", "|"))
        s = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", s)
        s = re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r'<a href="\2">\1</a>', s)
        out.append(s)
    return "".join(out)


def _split_row(line: str) -> list[str]:
    s = line.strip()
    s = s[1:] if s.startswith("|") else s
    s = s[:-1] if s.endswith("|") and not s.endswith("\\|") else s
    return [c.strip() for c in re.split(r"(?<!\\)\|", s)]


_IMAGE = re.compile(r"^!\[([^\]]*)\]\(([^)\s]+)\)$")
_HEADING = re.compile(r"^(#{1,6})\s+(.*)$")


def markdown_to_html(md: str, title: str = "report") -> str:
    lines = md.splitlines()
    body: list[str] = []
    i = 0
    para: list[str] = []

    def flush() -> None:
        if para:
            body.append("<p>" + _inline(" ".join(para)) + "</p>")
            para.clear()

    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        if stripped.startswith("```"):
            flush()
            lang = stripped[3:].strip()
            j = i + 1
            code = []
            while j < len(lines) and not lines[j].strip().startswith("```"):
                code.append(lines[j])
                j += 1
            cls = f' class="language-{html.escape(lang)}"' if lang else ""
            body.append(f"<pre><code{cls}>" + html.escape("\n".join(code)) + "</code></pre>")
            i = j + 1
            continue
        if not stripped:
            flush()
            i += 1
            continue
        m = _HEADING.match(stripped)
        if m:
            flush()
            n = len(m.group(1))
            body.append(f"<h{n}>{_inline(m.group(2))}</h{n}>")
            i += 1
            continue
        m = _IMAGE.match(stripped)
        if m:
            flush()
            alt, src = html.escape(m.group(1)), html.escape(m.group(2), quote=True)
            body.append(f'<figure><img src="{src}" alt="{alt}"><figcaption>{alt}</figcaption></figure>')
            i += 1
            continue
        if stripped.startswith("|") and i + 1 < len(lines) and re.match(r"^\|\s*:?-{3,}", lines[i + 1].strip()):
            flush()
            header = _split_row(stripped)
            aligns = ["r" if c.endswith(":") and not c.startswith(":") else "l" for c in _split_row(lines[i + 1])]
            rows = []
            j = i + 2
            while j < len(lines) and lines[j].strip().startswith("|"):
                rows.append(_split_row(lines[j]))
                j += 1
            t = ["<table>", "<thead><tr>"]
            t += [f'<th class="{a}">{_inline(h)}</th>' for h, a in zip(header, aligns, strict=False)]
            t += ["</tr></thead>", "<tbody>"]
            for r in rows:
                t.append(
                    "<tr>"
                    + "".join(f'<td class="{a}">{_inline(c)}</td>' for c, a in zip(r, aligns, strict=False))
                    + "</tr>"
                )
            t += ["</tbody>", "</table>"]
            body.append("\n".join(t))
            i = j
            continue
        if stripped.startswith("- "):
            flush()
            items = []
            while i < len(lines) and lines[i].strip().startswith("- "):
                items.append(f"<li>{_inline(lines[i].strip()[2:])}</li>")
                i += 1
            body.append("<ul>\n" + "\n".join(items) + "\n</ul>")
            continue
        para.append(stripped)
        i += 1
    flush()
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )
