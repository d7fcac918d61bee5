"""The whole bench: every measurement, the five headline ratios against their targets, the
table printed by `deltaftc bench` and its JSON document."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from deltaftc.bench.closed_loop import bench_closed_loop, bench_sensor_side, setup
from deltaftc.bench.compare import bench_compare, compare_lines
from deltaftc.bench.gym import bench_gym, gym_lines
from deltaftc.bench.main_job import SIX, bench_main_job, format_main_job
from deltaftc.bench.recording import bench_recording, bench_render, optional
from deltaftc.bench.throughput import bench_batch, bench_campaign
from deltaftc.bench.timing import loadavg, machine_info

TARGETS: dict[str, tuple[str, float, str]] = {
    # key: (comparison, target, what)
    "closed_loop_over_bare_step": ("<=", 2.0, "closed loop / bare MuJoCo step (same control period)"),
    "recording_overhead": ("<=", 1.10, "(episodes + rerun recording) / episodes, as deltaftc run"),
    "render_fps": (">=", 30.0, "render + encode fps at 640x480"),
    "campaign_speedup_2_workers": (">=", 1.8, "campaign throughput, 2 workers / 1 worker"),
    "campaign_1_worker_over_floor": (">=", 0.8, "campaign episodes/s with 1 worker / the physics floor's"),
    "batch_speedup": (">=", 5.0, "batch (B=64) / one-at-a-time episode throughput (same engine, wall)"),
    "main_job_wall_s": ("<=", 3.0, "`deltaftc run paper`, six controllers, warm: wall seconds (median)"),
    "figures_cost_of_main_job": ("<=", 0.25, "share of the main job's wall the figures add (vs --no-figures)"),
}


def run_bench(quick: bool = False, log: Callable[[str], None] = lambda s: None) -> dict[str, Any]:
    """Every measurement in turn (progress lines to `log`); the document of `assemble`."""
    t0 = time.perf_counter()
    info = machine_info()
    info["load_avg_before"] = loadavg()
    log(f"deltaftc bench ({'quick' if quick else 'full'}), load average {info['load_avg_before']}")
    env = setup(1.0 if quick else 4.0)
    log("closed loop vs bare MuJoCo step ...")
    cl = bench_closed_loop(env, 3 if quick else 5, log)
    cl.pop("_result")  # the episode itself is not part of the JSON
    log("sensor-fault episode vs actuator-only, compiled ...")
    sen = bench_sensor_side(env, 3 if quick else 5, log)
    log("rerun recording ...")
    rec = optional("recording", lambda: bench_recording(env), log)
    log("render + encode ...")
    ren = optional("render", lambda: bench_render(quick), log)
    log("campaign 1 vs 2 workers ...")
    camp = optional("campaign", lambda: bench_campaign(quick), log)
    log("batch mode ...")
    bat = bench_batch(quick, log, duration=0.25 if quick else 0.5)
    log("the main job, deltaftc run paper (six controllers) ...")
    main = optional("main job", lambda: bench_main_job(SIX, 2 if quick else 5, log), log)
    if not quick:
        log("the main job with the scenario's own controllers ...")
        main["scenario_default"] = optional("main job", lambda: bench_main_job(None, 3, log), log)
    log("gym env.step vs bare step, vector env ...")
    gym = optional("gym", lambda: bench_gym(quick, log), log)  # deltaftc.bench.gym
    log("deltaftc compare (fronts) ...")
    cmp_ = optional("compare", lambda: bench_compare(quick, log), log)  # deltaftc.bench.compare
    info["load_avg_after"] = loadavg()
    info["bench_wall_s"] = round(time.perf_counter() - t0, 1)
    out = assemble(quick, cl, rec, ren, camp, bat, info, sen, main)
    out["details"]["gym"] = gym
    out["details"]["compare"] = cmp_
    return out


def assemble(
    quick: bool,
    cl: dict[str, Any],
    rec: dict[str, Any],
    ren: dict[str, Any],
    camp: dict[str, Any],
    bat: dict[str, Any],
    info: dict[str, Any],
    sensor: dict[str, Any] | None = None,
    main: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The bench's JSON document from its parts: the five headline ratios, their verdicts, the
    stage shares and the campaign-like time per episode at top level, everything in `details`."""
    out: dict[str, Any] = {
        "closed_loop_over_bare_step": cl["ratio"],
        "recording_overhead": rec.get("value"),
        "render_fps": ren.get("value"),
        "campaign_speedup_2_workers": camp.get("value"),
        "batch_speedup": bat["value"],
        "main_job_wall_s": (main or {}).get("value"),
        "figures_cost_of_main_job": (main or {}).get("figures_cost_of_wall"),
        "campaign_1_worker_over_floor": campaign_over_floor(camp, main),
    }
    out["targets"] = {k: verdict(k, out[k]) for k in TARGETS}
    out["stage_share"] = cl["stage_share"]
    out["campaign_ms_per_episode"] = {k: v["ms_per_episode"] for k, v in bat["campaign_like_ms_per_episode"].items()}
    out["details"] = {
        "quick": quick,
        "timer": "process_time (CPU of this process) for per-period costs; wall time beside it",
        "closed_loop": cl,
        "sensor_side": sensor,
        "recording": rec,
        "render": ren,
        "campaign": camp,
        "batch": bat,
        "main_job": main or {"value": None, "reason": "not measured"},
        "machine": info,
    }
    return out


