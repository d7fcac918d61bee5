"""The figure of `deltaftc validate`: the MuJoCo plant's acceleration error against the analytical
model over the sampled workspace, per plant variant."""

from __future__ import annotations

import io

import numpy as np

from deltaftc.sim.validate import TAU_MAX, Samples


def validation_png(s: Samples, rel: dict[str, np.ndarray], results: dict) -> bytes:
    """PNG bytes: per plant, the accel relative error over the workspace (top view x-y, side view x-z)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    names = list(rel)
    allv = np.concatenate([rel[v] for v in names])
    lo = max(float(allv.min()), 1e-8)
    norm = LogNorm(vmin=lo, vmax=max(float(allv.max()), lo * 10))
    fig, axes = plt.subplots(2, len(names), figsize=(5.6 * len(names), 9.5), squeeze=False, constrained_layout=True)
    for j, v in enumerate(names):
        order = np.argsort(rel[v])  # worst on top
        e = np.maximum(rel[v][order], lo)
        pp = s.p[order]
        st = results[v]["accel_rel_error"]
        for i, (c, lab) in enumerate(((1, "y"), (2, "z"))):
            ax = axes[i, j]
            sc = ax.scatter(pp[:, 0], pp[:, c], c=e, norm=norm, cmap="viridis", s=18, edgecolors="none")
            ax.set_xlabel("platform x [m]")
            ax.set_ylabel(f"platform {lab} [m]")
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(alpha=0.3)
            view = "top view" if c == 1 else "side view"
            ax.set_title(
                f"{v} plant, {view}: accel rel. error\n"
                f"median {st['median']:.2e}, p95 {st['p95']:.2e}, max {st['max']:.2e}",
                fontsize=10,
            )
    cb = fig.colorbar(sc, ax=axes.ravel().tolist(), shrink=0.8)
    cb.set_label(
        "relative acceleration error  "
        r"$\|\ddot q_{mj} - \ddot q_{model}\| \,/\, \max(\|\ddot q_{mj}\|, 1\,\mathrm{m/s^2})$"
    )
    fig.suptitle(f"MuJoCo plant vs analytical model, {len(s.p)} workspace samples, |τ| ≤ {TAU_MAX:g} N, ||q̇|| ≤ 1 m/s")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()
