"""The Gymnasium environment's cost (deltaftc.gym): env.step against the bare MuJoCo plant step, and
the throughput of the vectorised form (gymnasium.make_vec, one and two processes).

The bare step is the plant alone replaying the commands of the same episode from Python (ctrl,
applied force, the MuJoCo sub-steps: `deltaftc.bench.closed_loop.bare_plant`); env.step is the
same episode through `DeltaFTCEnv` in direct mode (compiled stepper), the recorded saturated
commands as actions: readings, sensor diagnosis, observer, detector, the observation and the
ground truth in info.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from typing import Any

import numpy as np

from deltaftc.bench.closed_loop import bare_plant, episode, setup
from deltaftc.bench.timing import median, timed

TARGET_STEP_OVER_BARE = 2.0  # env.step / bare plant step


def _env_replay(env_: Any, actions: np.ndarray, seed: int) -> tuple[float, float, int]:
    env_.reset(seed=seed)
    n = 0
    with timed() as tm:
        for a in actions:
            _, _, te, tr, _ = env_.step(a)
            n += 1
            if te or tr:
                break
    return tm.cpu, tm.wall, n


def bench_gym(quick: bool = False, log: Callable[[str], None] = lambda s: None) -> dict[str, Any]:
    """env.step / bare plant step (CPU, median of interleaved repetitions) and vector throughput."""
    import gymnasium as gym

    import deltaftc.gym  # noqa: F401 - registers the ids
    from deltaftc.gym.env import DeltaFTCEnv

    env = setup(0.5 if quick else 2.0)
    r = episode(env)  # ftc_hinf's episode: its saturated commands are the actions replayed
    actions = np.ascontiguousarray(r["tau_sat"])
    sc = dataclasses.replace(env["sc"], duration=len(actions) * env["sc"].dt_control)
    genv = DeltaFTCEnv(sc, max_error=None)
    genv.reset(seed=sc.seed)  # reference and model cached before timing
    reps = 3 if quick else 5
    bare_us, step_us, step_wall_us = [], [], []
    for _ in range(reps):
        tm, n = bare_plant(env, r)
        bare_us.append(1e6 * tm.cpu / n)
        cpu, wall, m = _env_replay(genv, actions, sc.seed)
        step_us.append(1e6 * cpu / m)
        step_wall_us.append(1e6 * wall / m)
    ratio = median(step_us) / median(bare_us)
    log(f"  env.step {median(step_us):.0f} us vs bare plant step {median(bare_us):.0f} us -> {ratio:.2f}x")
    res: dict[str, Any] = {
        "value": ratio,
        "target": f"<= {TARGET_STEP_OVER_BARE:g}",
        "pass": bool(ratio <= TARGET_STEP_OVER_BARE),
        "env_step_us": median(step_us),
        "env_step_us_wall": median(step_wall_us),
        "bare_step_us": median(bare_us),
        "periods": len(actions),
        "repetitions": reps,
        "mode": "direct, replaying ftc_hinf's saturated commands",
        "engine": genv.engine_used,
    }
    steps = 200 if quick else 1000
    vec: dict[str, Any] = {}
    for mode, n_envs in (("sync", 1), ("async", 2)):
        venv = gym.make_vec("deltaftc/DeltaFTC-v1", num_envs=n_envs, vectorization_mode=mode, duration=2.0,
                            mode="residual", base_controller="ftc_hinf")  # fmt: skip
        venv.reset(seed=list(range(n_envs)))
        zero = np.zeros((n_envs, 3))
        with timed() as tm:
            for _ in range(steps):
                venv.step(zero)
        venv.close()
        vec[f"{mode}_{n_envs}"] = {"envs": n_envs, "env_steps_per_s": n_envs * steps / tm.wall}
    vec["speedup_2_over_1"] = vec["async_2"]["env_steps_per_s"] / vec["sync_1"]["env_steps_per_s"]
    vec["cpu_count"] = os.cpu_count()
    log(f"  vector: {vec['sync_1']['env_steps_per_s']:.0f} env-steps/s (1 env) -> "
        f"{vec['async_2']['env_steps_per_s']:.0f} (2 processes)")  # fmt: skip
    res["vector"] = vec
    return res


def gym_lines(g: dict[str, Any] | None) -> list[str]:
    """The bench table's lines about the environment."""
    if not g:
        return []
    if g.get("value") is None:
        return [f"gym: n/a ({g.get('reason')})"]
    v = g["vector"]
    return [
        f"gym env.step {g['env_step_us']:.0f} us vs bare plant step {g['bare_step_us']:.0f} us (CPU) -> "
        f"{g['value']:.2f}x (target {g['target']}: {'PASS' if g['pass'] else 'FAIL'}); vector: "
        f"{v['sync_1']['env_steps_per_s']:.0f} env-steps/s with 1 env, {v['async_2']['env_steps_per_s']:.0f} with 2 "
        f"processes ({v['speedup_2_over_1']:.2f}x, {v['cpu_count']} CPUs)"
    ]