def campaign_over_floor(camp: dict[str, Any], main: dict[str, Any] | None) -> float | None:
    """Campaign throughput with 1 worker against the physics floor: the floor's time for the
    campaign's periods (the main job's `mujoco.rollout` replay, us per period, same plant model)
    over the campaign's wall time (worker start-up, episodes, results and summary included)."""
    floor = ((main or {}).get("physics_floor") or {}).get("us_per_period")
    runs = [r for r in camp.get("runs", []) if r.get("workers") == 1 and r.get("episodes")]
    dt = camp.get("dt_control_s")
    if not floor or not runs or not dt or not camp.get("duration_s"):
        return None
    best = min(runs, key=lambda r: r["wall_s"])
    periods = best["episodes"] * round(camp["duration_s"] / dt)
    camp["periods_1_worker"] = periods
    if best.get("episode_wall_sum_s"):  # the ratio = (floor / episode per period) x (episodes' share of the wall)
        camp["episode_us_per_period_1_worker"] = 1e6 * best["episode_wall_sum_s"] / periods
        camp["episodes_share_of_wall_1_worker"] = best["episode_wall_sum_s"] / best["wall_s"]
    return floor * 1e-6 * periods / best["wall_s"]


def verdict(key: str, value: float | None) -> dict[str, Any]:
    """What a headline measures, its target and whether `value` meets it ("n/a" without a value)."""
    op, target, what = TARGETS[key]
    if value is None:
        ok: bool | str = "n/a"
    else:
        ok = bool(value <= target) if op == "<=" else bool(value >= target)
    return {"what": what, "target": f"{op} {target:g}", "pass": ok}


