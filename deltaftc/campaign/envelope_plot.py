"""envelope.png: the fault-tolerance envelope of `deltaftc.campaign.envelope` (magnitude x onset, per
channel), one line per controller in the palette of `deltaftc.viz.style`.

One row per fault family searched, one panel per channel: x is the fault onset T_f, y the largest
magnitude that succeeded (the lower end of the final bracket, marker and line); a vertical bar
reaches up to the bracket's upper end (the smallest magnitude that failed).  A bias row shows both
signs: +|b| above zero, -|b| below, so the band between a controller's two lines is where it meets the
criterion.  A growth row (the fastest growth rate nu that succeeded at the scenario fault's own
magnitude) has a log axis, abrupt drawn at the top.  A triangle marks a cell that succeeded at
the top of its range (the envelope reaches at least that), a cross one that failed at its mildest
value (without the fault; for a growth cell at the slowest growth, drawn below the axis' range);
hollow circles the values that succeeded above a cell's first failure (success not monotone there).  Controllers
named ``ftc_*`` are solid lines, the others dashed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from deltaftc.campaign.envelope_report import criterion_text, envelope_cells
from deltaftc.viz.style import controller_colors

NU_FLOOR = 0.6  # 1/s: below the growth search's range (its cells that fail at the slowest growth)
_TITLES = {"bias": "bias b [N]", "loe": "loss of effectiveness k", "expression": "expression scale"}


def _rows(doc: dict[str, Any]) -> list[tuple[str, list[tuple[str, Any]]]]:
    """(row label, [(quantity, channel)]) per family searched."""
    out = []
    g = doc["grid"]
    for fam in g["families"]:
        panels = [("magnitude", ch) for ch in g["channels"][fam]]
        if g["growth"] and g["growth"]["family"] == fam:
            panels += [("nu", ch) for ch in g["growth"]["channels"]]
        out.append((fam, panels))
    return out


def _y(c: dict[str, Any], key: str, top_nu: float) -> float | None:
    v = c[key]
    if v is None:
        return None
    return top_nu if v == "inf" else float(v)


def plot_envelope(doc: dict[str, Any], path: str | Path, dpi: int = 110) -> Path:
    """Draw ``doc`` (envelope.json's document) into ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    rows = _rows(doc)
    ncols = max(len(p) for _, p in rows)
    fig, axes = plt.subplots(
        len(rows), ncols, figsize=(4.6 * ncols, 3.4 * len(rows) + 1.2), squeeze=False, constrained_layout=True
    )
    ctrls = doc["controllers"]
    colors = controller_colors(ctrls)
    ons = doc["grid"]["onsets_s"]
    span = (max(ons) - min(ons)) or 1.0
    jitter = {c: (i - (len(ctrls) - 1) / 2) * 0.018 * span for i, c in enumerate(ctrls)}
    nu_max = float(doc["grid"]["ranges"]["nu"][1])
    top_nu = nu_max * 3.0  # where "abrupt" is drawn
    for r, (fam, panels) in enumerate(rows):
        for k in range(ncols):
            ax = axes[r][k]
            if k >= len(panels):
                ax.set_visible(False)
                continue
            quantity, ch = panels[k]
            signs = (1, -1) if fam == "bias" and quantity == "magnitude" else (None,)
            reach = 0.0  # the largest |value| drawn (sets a magnitude panel's y range)
            for c in ctrls:
                style = "-" if c.startswith("ftc_") else "--"
                for sign in signs:
                    m = {"controller": c, "family": fam, "quantity": quantity, "channel": ch}
                    if sign is not None:
                        m["sign"] = sign
                    cells = sorted(envelope_cells(doc, **m), key=lambda x: x["onset"])
                    if not cells:
                        continue
                    s = sign or 1
                    xs = [x["onset"] + jitter[c] for x in cells]
                    floor = NU_FLOOR if quantity == "nu" else 0.0  # where "fails at the mildest value" is drawn
                    lo = [
                        floor if x["largest_success"] is None else s * _y(x, "largest_success", top_nu) for x in cells
                    ]
                    ax.plot(xs, lo, style, color=colors[c], lw=1.5, marker="o", ms=4)
                    for x, y, cell in zip(xs, lo, cells, strict=True):
                        hi = _y(cell, "smallest_failure", top_nu)
                        reach = max(reach, abs(y), hi or 0.0)
                        if cell["status"] == "bracketed" and hi is not None:
                            ax.vlines(x, y, s * hi, color=colors[c], lw=3, alpha=0.35)
                        if cell["status"] == "beyond_range":
                            ax.plot(x, y, marker="^" if s > 0 else "v", color=colors[c], ms=8)
                        if cell["status"] == "fails_at_mildest":
                            ax.plot(x, y, marker="x", color=colors[c], ms=8, mew=2)
                        for v in cell["non_monotone_at"]:  # also succeeded, above the first failure
                            yv = s * (top_nu if v == "inf" else float(v))
                            reach = max(reach, abs(yv))
                            ax.plot(x, yv, marker="o", mfc="none", mec=colors[c], ms=7, mew=1.5, ls="none")
            if quantity == "nu":
                ax.set_yscale("log")
                ax.set_ylim(NU_FLOOR / 1.4, top_nu * 1.6)
                ax.axhline(nu_max, color="0.6", lw=0.8, ls=":")
                ax.text(min(ons), top_nu, "abrupt", va="bottom", fontsize=8, color="0.35")
                at = doc["grid"]["growth"]["at"]
                ax.set_ylabel("fastest growth rate nu [1/s]")
                title = f"growth at {fam} {at:g}"
            else:
                ax.set_ylabel(_TITLES[fam] + (" (- / + separately)" if fam == "bias" else ""))
                title = _TITLES[fam].split(" [")[0]
                if fam == "bias":
                    ax.axhline(0.0, color="0.4", lw=0.8)
                top = doc["grid"]["ranges"][fam][1]
                ymax = min(top, reach) * 1.12 or top
                ax.set_ylim(-ymax if fam == "bias" else 0.0, ymax)
                if reach >= top:  # the top of the searched range is in view
                    ax.axhline(top, color="0.6", lw=0.8, ls=":")
                    if fam == "bias":
                        ax.axhline(-top, color="0.6", lw=0.8, ls=":")
            ax.set_title(f"{title}, {'all channels' if ch == 'all' else f'channel {ch}'}", fontsize=10)
            ax.set_xlabel("fault onset T_f [s]")
            ax.set_xticks(ons)
            ax.grid(True, alpha=0.3)
    handles = [
        Line2D([], [], color=colors[c], ls="-" if c.startswith("ftc_") else "--", marker="o", label=c) for c in ctrls
    ]
    handles += [
        Line2D([], [], color="0.3", marker="^", ls="none", label="succeeds at the top of the range"),
        Line2D(
            [],
            [],
            color="0.3",
            marker="x",
            ls="none",
            mew=2,
            label="fails at the mildest value (no fault / slowest growth)",
        ),
        Line2D([], [], color="0.3", lw=3, alpha=0.35, label="bracket (up to the smallest failure)"),
        Line2D(
            [],
            [],
            color="0.3",
            marker="o",
            mfc="none",
            ms=7,
            ls="none",
            label="also succeeded, above the first failure",
        ),
    ]
    b = criterion_text(doc["criterion"]["bounds"])
    nu = "inf (abrupt)" if doc["grid"]["nu"] == "inf" else f"{doc['grid']['nu']:g}"
    fig.suptitle(
        f"Fault-tolerance envelope, scenario {doc['scenario']}: largest fault with success ({b}); "
        f"faults grow at nu = {nu} 1/s, seed {doc['seed']}; {doc['episodes']['run']} episodes",
        fontsize=11,
    )
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 5), fontsize=9)
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
