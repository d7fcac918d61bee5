"""The worker side of a campaign: one episode (every controller of the campaign) -> its results rows.

A worker receives tasks: a payload of `deltaftc.campaign.draws.episode_payloads` (one episode,
`run_payload`) or a batch of them (`batch_tasks`, `run_payload_batch`).  Every episode runs in the
compiled engine where it can (`deltaftc.engine.kernel`; same numbers as the Python engine).  In
batch mode a worker runs up to N episodes together on a pool of threads (`deltaftc.engine.batch`),
with the results of the one-at-a-time run (only ``wall_time_s`` differs).  Neither raises: a
failure becomes a row with status ``error`` and its reason.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import os
import socket
import time
import traceback
import warnings
from typing import Any

from deltaftc.analysis.metrics import episode_metrics
from deltaftc.engine.batch import BatchUnsupportedError, check_supported, default_threads, run_batch
from deltaftc.engine.episode import run_episode
from deltaftc.memo import Memo
from deltaftc.model.robot import DeltaRobot
from deltaftc.record import EpisodeResult
from deltaftc.scenario.scenario import ControllerSpec, Scenario, parse_scenario
from deltaftc.scenario.trajectory import Reference, shared_reference
from deltaftc.sim import mjcf
from deltaftc.sim.plant import Plant


def _robot() -> DeltaRobot:
    """The nominal robot model (`DeltaRobot.default`, read once per process)."""
    return DeltaRobot.default()


_TRAJECTORIES: Memo[tuple[Any, Any]] = Memo(maxsize=8)  # per process: points trajectories validated already


def _parse(p: dict[str, Any], robot: DeltaRobot) -> Scenario:
    """`parse_scenario` of a payload's scenario.  A points trajectory already validated in this
    process (the episodes of a campaign share theirs) is not checked again point by point: the rest
    of the scenario is parsed with its end points and the scenario gets the validated times and
    points, the same arrays a full parse gives."""
    raw = p["scenario"]
    tr = raw.get("trajectory", {})
    if not isinstance(tr, dict) or tr.get("mode", "points") != "points" or len(tr.get("times", ())) <= 2:
        return parse_scenario(raw, p["source"], robot)
    key = json.dumps(tr, sort_keys=True)
    known = _TRAJECTORIES.get(key)
    if known is None:
        sc = parse_scenario(raw, p["source"], robot)
        _TRAJECTORIES.put(key, (sc.traj_times, sc.traj_points))
        return sc
    ends = {**tr, "times": [tr["times"][0], tr["times"][-1]], "points": [tr["points"][0], tr["points"][-1]]}
    sc = parse_scenario({**raw, "trajectory": ends}, p["source"], robot)
    return dataclasses.replace(sc, traj_times=known[0], traj_points=known[1], raw=raw)


def _setup_episode(p: dict[str, Any], robot: DeltaRobot) -> tuple[Scenario, Reference, Any]:
    """A payload's scenario (its controllers and duration), reference and MjModel (its plant
    variant and [plant] parameters); may raise."""
    sc = _parse(p, robot)
    sc = dataclasses.replace(sc.with_controllers(p["controllers"]), duration=float(p["duration"]))
    return sc, shared_reference(sc, robot), mjcf.build_model(sc.plant, sc.plant_params)


def _setup_failed(p: dict[str, Any], exc: Exception) -> list[dict[str, Any]]:
    """The rows of an episode whose set-up raised: every controller gets the error."""
    reason = f"episode set-up failed: {type(exc).__name__}: {exc}"
    return [fail_row(c, "error", reason) for c in p["controllers"]]


def _episode_row(sc: Scenario, cspec: ControllerSpec, robot: DeltaRobot, ref: Reference, model: Any) -> dict[str, Any]:
    """Run one controller through one episode and return its results row; never raises."""
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # overflow in a diverging loop is a result
            r = run_episode(sc, cspec, seed=sc.seed, robot=robot, reference=ref, plant=Plant(sc.plant, model=model))
            return _result_row(cspec.name, r)
    except Exception as exc:  # noqa: BLE001 - a component's failure (a plug-in's) ends its episode, not the campaign
        row = fail_row(cspec.name, "error", f"{type(exc).__name__}: {exc}")
        row["traceback"] = traceback.format_exc()
        row["wall_time_s"] = time.perf_counter() - t0
        return row


def run_payload(p: dict[str, Any]) -> dict[str, Any]:
    """Run one episode (every controller of the campaign); never raises."""
    worker = f"{socket.gethostname()}:{os.getpid()}"
    try:
        robot = _robot()
        sc, ref, model = _setup_episode(p, robot)
    except Exception as exc:  # noqa: BLE001 - recorded, the campaign goes on
        return {"index": p["index"], "worker": worker, "rows": _setup_failed(p, exc)}
    rows = [_episode_row(sc, cspec, robot, ref, model) for cspec in sc.controllers]
    return {"index": p["index"], "worker": worker, "rows": rows}


def _result_row(controller: str, r: EpisodeResult) -> dict[str, Any]:
    """One results row of an EpisodeResult: its metrics, faulty channels and wall time."""
    return {
        "controller": controller,
        **episode_metrics(r),
        "faulty_channels": list(r.faulty_channels),
        "wall_time_s": r.wall_time,
    }


def fail_row(controller: str, status: str, reason: str) -> dict[str, Any]:
    """The results row of a controller whose episode did not run to a result."""
    return {"controller": controller, "status": status, "reason": reason}


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """A worker's unit of work: one payload (`run_payload`) or a batch of them (`run_payload_batch`);
    a task naming a ``call`` ("module:function", e.g. `deltaftc.dataset.export`'s) runs that function."""
    if "call" in task:
        module, _, fn = task["call"].partition(":")
        return getattr(importlib.import_module(module), fn)(task)
    if "batch" in task:
        return run_payload_batch(task)
    return run_payload(task)


def batch_tasks(payloads: list[dict[str, Any]], batch: int, workers: int) -> list[dict[str, Any]]:
    """Group consecutive payloads into batch tasks of at most `batch` episodes (fewer when that
    keeps every worker busy); batch <= 1 returns the payloads unchanged."""
    if batch <= 1 or not payloads:
        return payloads
    size = max(1, min(batch, math.ceil(len(payloads) / max(1, workers))))
    threads = max(1, default_threads() // max(1, workers))  # the workers share the cores
    return [
        {"index": payloads[i]["index"], "batch": payloads[i : i + size], "threads": threads}
        for i in range(0, len(payloads), size)
    ]


def run_payload_batch(task: dict[str, Any]) -> dict[str, Any]:
    """Run a batch task: its episodes run together per controller by `deltaftc.engine.batch.run_batch`,
    which returns what `run_payload` would, bit for bit (only ``wall_time_s`` differs: the batch's
    wall time divided by its size).  Episodes whose set-up fails get their error rows; a group
    that batch mode cannot run (`BatchUnsupportedError`) or that raises runs one episode at a
    time, as `run_payload` does.  Never raises."""
    payloads = task["batch"]
    worker = f"{socket.gethostname()}:{os.getpid()}"
    rows: dict[int, list[dict[str, Any]]] = {}
    ready: list[tuple[dict[str, Any], Any, Any, Any]] = []  # (payload, scenario, reference, model)
    robot = None
    for p in payloads:
        try:
            robot = _robot()
            ready.append((p, *_setup_episode(p, robot)))
            rows[p["index"]] = []
        except Exception as exc:  # noqa: BLE001 - recorded, the campaign goes on
            rows[p["index"]] = _setup_failed(p, exc)
    # groups that batch mode runs together: same reference, same controllers
    groups: dict[Any, list[tuple[dict[str, Any], Any, Any, Any]]] = {}
    for item in ready:
        _, sc, ref, _ = item
        groups.setdefault((id(ref), tuple(c.name for c in sc.controllers)), []).append(item)

    for items in groups.values():
        sc0 = items[0][1]
        for j, cspec in enumerate(sc0.controllers):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # overflow in a diverging loop is a result
                try:
                    res = run_batch(
                        sc0,
                        cspec,
                        [sc.seed for _, sc, _, _ in items],
                        scenarios=[sc for _, sc, _, _ in items],
                        plants=[Plant(sc.plant, model=model) for _, sc, _, model in items],
                        robot=robot,
                        reference=items[0][2],
                        threads=task.get("threads"),
                    )
                except Exception:  # noqa: BLE001 - BatchUnsupportedError or a failure: one at a time
                    res = None
                for b, (p, sc, ref, model) in enumerate(items):
                    cs = sc.controllers[j]
                    if res is None:
                        row = _episode_row(sc, cs, robot, ref, model)
                    else:
                        r = res[b]
                        try:
                            row = _result_row(cs.name, r)
                        except Exception as exc:  # noqa: BLE001
                            row = fail_row(cs.name, "error", f"{type(exc).__name__}: {exc}")
                            row["wall_time_s"] = r.wall_time
                    rows[p["index"]].append(row)
    return {
        "index": task["index"],
        "worker": worker,
        "results": [{"index": p["index"], "worker": worker, "rows": rows[p["index"]]} for p in payloads],
    }


def batch_unsupported_reason(payloads: list[dict[str, Any]]) -> str | None:
    """Why batch mode cannot run the campaign's (first) episode, or None."""
    if not payloads:
        return None
    p = payloads[0]
    try:
        sc = parse_scenario(p["scenario"], p["source"], _robot()).with_controllers(p["controllers"])
        for cspec in sc.controllers:
            check_supported(sc, cspec)
    except BatchUnsupportedError as exc:
        return str(exc)
    except Exception:  # noqa: BLE001 - the episode itself will report its error
        return None
    return None
