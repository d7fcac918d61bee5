"""The main job as a user runs it: `deltaftc run paper` in a fresh process, end to end (imports,
compile-cache load, episodes, data, figures, report, recording), against the physics floor of
its episodes.

    main = bench_main_job(controllers=SIX, reps=5)
    main["wall_s"], main["phases_s"], main["ratio_to_physics_floor"]

Each repetition is one ``python -m deltaftc run paper --controllers ... --out TMP`` with stderr
not a terminal, so the run writes one line per phase with its seconds
(`deltaftc.engine.progress`); the bench parses them.  Its wall time is measured around the
process, its CPU time (its forked processes included) from the OS's account of waited-for children.

Each repetition is followed by the same run with ``--no-figures``: ``figures_cost_of_wall`` = 1 -
its median wall / the run's (what the figures add to the wall time; their phase overlaps the
others, so its own length says little).

The physics floor is MuJoCo alone replaying the episodes' inputs: each episode's saturated command
and applied fault + disturbance force, per MuJoCo step, from its initial state, through
`mujoco.rollout` (C++, one thread, no Python per step), CPU time, best of 3, measured in the same
bench run.  `ratio_to_physics_floor` = the run's median wall / the floor of all its episodes;
`closed_loop_over_floor` = the episodes' own CPU time (the run's "episodes" line) / the floor.
"""

from __future__ import annotations

import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

SIX = ("ftc_hinf", "ftc_smc", "ftc_fl", "hinf", "smc", "fl")
_LINE = re.compile(r"^deltaftc: (?P<phase>[a-z]+): (?P<what>.*) \((?P<s>[0-9.]+) s\)$")
_CPU = re.compile(r", (?P<cpu>[0-9.]+) s CPU")


def parse_phases(stderr: str) -> tuple[dict[str, float], float | None]:
    """({phase: seconds}, the episodes' CPU seconds) from a run's phase lines."""
    phases: dict[str, float] = {}
    cpu = None
    for line in stderr.splitlines():
        m = _LINE.match(line.strip())
        if m:
            phases[m["phase"]] = float(m["s"])
            c = _CPU.search(m["what"])
            if m["phase"] == "episodes" and c:
                cpu = float(c["cpu"])
    return phases, cpu


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run_once(controllers: Sequence[str] | None, out: Path, extra: Sequence[str] = ()) -> dict[str, Any]:
    """One `deltaftc run paper` in a fresh process: its wall and CPU time, phases, exit status."""
    cmd = [sys.executable, "-m", "deltaftc", "run", "paper", "--out", str(out), *extra]
    if controllers:
        cmd += ["--controllers", ",".join(controllers)]
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    cpu0, t0 = _children_cpu(), time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    phases, ep_cpu = parse_phases(p.stderr)
    return {"rc": p.returncode, "wall_s": wall, "cpu_s": cpu, "phases_s": phases, "episodes_cpu_s": ep_cpu,
            "stderr_tail": p.stderr[-400:] if p.returncode else ""}  # fmt: skip


