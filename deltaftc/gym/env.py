"""`DeltaFTCEnv`: the testbed's fault episode as a Gymnasium environment on the MuJoCo plant.

One step is one control period (``dt_control``, 1 ms in the shipped scenarios): the policy's
action takes the controller's place; the plant, the sensors, the faults, the observer, the
detector and the diagnosis are the ones every built-in controller runs against.  The period runs
compiled (`deltaftc.gym.compiled.CompiledStepper`: one numba call per step on the compiled
engine's stage functions) wherever the compiled engine could run the episode, else on the Python
engine's stages (`deltaftc.gym.loop.Stepper`: a plug-in controller, observer or detector);
``engine`` ("auto", "compiled", "python") chooses, `engine_used` says which ran; both give the
same numbers bit for bit.  Documented in docs/gym.md.

Observation (a ``Dict`` of float64 boxes; `gymnasium.wrappers.FlattenObservation` makes a vector):

    t                (1,)  s, time of the period
    q                (3,)  m, encoder readings (noisy, with sensor faults; a missing sample holds the previous one)
    q_ref, qd_ref, qdd_ref (3,) the reference's slider positions, velocities, accelerations
    tau_prev         (3,)  N, the previous period's saturated command
    p_cam            (3,)  m, latest platform-position camera sample (only when the scenario has a camera)
    qd_hat, z_hat, residual, f_hat (3,)  observer / detector estimates (only with ``observe_estimates``)

Faults are never in the observation; the ground truth is in ``info``.

Action: ``Box(-limit, limit, (3,))``, slider forces in N.  ``mode="direct"``: the command itself
(limit = the scenario's saturation); ``mode="residual"``: a correction added to the command of
``base_controller`` (a built-in or plug-in controller name; limit = ``residual_limit``, default the
saturation).  Either way the sum is saturated at +-saturation, as in every episode.  An action of
another shape, or with NaN or inf, raises ValueError naming it.

Reward of the step from period k: ``max(-|q(k+1) - q_d(k+1)| / error_scale - effort_weight *
|tau_sat(k)|^2 / (3 saturation^2), worst_step_reward)`` (joint error norm of the true state after
the step, in units of ``error_scale`` = 1 mm; the effort term is the saturated command's mean
squared fraction of the saturation, weight 0.01 by default; ``worst_step_reward`` = the reward at
the error cap, ``max_error`` or 0.6 m, with the command at the saturation).  A step that ends
the episode early (``terminated``) adds the worst continuation's return, ``(n - k1) *
worst_step_reward`` for the periods not run (``info["termination_penalty"]``): failing fast never
scores better than finishing.

Observation bounds: ``t`` in [0, duration], ``q_ref`` in the sliders' travel, ``tau_prev`` in
+-saturation; the rest unbounded.  ``reset()``'s info has a step's keys (the step's at zero).
Version v1 of the ids (docs/gym.md, "Changelog").

``terminated``: the plant diverged (loop-closure violation, tilt, a MuJoCo warning, a reading
outside the model), the joint error exceeded ``max_error`` (default 50 mm), a fault or
disturbance expression is undefined, the base controller raised (status ``error``, its traceback
in ``info["traceback"]``), a slider lock began, or the diagnosis declared a fault beyond an
actuator's authority (``unrecoverable``: no controller tracks a 3-DoF path on two actuators;
controllers/README.md).  ``truncated``: the scenario's duration was reached.

Episodes: ``scenario`` (a built-in name, a TOML path or a `Scenario`) with ``reset(seed=s)``
running its episode with noise seed s (``deltaftc run --seed s``); or ``campaign`` (a built-in
campaign name or spec path): ``reset(seed=s)`` runs episode ``s % episodes`` of the campaign -- its
drawn plant, faults and noise, exactly as `deltaftc campaign` runs it (``options={"episode": i}``
picks one).  Either is deterministic for a seed.  At the episode's end ``info["episode"]`` holds the
status, the reason and `deltaftc.analysis.metrics.episode_metrics` of the record (the criteria and
the diagnosis scorecard of every built-in controller); `DeltaFTCEnv.episode_result` returns the
record itself (an `EpisodeResult`).
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from deltaftc.analysis.metrics import episode_metrics
from deltaftc.campaign.draws import episode_payloads
from deltaftc.campaign.spec import CampaignSpec, load_campaign
from deltaftc.controllers import REGISTRY as CONTROLLERS
from deltaftc.engine import kernel
from deltaftc.engine.episode import ENGINES, prepare_episode
from deltaftc.errors import ConfigError
from deltaftc.gym.compiled import CompiledStepper
from deltaftc.gym.loop import Stepper
from deltaftc.gym.rows import (
    E_AFTER,
    INFO,
    INFO_ARRAYS,
    INFO_SCALARS,
    LAYOUT,
    OBS_END,
    OVER,
    PENALTY,
    REWARD,
    TERMINATED,
    TRUNCATED,
    TRUTH,
    conclude_step,
)
from deltaftc.model.robot import DeltaRobot
from deltaftc.record import EpisodeResult
from deltaftc.scenario.scenario import ControllerSpec, Scenario, load_scenario, parse_scenario
from deltaftc.scenario.trajectory import shared_reference
from deltaftc.sim.mjcf import build_model
from deltaftc.sim.plant import Plant

MODES = ("direct", "residual")
ESTIMATES = ("qd_hat", "z_hat", "residual", "f_hat")


def _box(lo: float = -np.inf, hi: float = np.inf, n: int = 3) -> spaces.Box:
    return spaces.Box(lo, hi, (n,), np.float64)


class DeltaFTCEnv(gym.Env):
    """The fault episode of a scenario (or a campaign's drawn episodes) as a Gymnasium env (module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        scenario: str | Path | Scenario = "paper",
        campaign: str | Path | CampaignSpec | None = None,
        mode: str = "direct",
        base_controller: str | None = None,
        observe_estimates: bool = False,
        duration: float | None = None,
        residual_limit: float | None = None,
        error_scale: float = 1e-3,
        effort_weight: float = 0.01,
        max_error: float | None = 0.05,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 360,
        camera: str = "iso",
        engine: str = "auto",
    ):
        if engine not in ENGINES:
            raise ConfigError(f"engine must be one of {list(ENGINES)}, got {engine!r}")
        self.engine = engine
        if mode not in MODES:
            raise ConfigError(f"mode must be one of {list(MODES)}, got {mode!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.robot = DeltaRobot.default()
        self.spec_c: CampaignSpec | None = None
        if campaign is not None:
            self.spec_c = campaign if isinstance(campaign, CampaignSpec) else load_campaign(campaign)
            base_sc = load_scenario(self.spec_c.scenario_path, self.robot)
            if duration is not None:
                self.spec_c = self.spec_c.with_duration(duration)
            base_sc = dataclasses.replace(base_sc, duration=self.spec_c.duration)
        else:
            base_sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, self.robot)
            if duration is not None:
                base_sc = dataclasses.replace(base_sc, duration=float(duration))
        if len(base_sc.traj_times) < 2:
            raise ConfigError(f"{base_sc.source}: the scenario has no trajectory to track ([trajectory])")
        self.scenario = base_sc
        self.mode = mode
        self.base = self._base_spec(base_sc, base_controller)
        self.error_scale, self.effort_weight = float(error_scale), float(effort_weight)
        self.max_error = None if max_error is None else float(max_error)
        self.observe_estimates = bool(observe_estimates)
        self.render_mode, self.width, self.height, self.camera = render_mode, int(width), int(height), camera
        sat = float(base_sc.saturation)
        limit = sat if mode == "direct" or residual_limit is None else float(residual_limit)
        self.action_space = spaces.Box(-limit, limit, (3,), np.float64)
        travel = (self.robot.params.q_min, self.robot.params.q_max)
        obs: dict[str, spaces.Space] = {
            "t": _box(0.0, base_sc.duration, 1),
            "q": _box(),  # a faulty encoder may read anything
            "q_ref": _box(*travel),  # the reference lies in the sliders' travel (its inverse kinematics checks it)
            "qd_ref": _box(),
            "qdd_ref": _box(),
            "tau_prev": _box(-sat, sat),
        }
        if base_sc.camera.enabled:
            obs["p_cam"] = _box()
        if self.observe_estimates:
            obs.update({k: _box() for k in ESTIMATES})
        self.observation_space = spaces.Dict(obs)
        self._obs_slices = [(key, LAYOUT[key]) for key in self.observation_space.spaces]
        # the worst reward of a step: the error at its cap, the command at the saturation
        self.error_cap = self.max_error if self.max_error is not None else ERROR_CAP
        self.max_error_bound = math.inf if self.max_error is None else self.max_error  # conclude_step's
        self._conclusion = np.zeros(5)
        self.worst_step_reward = -self.error_cap / self.error_scale - self.effort_weight
        self._stepper: Stepper | CompiledStepper | None = None
        self._ended = True
        self._truth: list[Any] = []
        self._truth_edges: list[float] = []
        self._truth_cache = None
        self.engine_used: str | None = None
        self._renderer: Any = None
        self._render_model: Any = None
        self.episode_index: int | None = None

    # -- set-up ---------------------------------------------------------------------------------
    def _base_spec(self, sc: Scenario, name: str | None) -> ControllerSpec:
        """The base controller (residual mode; in direct mode it only fills the episode's slot)."""
        if name is None:
            if self.mode == "residual":
                raise ConfigError(f"mode='residual' needs a base_controller (one of {sorted(CONTROLLERS)})")
            return sc.controllers[0]
        known = {**sc.declared, **{c.name: c for c in sc.controllers}}
        if name not in known and name not in CONTROLLERS:
            raise ConfigError(
                f"base_controller: unknown controller {name!r} (scenario has {sorted(known)}; "
                f"registry, plug-ins included, has {sorted(CONTROLLERS)})"
            )
        return sc.with_controllers([name]).controllers[0]

    def _episode_scenario(self, seed: int | None, options: dict[str, Any]) -> Scenario:
        """The scenario of the episode reset() starts (module docstring, "Episodes")."""
        if self.spec_c is None:
            if "noise_seed" in options:
                noise = int(options["noise_seed"])
            elif seed is not None:
                noise = int(seed)
            else:
                noise = int(self.np_random.integers(0, 2**31 - 1))
            self.episode_index = None
            return self.scenario.with_seed(noise)
        spec = self.spec_c
        if "episode" in options:
            index = int(options["episode"])
        elif seed is not None:
            index = int(seed) % spec.episodes
        else:
            index = int(self.np_random.integers(0, spec.episodes))
        if not 0 <= index < spec.episodes:
            raise ConfigError(f"options['episode'] must be in [0, {spec.episodes}), got {index}")
        p = episode_payloads(spec, [index])[0]
        sc = parse_scenario(p["scenario"], p["source"], self.robot)
        self.episode_index = index
        return dataclasses.replace(sc.with_controllers([self.base.name]), duration=spec.duration)

    # -- the Gymnasium API -----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.start(seed, options or {})
        return self._observation(), self._info(0, self._stepper.row[TRUTH].copy(), stepped=False)

    def start(self, seed: int | None, options: dict[str, Any], row: np.ndarray | None = None,
              action: np.ndarray | None = None, batch: bool = False) -> None:  # fmt: skip
        """Set up and begin the episode of a reset (its first period's first half).  ``row`` /
        ``action``: the buffers the stepper writes and reads (`deltaftc.gym.vector` passes rows of
        its batched arrays); ``batch``: compile the batched step too."""
        sc = self._episode_scenario(seed, options)
        base = self.base if self.spec_c is None else sc.controllers[0]
        plant = Plant(sc.plant, substeps=1, model=build_model(sc.plant, sc.plant_params))
        e = prepare_episode(sc, base, robot=self.robot, reference=shared_reference(sc, self.robot), plant=plant)
        label = "policy" if self.mode == "direct" else f"{base.name}+policy"
        why = kernel.unsupported_reason(sc, base, plant) if self.engine != "python" else "engine='python'"
        if why is not None and self.engine == "compiled":
            raise kernel.EngineUnavailable(f"DeltaFTCEnv(engine='compiled'): {why}")
        make = CompiledStepper if why is None else Stepper
        self._stepper = make(e, label, self.mode == "residual", row=row, action=action, batch=batch)
        self.engine_used = "compiled" if why is None else "python"
        self._k = 0
        locks = sorted(f.onset for f in sc.faults.locked())
        self.lock_onset = locks[0] if locks else math.inf
        # the first period the lock holds the slider (t_k >= its onset; e.n: no lock)
        self.lock_k = int(np.searchsorted(e.t, self.lock_onset - 1e-12)) if locks else int(e.n)
        self._truth = [(f.active_windows, "actuator", [f"actuator {c}" for c in f.channels()], f.label or f.type, None)
                       for f in sc.faults.actuator]  # fmt: skip
        self._truth += [(((f.onset, f.onset + f.duration),), "sensor", [f"{f.sensor} {f.channel}"], f.label or f.type,
                         f.channel if f.sensor == "encoder" else None) for f in sc.sensor_faults]  # fmt: skip
        # membership of the truth windows changes only at these times (truth_at caches between them)
        self._truth_edges = sorted({x for windows, *_ in self._truth for a, b in windows for x in (a - 1e-12, b)})
        self._truth_cache: tuple[int, Any] | None = None
        if not self._stepper.begin():  # the first reading is outside the model: nothing to control
            raise ConfigError(f"{sc.source}: the episode's first reading is outside the model ({self._stepper.reason})")
        self._ended = False
        spec = getattr(self, "spec", None)
        limit = getattr(spec, "max_episode_steps", None)
        if limit is not None and limit < e.n and not getattr(self, "_warned_limit", False):
            self._warned_limit = True
            gym.logger.warn(
                f"{sc.source}: the episode has {e.n} periods but the id's max_episode_steps is {limit}: the "
                f"TimeLimit wrapper truncates it there (gym.make(..., max_episode_steps={e.n}) runs it whole)"
            )

    def step(self, action: Any):
        st = self._stepper
        if st is None or self._ended:
            raise RuntimeError("DeltaFTCEnv.step: call reset() first (or again: the episode has ended)")
        a = _check_action(action)
        k = st.k
        truth = st.row[TRUTH].copy()  # period k's ground truth, before the step overwrites the row
        st.advance(a)
        if st.traceback is not None:  # the base controller raised: the period did not run
            self._ended = True
            penalty = (st.e.n - k) * self.worst_step_reward
            info = self._info(k, truth, stepped=False, penalty=penalty)
            info["traceback"] = st.traceback
            info["episode"] = self._episode_info()
            return self._observation(), float(penalty), True, False, info
        terminated, truncated, reward, penalty = self.conclude(k)
        info = self._info(k, truth, penalty=penalty)
        self._k = k + 1
        if terminated or truncated:
            self._ended = True
            info["episode"] = self._episode_info()
        return self._observation(), reward, terminated, truncated, info

    def conclude(self, k: int) -> tuple[bool, bool, float, float]:
        """After the step from period k: (terminated, truncated, reward, its termination penalty) --
        `deltaftc.gym.rows.conclude_step`, the rule the vector env runs inside its compiled step."""
        st = self._stepper
        e, out = st.e, self._conclusion
        conclude_step(st.row, k, e.n, self.lock_k, st.done, self.max_error_bound, self.error_scale,
                      self.effort_weight, e.scenario.saturation, self.worst_step_reward, out)  # fmt: skip
        if out[OVER]:
            self.stop_over(k)
        return bool(out[TERMINATED]), bool(out[TRUNCATED]), float(out[REWARD]), float(out[PENALTY])

    def stop_over(self, k: int) -> None:
        """End the episode after period k: the joint error exceeded ``max_error``."""
        st = self._stepper
        e, err = st.e, float(st.row[E_AFTER])
        st.stop(k, "diverged", f"t={e.t[k] + e.scenario.dt_control:.3f} s: joint error {err * 1e3:.1f} mm > "
                f"max_error {self.max_error * 1e3:.1f} mm")  # fmt: skip

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._stepper is None:
            return None
        from deltaftc.viz.video.gl import make_renderer  # GL: only when rendering

        plant = self._stepper.e.plant
        if self._renderer is None or self._render_model is not plant.model:
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = make_renderer(plant.model, self.width, self.height)
            self._render_model = plant.model
        self._renderer.update_scene(plant.data, camera=self.camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- what the policy and the caller see --------------------------------------------------------
    def _observation(self) -> dict[str, np.ndarray]:
        o = self._stepper.row[:OBS_END].copy()
        return {key: o[sl] for key, sl in self._obs_slices}

    def truth_at(self, t: float) -> tuple[list[str], list[str], list[str], np.ndarray]:
        """The fault classes, components and labels active at time t, and the faulty encoders (0/1)."""
        classes, comps, labels, enc = self.truth_of_segment(t)
        return list(classes), list(comps), list(labels), enc.copy()

    def truth_of_segment(self, t: float) -> tuple[list[str], list[str], list[str], np.ndarray]:
        """`truth_at`'s values as cached for the truth windows' segment holding t (shared: copy
        before keeping or changing them)."""
        seg = bisect.bisect_right(self._truth_edges, t)
        if self._truth_cache is None or self._truth_cache[0] != seg:
            self._truth_cache = (seg, self._truth_of(t))
        return self._truth_cache[1]

    def _truth_of(self, t: float) -> tuple[list[str], list[str], list[str], np.ndarray]:
        classes, comps, labels, enc = [], [], [], np.zeros(3)
        for windows, cls, comp, label, channel in self._truth:
            if any(a - 1e-12 <= t < b for a, b in windows):
                if cls not in classes:
                    classes.append(cls)
                comps += comp
                labels.append(label)
                if channel is not None:
                    enc[channel - 1] = 1.0
        return classes, comps, labels, enc

    def _info(self, k: int, truth: np.ndarray, stepped: bool = True, penalty: float = 0.0) -> dict[str, Any]:
        """Ground truth (``truth``: a copy of period k's TRUTH block of the row) and per-step metrics of
        period k (after its step when `stepped`; else the step's keys at zero, as at a reset)."""
        st = self._stepper
        row = st.row
        t = float(st.e.t[k])
        classes, comps, labels, enc = self.truth_at(t)
        info: dict[str, Any] = {
            "t": t,
            "fault_active": bool(classes),
            "fault_class": "+".join(sorted(classes)) if classes else "none",
            "fault_components": comps,
            "fault_labels": labels,
            "sensor_fault_channels": enc,
            "q_true": truth[0:3],
            "error_norm": float(truth[3]),
            "detected": bool(truth[4]),
        }
        block = row[INFO].copy() if stepped else np.zeros(INFO.stop - INFO.start)  # views of it go out
        for key, sl in INFO_ARRAYS:
            info[key] = block[sl]
        for key, i in INFO_SCALARS:
            info[key] = float(block[i])
        info["termination_penalty"] = penalty
        if self.episode_index is not None:
            info["campaign_episode"] = self.episode_index
        return info

    def _episode_info(self) -> dict[str, Any]:
        r = self.episode_result()
        return {"status": r.status, "reason": r.reason, "periods": r.n, "metrics": episode_metrics(r)}

    def episode_result(self) -> EpisodeResult:
        """The record of the current (or just ended) episode, as `run_episode` returns it."""
        if self._stepper is None:
            raise RuntimeError("DeltaFTCEnv.episode_result: no episode yet (call reset())")
        st = self._stepper
        return st.result(None if st.done else max(1, self._k))


ERROR_CAP = 0.6  # m, the joint error a step is charged at most when max_error is None (sqrt(3) x the 0.34 m travel)


def _check_action(action: Any) -> np.ndarray:
    """The action as a float (3,) array; ValueError naming what is wrong with it."""
    a = action
    if type(a) is not np.ndarray or a.dtype != np.float64:
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"action must be 3 slider forces in N (a sequence of 3 numbers), got {action!r}: {exc}"
            ) from None
    if a.shape != (3,):
        raise ValueError(f"action must have shape (3,) (slider forces in N), got shape {a.shape}")
    if not (math.isfinite(a[0]) and math.isfinite(a[1]) and math.isfinite(a[2])):
        bad = ", ".join(f"{i + 1}: {a[i]}" for i in range(3) if not math.isfinite(a[i]))
        raise ValueError(f"action must be finite (N), got non-finite slider forces on channel {bad}")
    return a
