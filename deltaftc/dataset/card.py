"""The data card of a dataset and its train/test split.

Split: runs are grouped by *plant draw* -- the drawn plant variant and parameters of their
episode (``param_*`` columns); a group goes to ``test`` when the CRC32 of (campaign seed, group key)
falls in the lowest `test_fraction` of its range, else to ``train``.  Every run of an episode, and
every episode of one plant draw, lands in the same split: no plant draw is in both (a campaign
without plant draws has one group per episode: its noise seed and faults).

Baseline: the built-in residual-threshold detector (`deltaftc.fdi.detection`, decisions by
`deltaftc.fdi.actuator`) ran inside every episode; its decisions against the ground truth, pooled
over the *test* split per controller, are `deltaftc.campaign.scorecard.diagnosis_scorecard` -- the
row a learned diagnosis trained on ``train`` is compared with.
"""

from __future__ import annotations

import json
import math
import zlib
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from deltaftc.campaign.scorecard import diagnosis_scorecard
from deltaftc.campaign.spec import CampaignSpec, json_default
from deltaftc.dataset.frame import SIGNAL_GROUPS, column_doc


def _version() -> str:
    try:
        return version("deltaftc")
    except PackageNotFoundError:  # a source tree that is not installed
        return "unknown"


RAN = ("ok", "diverged", "unrecoverable")  # runs whose episode ran (an error or crash did not)


def plant_key(columns: dict[str, Any]) -> str:
    """The plant draw of an episode's drawn columns: variant and parameters (noise and faults
    when nothing of the plant is drawn, so that each such episode is its own group)."""
    params = {k: v for k, v in sorted(columns.items()) if k.startswith("param_")}
    if not params:
        return json.dumps({"plant": columns.get("plant"), "seed": columns.get("seed")}, default=json_default)
    return json.dumps({"plant": columns.get("plant"), **params}, sort_keys=True, default=json_default)


def assign_splits(spec: CampaignSpec, payloads: list[dict[str, Any]], test_fraction: float) -> dict[int, str]:
    """Episode index -> "train" / "test" (module docstring); at least one episode in each when
    there are two or more plant draws."""
    keys = {p["index"]: plant_key(p["columns"]) for p in payloads}
    u = {k: zlib.crc32(f"{spec.seed}:{k}".encode()) / 2**32 for k in set(keys.values())}
    test = {k for k, x in u.items() if x < test_fraction}
    if len(u) >= 2 and not test:
        test = {min(u, key=u.get)}
    if len(u) >= 2 and test == set(u):
        test.discard(max(u, key=u.get))
    return {i: "test" if k in test else "train" for i, k in keys.items()}


def _clean(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_clean(v) for v in x]
    return x


def build_card(spec: CampaignSpec, rows: list[dict[str, Any]], test_fraction: float, wall_s: float,
               workers: int) -> dict[str, Any]:  # fmt: skip
    """The data card (module docstring): what the dataset holds, how it was split and its baseline."""
    splits: dict[str, Any] = {}
    for s in ("train", "test"):
        rs = [r for r in rows if r["split"] == s]
        eps = sorted({r["episode"] for r in rs})
        splits[s] = {
            "runs": len(rs),
            "episodes": eps,
            "noise_seeds": sorted({int(r["seed"]) for r in rs if r.get("seed") is not None}),
            "plant_draws": len({plant_key({k: v for k, v in r.items() if k in ("plant", "seed") or k.startswith("param_")}) for r in rs}),
            "periods": int(sum(int(r.get("periods") or 0) for r in rs)),
            "statuses": {st: sum(r["status"] == st for r in rs) for st in sorted({r["status"] for r in rs})},
        }  # fmt: skip
    controllers = list(spec.controllers)
    baseline = {}
    for c in controllers:
        test = [r for r in rows if r["split"] == "test" and r["controller"] == c]
        baseline[c] = {"detector": "built-in residual-threshold detector (deltaftc.fdi.detection)",
                       "split": "test", "runs": len(test), "scorecard": diagnosis_scorecard(test, RAN)}  # fmt: skip
    return _clean(
        {
            "name": spec.name,
            "campaign_source": spec.source,
            "scenario": spec.scenario_path,
            "spec_digest": spec.digest,
            "campaign_seed": spec.seed,
            "deltaftc_version": _version(),
            "episodes": spec.episodes,
            "duration_s": spec.duration,
            "controllers": controllers,
            "layout": {
                "data": "data/split=<train|test>/run=<run id>/part.parquet (hive partitioning), one row per control period",
                "runs": "runs.parquet: one row per run (episode x controller): drawn parameters, status, reason, "
                "traceback, metrics, scorecard entries, declared_faults",
                "run_id": "e<episode:06d>-<controller>",
            },
            "split_rule": "by plant draw (variant + drawn parameters; CRC32 of campaign seed and draw); "
            f"test fraction {test_fraction}; no plant draw in both splits",
            "splits": splits,
            "signals": {g: list(s) for g, s in SIGNAL_GROUPS.items()},
            "columns": column_doc(),
            "baseline": baseline,
            "export": {"wall_s": round(wall_s, 2), "workers": workers},
        }
    )


