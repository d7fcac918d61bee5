"""What a run writes, and reads back: the outputs of `deltaftc run` in one directory.

    metrics.json            per controller: every metric of deltaftc.analysis.metrics (units, too)
    timeseries/<ctrl>.csv   one row per control step
    episodes/<ctrl>.npz     the full record (series + MuJoCo qpos), readable by EpisodeResult.load
    figures/, report.md, report.html    (deltaftc.viz.figures, deltaftc.viz.report)
    recording.rrd           (deltaftc.viz.recording)
    videos/                 (deltaftc.viz.video)
    MUJOCO_LOG.TXT          MuJoCo's own log, where a warning was raised (`mujoco_log`)

`deltaftc run` writes them into a staged folder (deltaftc.viz.outdir: complete, with a
manifest.json, or absent).  For the results of `deltaftc.study.run_all`: `metrics_doc` makes
metrics.json's content, `write_data` writes it with the series (`deltaftc.viz.views.write_run`
writes them with the figures, report, recording and videos); `load_episodes` reads a directory's
episodes (and metrics.json) back.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from deltaftc.analysis.metrics import UNITS, run_metrics
from deltaftc.analysis.timeline import declared_at
from deltaftc.errors import ConfigError
from deltaftc.record import EpisodeResult


def metrics_doc(sc: Any, results: Mapping[str, EpisodeResult]) -> dict[str, Any]:
    """The content of metrics.json: the scenario's identity and, per controller, `run_metrics`."""
    return {
        "scenario": sc.name,
        "source": sc.source,
        "plant": sc.plant,
        "seed": sc.seed,
        "fault_time": sc.fault_time,
        "faulty_channels": sc.faults.faulty_channels(),
        "threshold_N": list(sc.detection.margin),
        "detection": detection_doc(sc.detection),
        "units": UNITS,
        "controllers": {name: _graded(run_metrics(r, sc)) for name, r in results.items()},
        "plant_params": sc.plant_params.as_dict(),
        "plant_params_changed": sc.plant_params.changed(),
        "actuator_faults": actuator_faults_doc(sc.faults),
    }


def detection_doc(d: Any) -> dict[str, Any]:
    """The detector's design as metrics.json states it (fdi/README.md): the threshold beyond the
    fault-free band, how it was obtained, and the uncertainty set the band covers."""
    import dataclasses

    return {
        "threshold_N": list(d.margin),
        "threshold_from": "declared" if d.threshold is not None else "designed false-alarm rate",
        "false_alarm_rate_per_hour": d.false_alarm_rate if d.threshold is None else None,
        "noise_std_N": d.noise_std,
        "unmodelled_N": d.unmodelled,
        "filter_time_s": d.filter_time,
        "hold_time_s": d.hold_time,
        "isolation_window_s": d.isolation_window,
        "clear_time_s": d.clear_time,
        "uncertainty": None if d.uncertainty.is_none else dataclasses.asdict(d.uncertainty),
    }


def _graded(m: dict[str, Any]) -> dict[str, Any]:
    """A controller's metrics, with ``t_unrecoverable`` (s, when it was declared) for an unrecoverable episode."""
    if m.get("status") == "unrecoverable":
        m["t_unrecoverable"] = declared_at(m.get("reason"))
    return m


def actuator_faults_doc(faults: Any) -> list[dict[str, Any]]:
    """Each declared actuator fault (ground truth) with the windows [start, end) it is active on
    (s; end null: to the episode's end)."""
    return [
        {
            "type": f.type,
            "label": f.label,
            "channels": f.channels(),
            "onset": f.onset,
            "windows": [[a, b if math.isfinite(b) else None] for a, b in f.active_windows],
        }
        for f in faults.actuator
    ]


def write_data(out: Path, results: Mapping[str, EpisodeResult], doc: Mapping[str, Any]) -> None:
    """OUT/timeseries/<ctrl>.csv, OUT/episodes/<ctrl>.npz and OUT/metrics.json (`doc`)."""
    for name, r in results.items():
        write_episode_files(out, name, r)
    write_metrics(out, doc)


