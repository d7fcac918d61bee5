"""Costs beyond the closed loop, measured through the modules that own them (imported when the
bench runs; "n/a" when a module or its dependency is missing): the rerun recording's overhead
over the episodes and the render + encode frame rate."""

from __future__ import annotations

import dataclasses
import importlib
import tempfile
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from deltaftc.bench.closed_loop import episode
from deltaftc.bench.timing import median, timed
from deltaftc.engine.episode import run_episode
from deltaftc.scenario.scenario import load_scenario


def optional(what: str, fn: Callable[[], dict[str, Any]], log: Callable[[str], None]) -> dict[str, Any]:
    """fn() or, when it raises, ``{"value": None, "reason": ...}`` (the measurement is "n/a")."""
    try:
        return fn()
    except Exception as exc:  # noqa: BLE001 - a missing module or dependency is "n/a", not a failure
        log(f"  {what}: n/a ({type(exc).__name__}: {exc})")
        return {"value": None, "reason": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(limit=3)}


def bench_recording(env: dict[str, Any], reps: int = 3) -> dict[str, Any]:
    """(episodes + write_recording) / episodes, CPU time, median over `reps` interleaved pairs.

    The headline is what `deltaftc run` does: the paper scenario's controllers (all four, the
    bench's episode length), then one recording of them.  Beside it: one controller alone
    (``single_controller_value``; fixed per-file costs weigh more), and ``first_write_value``,
    which adds ``import rerun`` (once per process, whatever is recorded)."""

    with timed() as ti:
        importlib.import_module("rerun")
    rec = importlib.import_module("deltaftc.viz.recording")
    sc_all = dataclasses.replace(load_scenario(robot=env["robot"]), duration=env["sc"].duration)

    def episodes(sc: Any) -> dict[str, Any]:
        return {spec.name: episode(env, sc, spec) for spec in sc.controllers}

    res: dict[str, Any] = {"import_rerun_cpu_s": ti.cpu}
    with tempfile.TemporaryDirectory(prefix="deltaftc-bench-") as tmp:
        for key, sc in (("paper_run", sc_all), ("single_controller", env["sc"])):
            ratios, ratios_wall, ep, wr = [], [], [], []
            for i in range(reps):
                with timed() as te:
                    results = episodes(sc)
                with timed() as tr:
                    rec.write_recording(results, sc, Path(tmp) / f"{key}{i}.rrd")
                ratios.append((te.cpu + tr.cpu) / te.cpu)
                ratios_wall.append((te.wall + tr.wall) / te.wall)
                ep.append(te.cpu)
                wr.append(tr.cpu)
            e, w = median(ep), median(wr)
            res[key] = {
                "controllers": [c.name for c in sc.controllers],
                "value": median(ratios),
                "ratios": ratios,
                "wall_value": median(ratios_wall),
                "episodes_cpu_s": e,
                "recording_cpu_s": w,
                "first_write_value": (e + w + ti.cpu) / e,
                "rrd_bytes": (Path(tmp) / f"{key}{reps - 1}.rrd").stat().st_size,
            }
            if key == "paper_run":
                res["cost_split"] = recording_cost_split(rec.write_recording, results, sc, Path(tmp) / "split.rrd")
                split = res["cost_split"]
                res["rerun_floor_value"] = (e + w * split["rerun_share"]) / e
    res["value"] = res["paper_run"]["value"]
    res["single_controller_value"] = res["single_controller"]["value"]
    res["first_write_value"] = res["paper_run"]["first_write_value"]
    res["periods"] = env["n"]
    return res


def recording_cost_split(write: Callable[..., Any], results: Any, sc: Any, path: Path) -> dict[str, Any]:
    """Who spends a recording's CPU: one profiled ``write(results, sc, path)`` (cProfile), its own
    time split by where the code lives -- rerun (the SDK's Python and its native encoder and
    file sink: the floor no change here can go below), MuJoCo (the body poses), numpy, deltaftc,
    the rest.  Shares of the profiled run (the profiler's overhead inflates Python code, so the
    rerun share is if anything an underestimate of its share unprofiled)."""
    import cProfile
    import pstats

    prof = cProfile.Profile()
    prof.enable()
    write(results, sc, path)
    prof.disable()
    groups = {"rerun": 0.0, "rerun_native": 0.0, "mujoco": 0.0, "numpy": 0.0, "deltaftc": 0.0, "other": 0.0}
    for (file, _line, func), (_cc, _nc, tt, _ct, _callers) in pstats.Stats(prof).stats.items():
        where = f"{file} {func}"
        if "rerun_bindings" in where:
            groups["rerun_native"] += tt
        elif "/rerun/" in file or "rerun_sdk" in file:
            groups["rerun"] += tt
        elif "mujoco" in where:
            groups["mujoco"] += tt
        elif "/numpy/" in file or "numpy" in func:
            groups["numpy"] += tt
        elif "/deltaftc/" in file:
            groups["deltaftc"] += tt
        else:
            groups["other"] += tt
    total = sum(groups.values()) or 1.0
    shares = {k: v / total for k, v in groups.items()}
    return {
        "profiled_s": total,
        "shares": shares,
        "rerun_share": shares["rerun"] + shares["rerun_native"],
        "how": "cProfile own time of one write_recording, by module; rerun = the SDK's Python + rerun_bindings",
    }


def bench_render(quick: bool) -> dict[str, Any]:
    """Render + overlay + H.264 encode frames per second at 640x480."""
    video = importlib.import_module("deltaftc.viz.video")
    n_frames = 30 if quick else 60
    sc = dataclasses.replace(load_scenario(), duration=2.0)
    result = run_episode(sc, sc.controllers[0])
    fps = float(video.measure_fps(result, sc, 640, 480, n_frames=n_frames))
    return {"value": fps, "width": 640, "height": 480, "frames": n_frames}