def physics_floor(out: Path, reps: int = 3) -> dict[str, Any]:
    """MuJoCo alone on the inputs of the episodes written in OUT/episodes (see the module docstring)."""
    import mujoco
    from mujoco import rollout

    from deltaftc.model.robot import DeltaRobot
    from deltaftc.scenario.scenario import load_scenario
    from deltaftc.sim.mjcf import build_model
    from deltaftc.sim.plant import Plant
    from deltaftc.viz.outputs import load_episodes

    results, _doc = load_episodes(out)
    robot = DeltaRobot.default()
    sc = load_scenario("paper", robot)
    model = build_model(sc.plant, sc.plant_params)
    spec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_QFRC_APPLIED
    jobs = []
    for r in results.values():
        plant = Plant(sc.plant, substeps=1, model=model)
        sub = max(1, int(round(r.dt / float(model.opt.timestep))))
        plant.set_state(r["q_d"][0], np.zeros(3), robot)
        state = np.zeros(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
        mujoco.mj_getState(model, plant.data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        control = np.zeros((r.n * sub, model.nu + model.nv))
        control[:, : model.nu] = np.repeat(r["tau_sat"], sub, axis=0)
        frc = np.repeat(r["fault"] + r["dist"], sub, axis=0)
        for i, dof in enumerate(plant.slider_dof):
            control[:, model.nu + dof] = frc[:, i]
        jobs.append((plant.data, state, control, r.n))
    best = np.inf
    for _ in range(reps):
        c0 = time.process_time()
        for data, state, control, _n in jobs:
            rollout.rollout(model, data, state[None], control[None], control_spec=spec)
        best = min(best, time.process_time() - c0)
    periods = sum(j[3] for j in jobs)
    return {"cpu_s": best, "periods": periods, "us_per_period": 1e6 * best / max(periods, 1), "episodes": len(jobs)}


def bench_main_job(
    controllers: Sequence[str] | None = SIX, reps: int = 5, log: Callable[[str], None] = lambda s: None
) -> dict[str, Any]:
    """`reps` runs of the main job (after one that warms the compile cache and the OS's file
    cache), their medians, and the ratios to the physics floor; `controllers` None: the scenario's."""
    with tempfile.TemporaryDirectory(prefix="deltaftc-bench-main-") as tmp:
        out = Path(tmp) / "out"
        warm = run_once(controllers, out)
        if warm["rc"] not in (0, 1):
            return {"value": None, "reason": f"deltaftc run exited {warm['rc']}: {warm['stderr_tail']}"}
        runs, bare = [], []
        for i in range(reps):  # interleaved with the same run without figures: what the figures add
            runs.append(run_once(controllers, out))
            bare.append(run_once(controllers, Path(tmp) / "bare", ["--no-figures"]))
            log(
                f"  main job {i + 1}/{reps}: {runs[-1]['wall_s']:.2f} s wall ({bare[-1]['wall_s']:.2f} s without figures)"
            )
        floor = physics_floor(out)
    wall = statistics.median(r["wall_s"] for r in runs)
    phases = {k: statistics.median(r["phases_s"].get(k, 0.0) for r in runs) for k in runs[-1]["phases_s"]}
    ep_cpu = statistics.median(r["episodes_cpu_s"] or 0.0 for r in runs)
    return {
        "value": wall,
        "controllers": list(controllers) if controllers else "the scenario's",
        "repetitions": reps,
        "wall_s": wall,
        "wall_s_each": [round(r["wall_s"], 3) for r in runs],
        "cpu_s": statistics.median(r["cpu_s"] for r in runs),
        "phases_s": phases,
        "episodes_cpu_s": ep_cpu,
        "figures_share_of_wall": phases.get("figures", 0.0) / wall if wall else None,
        "wall_s_without_figures": statistics.median(r["wall_s"] for r in bare),
        "figures_cost_of_wall": 1.0 - statistics.median(r["wall_s"] for r in bare) / wall if wall else None,
        "physics_floor": floor,
        "ratio_to_physics_floor": wall / floor["cpu_s"],
        "closed_loop_over_floor": ep_cpu / floor["cpu_s"] if ep_cpu else None,
        "exit_status": runs[-1]["rc"],
    }


def format_main_job(m: dict[str, Any]) -> list[str]:
    """The bench's lines about the main job."""
    if m.get("value") is None:
        return [f"main job: n/a ({m.get('reason')})"]
    ph = ", ".join(f"{k} {v:.2f}" for k, v in m["phases_s"].items())
    f = m["physics_floor"]
    return [
        f"main job `deltaftc run paper` ({len(m['controllers']) if isinstance(m['controllers'], list) else 'default'} "
        f"controllers): {m['wall_s']:.2f} s wall (median of {m['repetitions']}: {m['wall_s_each']}), {m['cpu_s']:.2f} s CPU",
        f"  phases (s, overlapping: the figures and data files are shared by two processes beside the recording): {ph}",
        f"  figures: their phase spans {100 * m['figures_share_of_wall']:.0f} % of the wall; the run without them takes "
        f"{m['wall_s_without_figures']:.2f} s, so they add {100 * m['figures_cost_of_wall']:.0f} % of the wall",
        f"  physics floor (mujoco.rollout replay of the {f['episodes']} episodes' inputs): {f['cpu_s']:.3f} s CPU "
        f"({f['us_per_period']:.1f} us per period) -> main job {m['ratio_to_physics_floor']:.1f}x the floor; "
        f"episodes {m['episodes_cpu_s']:.2f} s CPU = {m['closed_loop_over_floor']:.2f}x the floor",
    ]