def write_card(out: Path, spec: CampaignSpec, rows: list[dict[str, Any]], test_fraction: float, wall_s: float,
               workers: int) -> dict[str, Any]:  # fmt: skip
    """datacard.json and datacard.md in `out`; returns the card."""
    card = build_card(spec, rows, test_fraction, wall_s, workers)
    (out / "datacard.json").write_text(json.dumps(card, indent=2, default=json_default) + "\n")
    (out / "datacard.md").write_text(card_markdown(card))
    return card


def _pct(p: dict[str, Any] | None) -> str:
    if not p or p.get("rate") is None:
        return "n/a"
    ci = p.get("ci95") or [None, None]
    return f"{100 * p['rate']:.1f} % ({p['k']}/{p['n']}; 95 % [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}])"


def _ms(s: dict[str, Any]) -> str:
    if not s or s.get("median") is None:
        return "n/a"
    return f"{1e3 * s['median']:.0f} ms (p95 {1e3 * s['p95']:.0f} ms)"


def card_markdown(card: dict[str, Any]) -> str:
    """The data card as Markdown."""
    lines = [
        f"# Dataset `{card['name']}`",
        "",
        f"Campaign `{card['campaign_source']}` (scenario `{card['scenario']}`), spec digest `{card['spec_digest']}`, "
        f"campaign seed {card['campaign_seed']}, deltaftc {card['deltaftc_version']}: {card['episodes']} episodes of "
        f"{card['duration_s']} s, controllers {', '.join(card['controllers'])}.",
        "",
        f"Layout: {card['layout']['data']}; {card['layout']['runs']}.  Split: {card['split_rule']}.",
        "",
        "| split | runs | episodes | plant draws | periods | statuses |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for s, d in card["splits"].items():
        st = ", ".join(f"{k} {v}" for k, v in d["statuses"].items())
        lines.append(f"| {s} | {d['runs']} | {len(d['episodes'])} | {d['plant_draws']} | {d['periods']} | {st} |")
    lines += ["", "## Baseline: the built-in residual-threshold detector on the test split", ""]
    lines += ["| controller | runs | false-alarm runs | detectable faults detected | isolated exactly | delay from onset |",
              "|---|---:|---|---|---|---|"]  # fmt: skip
    for c, b in card["baseline"].items():
        sc = b["scorecard"]
        lines.append(f"| `{c}` | {b['runs']} | {_pct(sc['false_alarm_episodes'])} | {_pct(sc['detected'])} | "
                     f"{_pct(sc['isolation_exact'])} | {_ms(sc['delay_from_onset'])} |")  # fmt: skip
    lines += ["", "## Columns", "", "| column | unit | meaning |", "|---|---|---|"]
    for k, d in card["columns"].items():
        lines.append(f"| `{k}` | {d['unit']} | {d['meaning']} |")
    return "\n".join(lines) + "\n"
