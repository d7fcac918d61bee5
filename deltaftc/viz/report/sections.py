"""The report's sections on the inputs: scenario, faults, observer, detection, trajectory and
controllers, and the obstacle clearance of an obstacles scenario."""

from __future__ import annotations

import math
from typing import Any

from deltaftc.analysis.metrics import obstacle_clearances
from deltaftc.sim.fault_kinds import FAULT_KINDS
from deltaftc.viz.report.tables import asdict, fmt_param, params_rows, table


def scenario_section(sc: Any, doc: dict[str, Any]) -> list[str]:
    L = ["## Scenario", ""]
    rows = [
        ["name", str(getattr(sc, "name", doc.get("scenario")))],
        ["source", f"`{getattr(sc, 'source', doc.get('source'))}`"],
        ["description", str(getattr(sc, "description", "")) or "-"],
        ["plant (MuJoCo variant)", str(getattr(sc, "plant", doc.get("plant")))],
        ["duration", f"{fmt_param(getattr(sc, 'duration', None))} s"],
        ["control period dt_control", f"{fmt_param(getattr(sc, 'dt_control', None))} s"],
        ["noise seed", str(getattr(sc, "seed", doc.get("seed")))],
        ["encoder noise std", f"{fmt_param(getattr(sc, 'encoder_noise_std', None))} m"],
        ["actuator saturation", f"±{fmt_param(getattr(sc, 'saturation', None))} N"],
        ["fault onset T_f", f"{fmt_param(doc.get('fault_time'))} s"],
        ["faulty channels", fmt_param(doc.get("faulty_channels"))],
        ["detection threshold", f"{fmt_param(doc.get('threshold_N'))} N"],
    ]
    L += table(["parameter", "value"], rows, ["l", "l"]) + [""]

    faults = getattr(sc, "faults", None)
    L += ["### Faults and disturbance", ""]
    rows = []
    for i, f in enumerate(getattr(faults, "actuator", ()) or ()):
        nu = "abrupt (inf)" if math.isinf(f.nu) else f"{f.nu:g} 1/s"
        if f.type == "expression":
            what = "; ".join(f"delta_tau{j + 1} = `{t}`" for j, t in enumerate(f.texts))
        else:
            what = _fault_definition(f)
        rows.append([str(i + 1), f.type, f.label or "-", f"{f.onset:g} s", nu, what])
    if rows:
        L += table(["#", "type", "label", "onset", "growth nu", "definition"], rows, ["l"] * 6) + [""]
    else:
        L += ["No actuator fault.", ""]
    dist = getattr(faults, "disturbance", None)
    texts = getattr(dist, "texts", ()) if dist is not None else ()
    if texts:
        L += ["Disturbance (always on, N): " + "; ".join(f"d{j + 1} = `{t}`" for j, t in enumerate(texts)), ""]
    else:
        L += ["No disturbance.", ""]

    L += ["### Observer", ""]
    obs = {"type": getattr(sc, "observer_type", "?"), **asdict(getattr(sc, "observer_params", {}))}
    L += table(["parameter", "value"], params_rows(obs), ["l", "l"]) + [""]
    L += ["### Detection", ""]
    L += table(["parameter", "value"], params_rows(asdict(getattr(sc, "detection", {}))), ["l", "l"]) + [""]
    L += trajectory_section(sc)
    return L


def _fault_definition(f: Any) -> str:
    """A one-channel actuator fault in words: its channel and its magnitude key with the key's
    unit (`deltaftc.sim.fault_kinds`: ``rate = 0.5 1/s``, ``value = 20 N``; none for a lock or a
    dropout), then what the kind does."""
    kind = FAULT_KINDS.get(f.type)
    if kind is None:
        return f"channel {f.channel}: value = {f.value:g}"
    p = kind.magnitude_param
    return f"channel {f.channel}" + (f": {p.shown(f.value)}" if p is not None else "") + f" ({kind.description})"


def trajectory_section(sc: Any) -> list[str]:
    info = getattr(sc, "trajectory_info", {}) or {}
    L = ["### Trajectory", "", f"Mode: `{info.get('mode', 'points')}`.", ""]
    if info.get("mode") == "obstacles":
        rows = [[k, fmt_param(info[k])] for k in ("z0", "margin", "buffer", "hold", "duration", "length") if k in info]
        L += table(["parameter", "value (m, s)"], rows, ["l", "l"]) + [""]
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
            L += table(["point", "t (s)", "x (mm)", "y (mm)", "z (mm)"], rows) + [""]
        else:
            L += [f"{len(times)} accuracy points from t = {times[0]:.3f} s to {times[-1]:.3f} s.", ""]
    return L


def controllers_section(sc: Any, doc: dict[str, Any], results: dict[str, Any] | None) -> list[str]:
    L = ["## Controllers", ""]
    specs = {c.name: c for c in getattr(sc, "controllers", ())}
    for name in doc.get("controllers", {}):
        spec = specs.get(name)
        params = None
        if results is not None and name in results:
            params = (getattr(results[name], "extra", {}) or {}).get("controller_params")
        if params is None and spec is not None:
            params = asdict(spec.params)
        ctype = spec.type if spec is not None else name
        L += [f"### {name} (type `{ctype}`)", ""]
        if params:
            L += table(["parameter", "value"], params_rows(params), ["l", "l"]) + [""]
        else:
            L += ["No parameters.", ""]
    return L


def clearance_section(sc: Any, results: dict[str, Any] | None) -> list[str]:
    """Obstacles mode: how close each end-effector path came to an obstacle (figure 7's numbers)."""
    if not results:
        return []
    clear = obstacle_clearances(results, sc)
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
        *table(["controller", "min clearance (mm)", "obstacle", "at t (s)", "verdict"], rows),
        "",
    ]
