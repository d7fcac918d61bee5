"""Two policies through the Gymnasium environment, scored like the built-in controllers.

Trains nothing: a random policy and a joint-space PD policy (gravity from the robot's model,
velocity by differencing the encoder readings) each run the paper's fault episode through
``deltaftc/DeltaFTC-v1``; the script prints their criteria and diagnosis scorecard (the same
`episode_metrics` as `deltaftc run` writes to metrics.json) beside the built-in ``ftc_hinf`` run
through the same environment in residual mode with a zero correction.

    MUJOCO_GL=egl .venv/bin/python tools/gym_example.py [--duration 4] [--seed 0]
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import deltaftc.gym  # noqa: F401 - registers deltaftc/DeltaFTC-v1


class PD:
    """tau = G(q) + Kp (q_ref - q) + Kd (qd_ref - qd), qd from the difference of two readings."""

    def __init__(self, robot, dt: float, kp: float = 4000.0, kd: float = 120.0):
        self.robot, self.dt, self.kp, self.kd = robot, dt, kp, kd
        self.prev = None

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        q = obs["q"]
        qd = np.zeros(3) if self.prev is None else (q - self.prev) / self.dt
        self.prev = q.copy()
        g = np.asarray(self.robot.model_terms(q).G, float)
        return g + self.kp * (obs["q_ref"] - q) + self.kd * (obs["qd_ref"] - qd)


def run(env: gym.Env, policy, seed: int) -> dict:
    obs, _ = env.reset(seed=seed)
    total = 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += reward
        if terminated or truncated:
            return {"return": total, **info["episode"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    env = gym.make("deltaftc/DeltaFTC-v1", duration=a.duration)
    u = env.unwrapped
    rng = np.random.default_rng(a.seed)
    rows = {
        "random": run(env, lambda obs: rng.uniform(-100.0, 100.0, 3), a.seed),
        "pd": run(env, PD(u.robot, u.scenario.dt_control), a.seed),
    }
    builtin = gym.make("deltaftc/DeltaFTC-v1", duration=a.duration, mode="residual", base_controller="ftc_hinf")
    rows["ftc_hinf (built-in)"] = run(builtin, lambda obs: np.zeros(3), a.seed)
    cols = ("status", "periods", "return", "ITAE", "rms_error_after_fault", "max_error", "control_tv",
            "detection_delay", "false_alarms", "isolated_channels")  # fmt: skip
    print(f"{'policy':<20}" + "".join(f"{c:>24}" for c in cols))
    for name, r in rows.items():
        m = r["metrics"]
        vals = [r["status"], r["periods"], r["return"]] + [m.get(c) for c in cols[3:]]
        cells = [f"{v:.4g}" if isinstance(v, float) else str(v) for v in vals]
        print(f"{name:<20}" + "".join(f"{c:>24}" for c in cells))
    for name, r in rows.items():
        if r["reason"]:
            print(f"{name}: {r['reason']}")
    for name, r in rows.items():
        for f in r["metrics"]["faults"]:
            print(f"{name}: fault {f['label']!r} ({f['class']}, channels {f['channels']}): detected at "
                  f"{f['detected_at']}, delay {f['delay']}, classified as {f['classified_as'][:1]}")  # fmt: skip


if __name__ == "__main__":
    main()
