"""A campaign's figures: box plots of the criteria, the CDF of the detection delay and the
success rate by fault type, fault class, sensor fault and number of faults, where the campaign
has them (PNG files in ``DIR/figures``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from deltaftc.analysis.metrics import metric
from deltaftc.campaign.summary import GROUPINGS, RAN


def write_figures(rows: list[dict[str, Any]], doc: dict[str, Any], out: Path) -> list[Path]:
    """Draw the figures of a campaign's rows and summary ``doc`` into ``out/figures``; their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    ctrls = list(doc["controllers"])
    paths = []

    fig, axes = plt.subplots(1, 4, figsize=(16, 4.2 + 0.12 * max(0, len(ctrls) - 4)))
    for ax, key in zip(axes, ("ITAE", "ITASE", "IASE", "rms_error_after_fault"), strict=True):
        unit = metric(key).unit.replace("^2", "²")
        data = [
            [float(r[key]) for r in rows if r["controller"] == c and r["status"] == "ok" and r.get(key) is not None]
            for c in ctrls
        ]
        labels = [f"{c} (n={len(d)})" for c, d in zip(ctrls, data, strict=True)]
        keep = [i for i, d in enumerate(data) if d]
        if keep:
            ax.boxplot([data[i] for i in keep], tick_labels=[labels[i] for i in keep], whis=(5, 95), showfliers=True)
            if all(min(data[i]) > 0 for i in keep):
                ax.set_yscale("log")
            ax.tick_params(axis="x", labelrotation=35, labelsize=8)
            for t in ax.get_xticklabels():
                t.set_horizontalalignment("right")
        if key == "rms_error_after_fault" and "rms_error_after_fault" in doc["success_bounds"]:
            ax.axhline(doc["success_bounds"][key], color="tab:red", ls="--", lw=1, label="success bound")
            ax.legend(loc="best", fontsize=8)
        ax.set_title(f"{key} [{unit}]" if key != "rms_error_after_fault" else f"RMS error after fault [{unit}]")
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(f"Campaign {doc['campaign']}: criteria per controller (episodes with status ok; whiskers 5-95 %)")
    fig.tight_layout()
    p = fig_dir / "criteria_box.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)

    fig, ax = plt.subplots(figsize=(7, 4.5))
    styles = ["-", "--", "-.", ":"]
    for j, c in enumerate(ctrls):
        rs = [r for r in rows if r["controller"] == c and r["status"] in RAN and r.get("fault_onset") is not None]
        d = np.sort([1e3 * float(r["detection_delay"]) for r in rs if r.get("detection_delay") is not None])
        if len(rs) and len(d):
            y = np.arange(1, len(d) + 1) / len(rs)
            ax.step(
                np.concatenate([[0.0], d]),
                np.concatenate([[0.0], y]),
                where="post",
                ls=styles[j % len(styles)],
                lw=max(1.0, 2.6 - 0.5 * j),  # the detector is shared: identical curves stay visible
                label=f"{c} ({100 * len(d) / len(rs):.0f}% detected)",
            )
    ax.set_xlabel("detection delay [ms]")
    ax.set_ylabel("fraction of episodes (undetected never reach 1)")
    ax.set_ylim(0, 1.02)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower right", fontsize=9)
    else:
        ax.text(0.5, 0.5, "no detection", ha="center", va="center", transform=ax.transAxes)
    ax.set_title(f"Campaign {doc['campaign']}: CDF of the detection delay")
    fig.tight_layout()
    p = fig_dir / "detection_delay_cdf.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)

    for key, name in (
        ("by_fault_type", "success_by_fault_type"),
        ("by_fault_class", "success_by_fault_class"),
        ("by_sensor_fault", "success_by_sensor_fault"),
        ("by_fault_count", "success_by_fault_count"),
    ):
        p = _success_bars(plt, doc, key, ctrls, fig_dir / f"{name}.png")
        if p is not None:
            paths.append(p)
    return paths


def _success_bars(plt: Any, doc: dict[str, Any], key: str, ctrls: list[str], path: Path) -> Path | None:
    """Bar chart of the success rate per group of ``doc[key]`` (a summary grouping) and controller;
    None when the campaign has no such groups."""
    bt = doc.get(key) or {}
    groups = list(next(iter(bt.values()), {}))
    if not groups:
        return None
    fig, ax = plt.subplots(figsize=(max(8.0, 1.1 * len(groups) + 2), 4.2))
    w = 0.8 / max(1, len(ctrls))
    x = np.arange(len(groups))
    for j, c in enumerate(ctrls):
        vals = [100 * (bt[c][t]["success_rate"] or 0.0) if t in bt[c] else 0.0 for t in groups]
        ax.bar(x + (j - (len(ctrls) - 1) / 2) * w, vals, w, label=c)
    first = bt[ctrls[0]]
    ax.set_xticks(x, [f"{t.replace(' ', chr(10))}\n(n={first[t]['episodes'] if t in first else 0})" for t in groups])
    ax.set_ylabel("success rate [%]")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=9)
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_title(f"Campaign {doc['campaign']}: success rate by {GROUPINGS[key][0]}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