def format_table(res: dict[str, Any]) -> str:
    """The headline table and the detail lines printed by `deltaftc bench`."""
    d = res["details"]
    cl = d["closed_loop"]
    rows = [("metric", "value", "target", "pass")]
    for k in TARGETS:
        v = res[k]
        t = dict(res["targets"][k])
        if k == "figures_cost_of_main_job":
            t["target"] = t["target"].replace("0.25", "25 %")
        unit = {"render_fps": "", "main_job_wall_s": " s", "figures_cost_of_main_job": "%"}.get(k, "x")
        if v is None:
            vs = "n/a"
        elif unit == "%":
            vs = f"{100 * v:.0f} %"
        else:
            vs = f"{v:.1f}{unit}" if unit != "x" else f"{v:.2f}x"
        ps = t["pass"] if isinstance(t["pass"], str) else ("PASS" if t["pass"] else "FAIL")
        rows.append((k, vs, t["target"], ps))
    w = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(c.ljust(w[i]) for i, c in enumerate(r)) for r in rows]
    lines.insert(1, "  ".join("-" * x for x in w))
    lines.append("")
    lines.append(
        f"closed loop ({cl['engine']}) {cl['closed_loop_us_per_period']:.1f} us vs bare {cl['bare_step_us_per_period']:.1f} us "
        f"per period of a {cl['episode']['periods']}-period episode (CPU; wall {cl['closed_loop_us_per_period_wall']:.1f} vs "
        f"{cl['bare_step_us_per_period_wall']:.1f} us)"
    )
    lines.append(
        f"  bare step from compiled code {cl['bare_step_compiled_us_per_period']:.1f} us -> closed loop / it "
        f"{cl['ratio_over_compiled_bare_step']:.2f}x (MuJoCo {100 * cl['mujoco_share_of_compiled_loop']:.0f} % of the "
        f"compiled loop); Python engine {cl['python_engine_us_per_period']:.0f} us = {cl['python_engine_ratio']:.2f}x bare, "
        f"{cl['compiled_over_python_engine']:.1f}x slower than compiled"
    )
    sen = d.get("sensor_side")
    if sen:
        lines.append(
            f"sensor faults ({sen['episode']['scenario']}, {sen['engine']}) {sen['sensor_faults_us_per_period']:.1f} us vs "
            f"actuator-only {sen['actuator_only_us_per_period']:.1f} us per period (CPU, best of {sen['repetitions']}) "
            f"-> {sen['ratio']:.2f}x"
        )
    lines.append("Python engine stage shares (profiling run, wall, us per period):")
    for s, us in cl["stage_us_per_period"].items():
        lines.append(f"  {s:<46} {us:8.1f}  {100 * cl['stage_share'][s]:5.1f} %")
    b = d["batch"]
    lines.append(
        f"batch of {b['batch_size']} on {b['threads']} threads: {b['batch_ms_per_episode']:.1f} ms/episode vs one-at-a-time "
        f"{b['one_at_a_time_ms_per_episode']:.1f} ms (Python engine {b['python_engine_ms_per_episode']:.0f} ms -> "
        f"{b['speedup_over_python_engine']:.1f}x), {b['episode_s']} s episodes, wall; identical results: "
        f"{b['identical_to_one_at_a_time']}"
    )
    c = d.get("campaign") or {}
    floor = ((d.get("main_job") or {}).get("physics_floor") or {}).get("us_per_period")
    if c.get("episode_us_per_period_1_worker") and floor:
        lines.append(
            f"campaign, 1 worker: {c['workers_1_s']:.1f} s wall, its episodes {c['episode_us_per_period_1_worker']:.1f} us "
            f"per period (set-up included; the floor {floor:.1f} us) and {100 * c['episodes_share_of_wall_1_worker']:.1f} % "
            "of the wall (the rest: worker start, payloads, metrics, results, summary)"
        )
    lines.append(
        "campaign-like batch, ms per episode (wall): "
        + ", ".join(f"B={k}: {v['ms_per_episode']:.1f}" for k, v in b["campaign_like_ms_per_episode"].items())
    )
    rec = d["recording"]
    for key in ("paper_run", "single_controller"):
        if key in rec:
            x = rec[key]
            lines.append(
                f"recording, {key} ({', '.join(x['controllers'])}): {x['recording_cpu_s']:.2f} s CPU per "
                f"{x['episodes_cpu_s']:.2f} s of episodes -> {x['value']:.2f}x (wall {x['wall_value']:.2f}x); with a first import rerun "
                f"({rec['import_rerun_cpu_s']:.2f} s): {x['first_write_value']:.2f}x"
            )
    if rec.get("cost_split"):
        sh = rec["cost_split"]["shares"]
        lines.append(
            "  recording CPU by module (profiled): "
            + ", ".join(f"{k} {100 * v:.0f} %" for k, v in sh.items())
            + f" -> rerun's own cost alone would give {rec['rerun_floor_value']:.2f}x (the floor of recording_overhead)"
        )
    lines += format_main_job(d["main_job"])
    default = d["main_job"].get("scenario_default")
    if default:
        lines += [ln.replace("main job", "main job, the scenario's controllers", 1) for ln in format_main_job(default)]
    for key in ("recording", "render", "campaign"):
        if d[key].get("value") is None:
            lines.append(f"{key}: n/a ({d[key].get('reason')})")
    m = d["machine"]
    lines += gym_lines(d.get("gym"))
    lines += compare_lines(d.get("compare"))
    lines.append(
        f"machine: {m['cpu']}, {m['cpu_count']} CPUs, load {m['load_avg_before']} -> {m['load_avg_after']}, "
        f"python {m['python']}, numpy {m['numpy']}, mujoco {m['mujoco']}"
    )
    return "\n".join(lines)


def json_default(o: Any) -> Any:
    """JSON encoding of numpy scalars and arrays, paths and anything else (as text)."""
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, float) and not math.isfinite(o):
        return str(o)
    return str(o)
