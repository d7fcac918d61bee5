"""compare.md and fronts.png of `deltaftc compare` (`deltaftc.compare.fronts.run_fronts`'s document)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["fronts_markdown", "fronts_png"]


def _f(x: Any, fmt: str = "{:.3g}") -> str:
    return "-" if x is None else fmt.format(x)


def _ci(q: dict[str, Any], fmt: str = "{:.3g}") -> str:
    med, ci = q.get("median"), q.get("ci95")
    if med is None:
        return "-"
    return f"{fmt.format(med)} [{fmt.format(ci[0])}, {fmt.format(ci[1])}]" if ci else fmt.format(med)


def fronts_markdown(doc: dict[str, Any]) -> list[str]:
    src = doc["source"]
    what = "the scenario" if src["kind"] == "scenario" else f"the first {src['episodes']} episodes of the campaign"
    out = [
        f"# Effort-performance fronts: {src['kind']} `{src['name']}`",
        "",
        f"Each controller at gain scales {', '.join(f'{s:g}' for s in doc['scales'])} (its closed-loop poles moved by "
        f"the factor; controllers/tuning.py `scaled_params`) on {what}.  Bandwidth: measured on the plant "
        "(geometric mean at 1 mm and 3 mm reference sines).  Criteria: median over the episodes that ran, an "
        "episode that stopped itself early held at its last error to the horizon (a diverged one at the 0.6 m workspace bound); [95 % interval of the median] over "
        "a campaign's draws.",
        "",
        "## Verdicts (proposed against each rival, on ITAE against control total variation)",
        "",
        "| proposed | rival | role | verdict | common TV range [N] | ITAE ratio proposed / rival |"
        + (" paired ITAE win rate by scale |" if src["kind"] == "campaign" else ""),
        "|---|---|---|---|---|---|" + ("---|" if src["kind"] == "campaign" else ""),
    ]
    if doc.get("note"):
        out += [f"| - | - | - | {doc['note']} | - | - |" + (" - |" if src["kind"] == "campaign" else "")]
    for v in doc["verdicts"]:
        verdict = v["verdict"]
        if verdict == "crossing":
            verdict += " at TV " + ", ".join(f"{x:.0f} N" for x in v["crossing_tv"])
        rng = v.get("common_tv")
        ratio = v.get("itae_ratio_range")
        cells = [f"`{v['proposed']}`", f"`{v['rival']}`", v["role"], f"**{verdict}**",
                 f"{rng[0]:.0f} - {rng[1]:.0f}" if rng else "-",
                 f"{ratio[0]:.2f} - {ratio[1]:.2f}" if ratio else "-"]  # fmt: skip
        if src["kind"] == "campaign":
            w = v.get("paired_itae_win_rate_by_scale", {})
            cells.append("; ".join(
                f"{k}: {100 * x['rate']:.0f} % [{100 * x['ci95'][0]:.0f}, {100 * x['ci95'][1]:.0f}]"
                for k, x in w.items() if x["rate"] is not None))  # fmt: skip
        out.append("| " + " | ".join(cells) + " |")
    out += [
        "",
        "*dominates*: lower ITAE at every control TV of the common range; *dominated*: higher everywhere; "
        "*crossing*: the fronts cross; *equal*: the same front; *no common range*: the TV ranges do not overlap.",
        "",
        "## The fronts",
        "",
        "| controller | scale | bandwidth [rad/s] (1 mm / 3 mm) | noise gain [N/mm] | ITAE | ITASE | IASE | control TV [N] "
        "| peak force [N] | saturated | HF effort [N^2] | ok / diverged / unrecoverable / error |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, pts in doc["fronts"].items():
        for p in pts:
            bws = " / ".join(_f(x, "{:.0f}") for x in p["bandwidths"].values())
            st = p["status"]
            mark = "" if p["on_front"] else " (off the front)"
            out.append(
                f"| `{name}` | {p['scale']:g} | {_f(p['bandwidth'], '{:.0f}')} ({bws}) | "
                f"{_f(None if p['noise_gain'] is None else 1e-3 * p['noise_gain'], '{:.1f}')} | "
                f"{_ci(p['ITAE'])} | {_ci(p['ITASE'])} | {_ci(p['IASE'])} | {_ci(p['control_tv'], '{:.0f}')} | "
                f"{_ci(p['peak_force'], '{:.1f}')} | {_ci(p['saturated_fraction'], '{:.3f}')} | "
                f"{_ci(p['control_hf_power'])} | {st['ok']} / {st['diverged']} / {st['unrecoverable']} / "
                f"{st['error']}{mark} |"
            )
    if doc.get("skipped"):
        out += ["", "Not compared: " + "; ".join(f"`{k}` ({v})" for k, v in doc["skipped"].items()) + "."]
    return out


def fronts_png(doc: dict[str, Any], path: Path) -> None:
    """ITAE against control TV (one curve per controller, the scales marked) and ITAE against the
    measured bandwidth."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    for name, pts in doc["fronts"].items():
        on = [p for p in pts if p["on_front"] and p["ITAE"]["median"] and p["control_tv"]["median"]]
        if not on:
            continue
        tv = [p["control_tv"]["median"] for p in on]
        itae = [p["ITAE"]["median"] for p in on]
        (line,) = ax1.plot(tv, itae, "o-", label=name)
        for p, x, y in zip(on, tv, itae, strict=True):
            ax1.annotate(f"{p['scale']:g}", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7,
                         color=line.get_color())  # fmt: skip
        bw = [(p["bandwidth"], p["ITAE"]["median"]) for p in on if p["bandwidth"]]
        if bw:
            ax2.plot(*zip(*bw, strict=True), "o-", color=line.get_color(), label=name)
    for ax, xlabel in ((ax1, "control total variation TV(tau_sat) [N]"), (ax2, "measured bandwidth [rad/s]")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("ITAE [m s²] (median)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    src = doc["source"]
    ax1.set_title(f"{src['kind']} {src['name']}: effort-performance fronts (labels: gain scale)")
    ax2.set_title("ITAE against the bandwidth measured on the plant")
    fig.savefig(path, dpi=110)
    plt.close(fig)
