"""`DeltaFTCVectorEnv`: N fault episodes stepped in one compiled call (docs/gym.md, "Many environments").

``gymnasium.make_vec("deltaftc/DeltaFTC-v1", num_envs=N)`` builds this class (each id's
``vector_entry_point``).  Its members are `deltaftc.gym.env.DeltaFTCEnv` instances -- their set-up,
seeding, spaces, reward and termination are theirs -- but a step runs every member's period in
one call of a compiled function that loops over the members in numba threads
(`deltaftc.gym.compiled.CompiledBatch`), and the batched observation, reward and info are slices
of one (N, ROW) array the members' steps wrote (`deltaftc.gym.rows`).  Member i of
``reset(seed=[s0, s1, ...])`` is the episode a single env runs after ``reset(seed=si)``, step for
step (tests/test_gym.py); ``reset(seed=s)`` seeds member i with s + i, as Gymnasium's own vector
envs do.  A member that ended is reset by the next `step` (``AutoresetMode.NEXT_STEP``: that step
ignores its action and returns its first observation with reward 0), from its own random
generator, as a single env's ``reset()`` without a seed would.  Where a member's episode cannot run
compiled (a plug-in controller without a compiled law, a plug-in observer or detector), every
member is stepped by its own `DeltaFTCEnv.step` instead: the same numbers, without the batch's speed.

``max_episode_steps`` (Gymnasium passes the id's): a member is truncated after that many steps, as
the ``TimeLimit`` wrapper truncates a single env.  ``threads``: numba threads for the batched call
(default: numba's, the machine's cores).
"""

from __future__ import annotations

import bisect
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from deltaftc.errors import ConfigError
from deltaftc.gym.compiled import CompiledBatch, CompiledStepper
from deltaftc.gym.env import DeltaFTCEnv
from deltaftc.gym.rows import (
    INFO,
    INFO_ARRAYS,
    INFO_SCALARS,
    OBS_END,
    OVER,
    PENALTY,
    REWARD,
    ROW,
    TERMINATED,
    TRUNCATED,
    TRUTH,
)

__all__ = ["DeltaFTCVectorEnv"]