def write_episode_files(out: Path, name: str, r: EpisodeResult) -> None:
    """One controller's OUT/timeseries/<name>.csv and OUT/episodes/<name>.npz."""
    out = Path(out)
    (out / "timeseries").mkdir(parents=True, exist_ok=True)
    (out / "episodes").mkdir(parents=True, exist_ok=True)
    r.write_csv(out / "timeseries" / f"{name}.csv")
    r.save(out / "episodes" / f"{name}.npz")


def write_metrics(out: Path, doc: Mapping[str, Any]) -> None:
    """OUT/metrics.json."""
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / "metrics.json").write_text(json.dumps(doc, indent=2) + "\n")


def write_figures(
    out: Path,
    results: Mapping[str, EpisodeResult],
    doc: Mapping[str, Any],
    sc: Any,
    robot: Any,
    only: Sequence[str] | None = None,
) -> list[Path]:
    """OUT/figures/*.png, then OUT/report.md and OUT/report.html around them; the PNG paths.
    `only`: just these figures (file stems of deltaftc.viz.figures.FIGURES)."""
    # matplotlib (figures, and the report's captions): imported only when figures are drawn
    from deltaftc.viz import figures, report

    paths = figures.write_all(results, doc, sc, out, robot, only=only)
    report.write_report(doc, sc, out, paths, results=results)
    return paths


MUJOCO_LOG = "MUJOCO_LOG.TXT"
_MJ_LOGFILE_MAX = 1023  # bytes of mjLogConfig.logfile


@contextlib.contextmanager
def mujoco_log(path: Path) -> Iterator[None]:
    """MuJoCo's default log handler appends each warning and error to `path` while the block runs,
    instead of to MUJOCO_LOG.TXT in the working directory (where a path too long for MuJoCo's
    setting: to no file; the message still goes to the console and the episode's reason); the
    previous setting is restored after.  The setting is the process's, for every thread."""
    import mujoco

    previous = mujoco.MjLogConfig.get()
    cfg = mujoco.MjLogConfig.get()
    if len(str(path).encode()) <= _MJ_LOGFILE_MAX:
        cfg.logfile = str(path)
    else:
        cfg.logto_file = False
    cfg.set()
    try:
        yield
    finally:
        previous.set()


def load_episodes(d: Path, names: Sequence[str] | None = None) -> tuple[dict[str, EpisodeResult], dict[str, Any]]:
    """The episodes of a run directory (DIR/episodes/*.npz, or DIR/*.npz) and its metrics.json
    ({} when absent or unreadable), in the metrics' controller order; `names`: only these, in
    this order.  ConfigError for a directory without episodes, an unreadable file or a missing name."""
    d = Path(d)
    ep = d / "episodes" if (d / "episodes").is_dir() else d
    files = sorted(ep.glob("*.npz"))
    if not files:
        raise ConfigError(f"--episodes {d}: no episodes/*.npz found (write them with `deltaftc run --out {d}`)")
    doc: dict[str, Any] = {}
    for cand in (d / "metrics.json", ep.parent / "metrics.json"):
        if cand.is_file():
            with contextlib.suppress(OSError, ValueError):
                doc = json.loads(cand.read_text())
            break
    loaded = {}
    for f in files:
        try:
            r = EpisodeResult.load(f)
        except Exception as exc:  # noqa: BLE001 - a corrupt or foreign file: name it
            raise ConfigError(f"--episodes: cannot read {f} ({type(exc).__name__}: {exc})") from None
        loaded[r.controller] = r
    order = list(doc.get("controllers", {})) or list(loaded)
    order += [n for n in loaded if n not in order]
    if names:
        missing = [n for n in names if n not in loaded]
        if missing:
            raise ConfigError(f"--controllers: no saved episode for {missing} in {ep} (have {sorted(loaded)})")
        order = list(names)
    return {n: loaded[n] for n in order if n in loaded}, doc


def same_trajectory(sc: Any, r: EpisodeResult, tol: float = 1e-3) -> bool:
    """Whether the episode's desired path passes the scenario's accuracy points (the scenario
    file may have changed since the run)."""
    k = np.round(np.asarray(sc.traj_times) / r.dt).astype(int)
    ok = k < r.n
    return bool(ok.any()) and bool(np.all(np.abs(r["p_d"][k[ok]] - np.asarray(sc.traj_points)[ok]) < tol))
