"""`export_dataset`: run a campaign spec's episodes and write them as a labelled Parquet dataset.

The episodes are the campaign's own (`deltaftc.campaign.draws.episode_payloads`: the same drawn
plant, faults and noise as `deltaftc campaign`), run on its local worker processes
(`deltaftc.campaign.executors.run_local`: a dead or hung worker costs its episode a retry, then a
``crashed`` run), each worker writing its runs' tables itself (`export_task`).  Layout of DIR:

    data/split=<train|test>/run=<run id>/part.parquet   one row per control period (`frame.run_table`)
    runs.parquet                                        one row per run: drawn parameters, status, reason,
                                                        traceback, every metric and the scorecard entries
    datacard.json, datacard.md                          columns and units, splits, seeds, the spec digest,
                                                        the baseline row (`card`)

A run is one (episode, controller); its id is ``e<episode:06d>-<controller>``.  The split is by
plant draw (`card.assign_splits`), so no plant draw is in both.  A controller, observer or
detector that raises ends its run as ``error`` with the traceback in runs.parquet; the export
goes on.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import socket
import sys
import time
import traceback
import warnings
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
from tqdm import tqdm

from deltaftc.analysis.metrics import episode_metrics
from deltaftc.campaign.draws import episode_payloads
from deltaftc.campaign.executors import run_local
from deltaftc.campaign.spec import CampaignSpec, load_campaign
from deltaftc.campaign.store import rows_table
from deltaftc.dataset.card import assign_splits, write_card
from deltaftc.dataset.frame import fault_list, run_table
from deltaftc.engine.episode import run_episode
from deltaftc.errors import ConfigError
from deltaftc.model.robot import DeltaRobot
from deltaftc.scenario.scenario import parse_scenario
from deltaftc.scenario.trajectory import shared_reference
from deltaftc.sim import mjcf
from deltaftc.sim.plant import Plant

TASK = "deltaftc.dataset.export:export_task"  # what a campaign worker calls (`deltaftc.campaign.worker.run_task`)


def run_id(episode: int, controller: str) -> str:
    return f"e{episode:06d}-{controller}"


def export_task(p: dict[str, Any]) -> dict[str, Any]:
    """A worker's unit: run episode p["index"] for every controller of p and write each run's table
    under p["out"]; returns the runs' rows.  Never raises."""
    worker = f"{socket.gethostname()}:{os.getpid()}"
    i = p["index"]
    try:
        robot = DeltaRobot.default()
        sc = parse_scenario(p["scenario"], p["source"], robot)
        sc = dataclasses.replace(sc.with_controllers(p["controllers"]), duration=float(p["duration"]))
        ref, model = shared_reference(sc, robot), mjcf.build_model(sc.plant, sc.plant_params)
    except Exception as exc:  # noqa: BLE001 - recorded, the export goes on
        why = f"episode set-up failed: {type(exc).__name__}: {exc}"
        tb = traceback.format_exc()
        rows = [_fail(i, c, "error", why, tb) for c in p["controllers"]]
        return {"index": i, "worker": worker, "rows": rows}
    rows = []
    for cspec in sc.controllers:
        rid = run_id(i, cspec.name)
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # overflow in a diverging loop is a result
                r = run_episode(sc, cspec, seed=sc.seed, robot=robot, reference=ref, plant=Plant(sc.plant, model=model))
                m = episode_metrics(r)
            folder = Path(p["out"]) / "data" / f"split={p['split']}" / f"run={rid}"
            folder.mkdir(parents=True, exist_ok=True)
            tmp = folder / ".part.parquet.tmp"
            pq.write_table(run_table(r, sc, i), tmp, compression="zstd")
            os.replace(tmp, folder / "part.parquet")
            row = {"run_id": rid, "controller": cspec.name, **m, "periods": r.n, "engine": r.extra.get("engine"),
                   "traceback": None, "declared_faults": fault_list(sc)}  # fmt: skip
        except Exception as exc:  # noqa: BLE001 - a component's failure ends its run, never the export
            row = _fail(i, cspec.name, "error", f"{type(exc).__name__}: {exc}", traceback.format_exc())
        row["wall_time_s"] = time.perf_counter() - t0
        rows.append(row)
    return {"index": i, "worker": worker, "rows": rows}