class DeltaFTCVectorEnv(VectorEnv):
    """N `DeltaFTCEnv` members stepped together (module docstring); keywords as `DeltaFTCEnv`'s."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, threads: int | None = None,
                 **kwargs: Any):  # fmt: skip
        if not isinstance(num_envs, int | np.integer) or isinstance(num_envs, bool) or num_envs < 1:
            raise ConfigError(f"num_envs must be a whole number >= 1, got {num_envs!r}")
        if max_episode_steps is not None and (
            not isinstance(max_episode_steps, int | np.integer) or max_episode_steps < 1
        ):
            raise ConfigError(f"max_episode_steps must be None or a whole number >= 1, got {max_episode_steps!r}")
        self.num_envs = int(num_envs)
        self.envs = [DeltaFTCEnv(**kwargs) for _ in range(self.num_envs)]
        e0 = self.envs[0]
        self.render_mode = e0.render_mode
        self.single_observation_space = e0.observation_space
        self.single_action_space = e0.action_space
        self.observation_space = batch_space(e0.observation_space, self.num_envs)
        self.action_space = batch_space(e0.action_space, self.num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.threads = threads
        n = self.num_envs
        self.rows = np.zeros((n, ROW))
        self.actions = np.zeros((n, 3))
        self._batch: CompiledBatch | None = None
        self._ended = np.zeros(n, bool)
        self._steps = np.zeros(n, np.int64)
        self._lock_k = np.zeros(n, np.int64)  # first period a slider lock holds (n: none)
        self._obs_slices = e0._obs_slices
        self._started = False
        self._has_truth = np.zeros(n, bool)  # members whose episode has faults (ground truth to show)
        # each member's ground truth for the info, valid for times in [_seg_lo, _seg_hi)
        self._seg_lo, self._seg_hi = np.full(n, np.inf), np.full(n, -np.inf)
        self._classes = np.full(n, "none", dtype=object)
        self._active = np.zeros(n, bool)
        self._enc = np.zeros((n, 3))

    # -- members ---------------------------------------------------------------------------------
    def _start(self, i: int, seed: int | None, options: dict[str, Any]) -> None:
        env = self.envs[i]
        gym.Env.reset(env, seed=seed)  # the member's random generator, as its own reset() seeds it
        env.start(seed, options, row=self.rows[i], action=self.actions[i], batch=True)
        self._lock_k[i] = env.lock_k  # the rule's first locked period (shared with the batch, `set_rule`)
        self._steps[i] = 0
        self._ended[i] = False
        self._has_truth[i] = bool(env._truth)
        self._seg_lo[i], self._seg_hi[i] = np.inf, -np.inf  # nothing computed for the new episode yet
        # new arrays (copy on write): those given out with earlier infos never change
        self._classes, self._active, self._enc = self._classes.copy(), self._active.copy(), self._enc.copy()
        self._classes[i], self._active[i], self._enc[i] = "none", False, 0.0

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"reset(seed=...): {len(seeds)} seeds for {n} environments")
        for i in range(n):
            self._start(i, seeds[i], options or {})
        steppers = [env._stepper for env in self.envs]
        same = all(isinstance(s, CompiledStepper) for s in steppers) and len({s.fns[2] for s in steppers}) == 1
        self._batch = CompiledBatch(steppers) if same else None
        if self._batch is not None:
            e0 = self.envs[0]
            rule = (e0.max_error_bound, e0.error_scale, e0.effort_weight, e0._stepper.e.scenario.saturation,
                    e0.worst_step_reward)  # fmt: skip
            self._batch.set_rule(rule, self._lock_k)
        self._started = True
        everyone = np.ones(n, bool)
        return self._observation(), self._infos(everyone, np.zeros(n), stepped=False)

    # -- a step ----------------------------------------------------------------------------------
    def step(self, actions: Any):
        if not self._started:
            raise RuntimeError("DeltaFTCVectorEnv.step: call reset() first")
        n = self.num_envs
        a = actions if type(actions) is np.ndarray and actions.dtype == np.float64 else np.asarray(actions, float)
        if a.shape != (n, 3):
            raise ValueError(f"actions must have shape ({n}, 3) (slider forces in N per environment), got {a.shape}")
        if not math.isfinite(float(a.sum())) and not np.isfinite(a).all():
            i, c = np.argwhere(~np.isfinite(a))[0]
            raise ValueError(f"actions must be finite (N), got {a[i, c]} for environment {i}, channel {c + 1}")
        restart = self._ended.copy()
        live = ~restart
        self.actions[:] = a
        before = self.rows[:, : TRUTH.stop].copy()  # each live member's period k, before the step overwrites it
        truth, t = before[:, TRUTH], before[:, 0]  # its ground truth and time
        ks = self._batch.ks.copy() if self._batch is not None else np.array([env._stepper.k for env in self.envs])
        extra: dict[int, dict[str, Any]] = {}
        if self._batch is not None:
            self._batch.advance(live) if self.threads is None else self._advance_threads(live)
            terminated, truncated, rewards, penalties = self._conclude(ks)
        else:  # a member that runs in Python: each member's own step
            rewards, penalties = np.zeros(n), np.zeros(n)
            terminated, truncated = np.zeros(n, bool), np.zeros(n, bool)
            for i in np.flatnonzero(live):
                env = self.envs[i]
                _, r, te, tr, info = env.step(a[i])
                rewards[i], terminated[i], truncated[i] = r, te, tr
                penalties[i] = info["termination_penalty"]
                extra[i] = {k: info[k] for k in ("traceback", "episode") if k in info}
        self._steps += live
        if self.max_episode_steps is not None:
            truncated |= live & ~terminated & (self._steps >= self.max_episode_steps)
        ended = terminated | truncated
        for i in np.flatnonzero(live & ended) if ended.any() else ():
            env = self.envs[i]
            env._k = int(ks[i]) + 1
            env._ended = True
            extra.setdefault(i, {}).setdefault("episode", None)
            if extra[i]["episode"] is None:
                extra[i]["episode"] = env._episode_info()
        self._ended = ended
        for i in np.flatnonzero(restart) if restart.any() else ():  # autoreset (NEXT_STEP): the next episode
            self._start(i, None, {})
            if self._batch is not None:
                self._batch.replace(i, self.envs[i]._stepper)
        infos = self._infos(live, penalties, stepped=True, truth=truth, restart=restart, extra=extra, t=t)
        return self._observation(), rewards, terminated, truncated, infos

    def _advance_threads(self, live: np.ndarray) -> None:
        import numba

        old = numba.get_num_threads()
        numba.set_num_threads(max(1, min(int(self.threads), numba.config.NUMBA_NUM_THREADS)))
        try:
            self._batch.advance(live)
        finally:
            numba.set_num_threads(old)

    def _conclude(self, ks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Each live member's step as the batched call concluded it (`deltaftc.gym.rows.conclude_step`,
        `DeltaFTCEnv.conclude`'s rule), as arrays; a member over max_error is stopped here."""
        out = self._batch.out  # zero for the members not stepped
        if out[:, OVER].any():
            for i in np.flatnonzero(out[:, OVER]):
                self.envs[i].stop_over(int(ks[i]))
        return out[:, TERMINATED] != 0.0, out[:, TRUNCATED] != 0.0, out[:, REWARD].copy(), out[:, PENALTY].copy()

    # -- what the caller sees --------------------------------------------------------------------
    def _observation(self) -> dict[str, np.ndarray]:
        o = self.rows[:, :OBS_END].copy()
        return {key: o[:, sl] for key, sl in self._obs_slices}

    def _infos(self, live: np.ndarray, penalties: np.ndarray, stepped: bool,
               truth: np.ndarray | None = None, restart: np.ndarray | None = None,
               extra: dict[int, dict[str, Any]] | None = None, t: np.ndarray | None = None) -> dict[str, Any]:  # fmt: skip
        """Gymnasium's batched info: each key an array over the members with its ``_key`` mask (a
        member reset by this step shows its reset's info, as `DeltaFTCEnv.reset` gives it)."""
        n = self.num_envs
        rows = self.rows
        if truth is None:
            truth = rows[:, TRUTH]
        if restart is not None and restart.any():
            truth = truth.copy()
            truth[restart] = rows[restart][:, TRUTH]
        t = rows[:, 0].copy() if t is None else t  # the sensed period's time (its row's first entry)
        if restart is not None and restart.any():
            t[restart] = rows[restart, 0]
        mask = np.ones(n, bool)
        info: dict[str, Any] = {"t": t}
        # each member's ground truth changes only where its truth windows open or close: recomputed
        # for the members whose time left the segment it was last computed for
        stale = self._has_truth & ((t < self._seg_lo) | (t >= self._seg_hi))
        if stale.any():  # new arrays (copy on write): those given out with earlier infos never change
            self._classes, self._active, self._enc = self._classes.copy(), self._active.copy(), self._enc.copy()
        for i in np.flatnonzero(stale) if stale.any() else ():
            env = self.envs[i]
            cl, _comps, _labels, enc_i = env.truth_of_segment(t[i])  # cached: read, not kept
            edges = env._truth_edges
            seg = bisect.bisect_right(edges, t[i])
            self._seg_lo[i] = edges[seg - 1] if seg > 0 else -np.inf
            self._seg_hi[i] = edges[seg] if seg < len(edges) else np.inf
            self._enc[i] = enc_i
            self._active[i] = bool(cl)
            self._classes[i] = "+".join(sorted(cl)) if cl else "none"
        info.update(fault_active=self._active, fault_class=self._classes, sensor_fault_channels=self._enc)
        info.update(q_true=truth[:, 0:3].copy(), error_norm=truth[:, 3].copy(), detected=truth[:, 4] != 0.0)
        block = rows[:, INFO].copy()  # the step's keys, one copy (views of it go out)
        if not stepped:
            block[:] = 0.0
        elif not live.all():
            block[~live] = 0.0
        for key, sl in INFO_ARRAYS:
            info[key] = block[:, sl]
        for key, i in INFO_SCALARS:
            info[key] = block[:, i]
        info["termination_penalty"] = penalties.copy()
        info.update(dict.fromkeys(["_" + key for key in info], mask))
        for i, more in (extra or {}).items():
            for key, value in more.items():
                if key not in info:
                    info[key] = np.full(n, None, dtype=object)
                    info["_" + key] = np.zeros(n, bool)
                info[key][i] = value
                info["_" + key][i] = True
        if self.envs[0].spec_c is not None:
            info["campaign_episode"] = np.array([env.episode_index for env in self.envs])
            info["_campaign_episode"] = mask
        return info

    def episode_result(self, i: int) -> Any:
        """Member i's record of its current (or just ended) episode (`DeltaFTCEnv.episode_result`)."""
        env = self.envs[i]
        if not env._ended:  # a live member's period count: the batch keeps it (or the member's stepper)
            env._k = int(self._batch.ks[i]) if self._batch is not None else env._stepper.k
        return env.episode_result()

    def render(self) -> tuple[np.ndarray, ...] | None:
        if self.render_mode != "rgb_array":
            return None
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()
