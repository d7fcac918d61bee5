"""The recording's summary document: the scenario, its declared faults and a table per controller."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from deltaftc.analysis.metrics import episode_metrics, metric
from deltaftc.analysis.timeline import Timeline
from deltaftc.record import EpisodeResult
from deltaftc.viz.recording.events import event_text

SUMMARY_METRICS = ("rms_task_error_after_fault", "max_task_error")


def summary_markdown(sc: Any, results: Mapping[str, EpisodeResult], timelines: Mapping[str, Timeline]) -> str:
    """Markdown: scenario, first fault onset, threshold, the declared fault onsets, and per
    controller its status, actuator detection, isolated channels, sensor decisions and the
    task-error metrics of SUMMARY_METRICS (names, units and formats from the catalogue)."""
    first = next(iter(results.values()), None)
    tf = getattr(sc, "fault_time", None)
    lines = [
        f"## Scenario `{getattr(sc, 'name', '?')}`",
        "",
        str(getattr(sc, "description", "") or ""),
        "",
        f"* plant: **{getattr(sc, 'plant', '?')}**, first fault onset: **{tf if tf is not None else 'none'} s**",
        f"* detection threshold: {list(first.threshold) if first else '-'} N",
    ]
    params = getattr(sc, "plant_params", None)
    if params is not None:
        changed = params.changed()
        what = ", ".join(f"{k} = {v:g}" for k, v in changed.items()) or "none (nominal plant)"
        lines.append(f"* MuJoCo plant parameters changed from the nominal: {what}")
    for f in getattr(getattr(sc, "faults", None), "actuator", ()):
        wins = ", ".join(f"[{a:g}, {b:g})" for a, b in f.active_windows)
        lines.append(f"* actuator fault {f.label!r} ({f.type}, channels {f.channels()}) active on {wins} s")
    if first is not None:
        lines += [f"* {e.t:g} s: {event_text(e)}" for e in timelines[next(iter(results))].onsets]
    cols = [metric(k) for k in SUMMARY_METRICS]
    header = ["controller", "status", "actuator fault detected [s]", "isolated", "sensor faults isolated"]
    header += [m.header.replace("|", "\\|") for m in cols]
    lines += ["", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, r in results.items():
        tl = timelines[name]
        m = episode_metrics(r)
        det = f"{tl.t_detect:.3f}" if tl.t_detect is not None else "-"
        sens = ", ".join(
            f"{d.component} {d.channel or ''} @ {d.t:.3f} s".replace("  ", " ")
            for d in tl.decisions
            if d.cls == "sensor"
        )
        values = [c.format(m.get(c.name)) for c in cols]
        lines.append(
            f"| {name} | {r.status} | {det} | {r.isolated_channels} | {sens or '-'} | " + " | ".join(values) + " |"
        )
    return "\n".join(lines) + "\n"
