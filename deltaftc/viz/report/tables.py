"""The report's tables: metric values to SIG_DIGITS significant digits (and back), the metrics
table (unit, description and best value from the metrics catalogue), the structured metrics,
and parameter tables."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from deltaftc.analysis.metrics import METRIC, Better
from deltaftc.viz.report.markdown import split_row

SIG_DIGITS = 5
REL_TOL = 0.5 * 10.0 ** (1 - SIG_DIGITS)  # worst-case relative rounding error of the table (5e-5)
MISSING = "-"  # table cell of a metric that is undefined (None in metrics.json)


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
    """The metric's unit from the catalogue, else from metrics.json's unit table."""
    m = METRIC.get(key)
    return m.unit if m is not None else units.get(key, "")


def _description(key: str) -> str:
    m = METRIC.get(key)
    return m.description if m is not None else ""


def _lower_is_better(key: str) -> bool:
    m = METRIC.get(key)
    return m is not None and m.better is Better.LOWER


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def table(header: list[str], rows: list[list[str]], align: list[str] | None = None) -> list[str]:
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
    """Markdown lines: one row per metric, one column per controller (bold: the best among the
    controllers that finished ``ok``; one that stopped early is never marked best)."""
    ctrls = doc.get("controllers", {})
    names = list(ctrls)
    finished = [ctrls[n].get("status") == "ok" for n in names]
    units = doc.get("units", {})
    rows = [["status", "", ""] + [str(ctrls[n].get("status", "?")) for n in names]]
    for key in metric_keys(doc):
        vals = [ctrls[n].get(key) for n in names]
        cells = [fmt_number(v) for v in vals]
        if _lower_is_better(key):
            finite = [v for v, ok in zip(vals, finished, strict=True) if ok and isinstance(v, (int, float))
                      and not isinstance(v, bool) and math.isfinite(v)]  # fmt: skip
            if len(finite) >= 2:
                best = min(finite)
                cells = [f"**{c}**" if v == best and ok else c for c, v, ok in zip(cells, vals, finished, strict=True)]
        rows.append([f"`{key}`", _unit(key, units), _description(key)] + cells)
    return table(["metric", "unit", "definition"] + names, rows, ["l", "l", "l"] + ["r"] * len(names))


def parse_metrics_table(md: str) -> dict[str, dict[str, Any]]:
    """Read the metrics table of a report back: {controller: {metric: value}} (for tests)."""
    lines = md.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| metric | unit | definition |"))
    header = split_row(lines[start])
    names = header[3:]
    out: dict[str, dict[str, Any]] = {n: {} for n in names}
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        cells = split_row(line)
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
        if _description(key):
            L += [_description(key) + ".", ""]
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
                L += table(["controller"] + cols, rows, ["l"] * (len(cols) + 1)) + [""]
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


def fmt_param(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt_param(x) for x in v) + "]"
    return str(v)


def params_rows(d: dict[str, Any]) -> list[list[str]]:
    return [[f"`{k}`", fmt_param(v)] for k, v in d.items()]


def asdict(p: Any) -> dict[str, Any]:
    if dataclasses.is_dataclass(p) and not isinstance(p, type):
        return {f.name: getattr(p, f.name) for f in dataclasses.fields(p)}
    return dict(p) if isinstance(p, dict) else {"value": p}