def _fail(i: int, controller: str, status: str, reason: str, tb: str | None) -> dict[str, Any]:
    return {"run_id": run_id(i, controller), "controller": controller, "status": status, "reason": reason,
            "traceback": tb, "periods": 0}  # fmt: skip


@dataclasses.dataclass
class ExportOutcome:
    out: Path
    runs: int
    failed: int
    wall_s: float
    card: dict[str, Any]


def export_dataset(
    spec: CampaignSpec | str | Path,
    out: str | Path,
    workers: int = 1,
    controllers: list[str] | None = None,
    episodes: int | None = None,
    test_fraction: float = 0.2,
    overwrite: bool = False,
    quiet: bool = True,
) -> ExportOutcome:
    """Run the spec's episodes with `controllers` (default: the spec's first) and write the
    dataset into `out` (module docstring).  `out` must be new or empty, or a dataset with
    ``overwrite``."""
    if not isinstance(spec, CampaignSpec):
        spec = load_campaign(spec)
    if episodes is not None:
        spec = spec.with_episodes(episodes)
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if not 0.0 < test_fraction < 1.0:
        raise ConfigError(f"--test-fraction must be in (0, 1), got {test_fraction}")
    names = list(controllers) if controllers else [spec.controllers[0]]
    spec = spec.with_controllers(names)
    out = Path(out)
    _prepare(out, overwrite)
    payloads = episode_payloads(spec, range(spec.episodes))  # validates every drawn episode first
    splits = assign_splits(spec, payloads, test_fraction)
    for p in payloads:
        p.update(call=TASK, out=str(out), split=splits[p["index"]])
    wall0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(payloads), unit="ep", desc=f"dataset {spec.name}", disable=quiet, file=sys.stderr)

    def on_result(p: dict[str, Any], msg: dict[str, Any], attempts: int) -> None:
        for r in msg["rows"]:
            rows.append({"episode": p["index"], "split": p["split"], **p["columns"], **r, "attempts": attempts})
        bar.update(1)

    def on_crash(p: dict[str, Any], reason: str, attempts: int) -> None:
        for c in p["controllers"]:
            rows.append({"episode": p["index"], "split": p["split"], **p["columns"],
                         **_fail(p["index"], c, "crashed", reason, None), "attempts": attempts})  # fmt: skip
        bar.update(1)

    try:
        run_local(payloads, workers, spec.max_attempts, spec.timeout_s, on_result, on_crash)
    finally:
        bar.close()
    order = {c: k for k, c in enumerate(names)}
    rows.sort(key=lambda r: (r["episode"], order.get(r["controller"], 99)))
    pq.write_table(rows_table(rows), out / "runs.parquet")
    wall = time.perf_counter() - wall0
    card = write_card(out, spec, rows, test_fraction, wall, workers)
    return ExportOutcome(out, len(rows), sum(r["status"] not in ("ok",) for r in rows), wall, card)


def _prepare(out: Path, overwrite: bool) -> None:
    """`out` ready to receive a dataset: created, or emptied when it holds one and `overwrite`."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not (out / "datacard.json").exists() and not (out / "data").exists():
            raise ConfigError(f"--out {out}: not empty and not a dataset; choose another folder")
        if not overwrite:
            raise ConfigError(f"--out {out} already holds a dataset; pass --overwrite to replace it")
        shutil.rmtree(out / "data", ignore_errors=True)
        for name in ("runs.parquet", "datacard.json", "datacard.md"):
            (out / name).unlink(missing_ok=True)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create folder ({exc.strerror})") from None
