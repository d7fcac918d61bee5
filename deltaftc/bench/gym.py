"""The Gymnasium environment's cost (deltaftc.gym): env.step against the bare MuJoCo plant step, and
the throughput of the vector env against Gymnasium's own sync vectoriser.

The bare step is the plant alone replaying the commands of the same episode from Python (ctrl,
applied force, the MuJoCo sub-steps: `deltaftc.bench.closed_loop.bare_plant`); env.step is the
same episode through `DeltaFTCEnv` in direct mode (compiled stepper), the recorded saturated
commands as actions: readings, sensor diagnosis, observer, detector, the observation and the
ground truth in info.  Repetitions of the two alternate, so a slow moment of the machine falls on
both.

Throughput: residual mode on ftc_hinf with zero actions, ``gymnasium.make_vec(id, N)`` (this
package's `DeltaFTCVectorEnv`, one compiled call per step, numba threads) for N = 1, 2, 8 against
``make_vec(id, N, vectorization_mode="sync")`` (N `DeltaFTCEnv` stepped one after another) for
N = 1, 8, alternating, medians of the repetitions.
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
    res["vector"] = bench_vector(quick, log)
    return res


TARGET_VEC8_OVER_SYNC8 = 3.0  # make_vec(id, 8) / make_vec(id, 8, vectorization_mode="sync"), env-steps/s
TARGET_VEC2_OVER_VEC1 = 1.7  # make_vec(id, 2) / make_vec(id, 1), on 2 cores or more


def bench_vector(quick: bool = False, log: Callable[[str], None] = lambda s: None) -> dict[str, Any]:
    """env-steps/s of make_vec's default (this package's vector env) and of its sync mode."""
    import gymnasium as gym

    import deltaftc.gym  # noqa: F401 - registers the ids

    steps = 200 if quick else 600
    cases = [("vector", 1), ("vector", 2), ("vector", 8), ("sync", 1), ("sync", 8)]
    envs = {}
    for mode, n in cases:
        kw = {} if mode == "vector" else {"vectorization_mode": "sync"}
        envs[(mode, n)] = gym.make_vec("deltaftc/DeltaFTC-v1", num_envs=n, duration=2.0, mode="residual",
                                       base_controller="ftc_hinf", **kw)  # fmt: skip
    rates: dict[tuple[str, int], list[float]] = {c: [] for c in cases}
    for _ in range(2 if quick else 7):  # every case once per round: a round's ratios are side by side
        for (mode, n), venv in envs.items():
            venv.reset(seed=list(range(n)))
            zero = np.zeros((n, 3))
            venv.step(zero)  # compiled (or loaded from the cache) before timing
            with timed() as tm:
                for _ in range(steps):
                    venv.step(zero)
            rates[(mode, n)].append(n * steps / tm.wall)
    for venv in envs.values():
        venv.close()
    vec: dict[str, Any] = {f"{mode}_{n}": {"envs": n, "env_steps_per_s": median(r)} for (mode, n), r in rates.items()}
    # the ratios: the median over the rounds of each round's ratio (its two sides measured one after
    # the other), and their range -- on a VM whose speed moves from minute to minute
    r8 = [a / b for a, b in zip(rates[("vector", 8)], rates[("sync", 8)], strict=True)]
    r2 = [a / b for a, b in zip(rates[("vector", 2)], rates[("vector", 1)], strict=True)]
    v8, v2 = median(r8), median(r2)
    vec["vec8_over_sync8_range"] = [min(r8), max(r8)]
    vec["vec2_over_vec1_range"] = [min(r2), max(r2)]
    cpus = os.cpu_count() or 1
    vec.update(
        vec8_over_sync8=v8,
        vec8_target=f">= {TARGET_VEC8_OVER_SYNC8:g}",
        vec8_pass=bool(v8 >= TARGET_VEC8_OVER_SYNC8),
        vec2_over_vec1=v2,
        vec2_target=f">= {TARGET_VEC2_OVER_VEC1:g} (2 cores or more)",
        vec2_pass=bool(v2 >= TARGET_VEC2_OVER_VEC1) if cpus >= 2 else None,
        cpu_count=cpus,
        steps=steps,
        mode="residual on ftc_hinf, zero actions, 2 s episodes",
    )
    log(f"  vector env: {vec['vector_1']['env_steps_per_s']:.0f} / {vec['vector_2']['env_steps_per_s']:.0f} / "
        f"{vec['vector_8']['env_steps_per_s']:.0f} env-steps/s with 1 / 2 / 8 envs; sync "
        f"{vec['sync_1']['env_steps_per_s']:.0f} / {vec['sync_8']['env_steps_per_s']:.0f} with 1 / 8 -> "
        f"8 envs {v8:.2f}x sync, 2 envs {v2:.2f}x 1")  # fmt: skip
    return vec


def gym_lines(g: dict[str, Any] | None) -> list[str]:
    """The bench table's lines about the environment."""
    if not g:
        return []
    if g.get("value") is None:
        return [f"gym: n/a ({g.get('reason')})"]
    v = g["vector"]

    def verdict(ok: bool | None) -> str:
        return "n/a" if ok is None else ("PASS" if ok else "FAIL")

    return [
        f"gym env.step {g['env_step_us']:.0f} us vs bare plant step {g['bare_step_us']:.0f} us (CPU) -> "
        f"{g['value']:.2f}x (target {g['target']}: {verdict(g['pass'])})",
        f"gym vector env {v['vector_1']['env_steps_per_s']:.0f} / {v['vector_2']['env_steps_per_s']:.0f} / "
        f"{v['vector_8']['env_steps_per_s']:.0f} env-steps/s with 1 / 2 / 8 envs, make_vec sync "
        f"{v['sync_1']['env_steps_per_s']:.0f} / {v['sync_8']['env_steps_per_s']:.0f} with 1 / 8: 8 envs "
        f"{v['vec8_over_sync8']:.2f}x sync (target {v['vec8_target']}: {verdict(v['vec8_pass'])}), 2 envs "
        f"{v['vec2_over_vec1']:.2f}x 1 (target {v['vec2_target']}: {verdict(v['vec2_pass'])}; {v['cpu_count']} CPUs)",
    ]
