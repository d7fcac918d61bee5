"""`DeltaFTCEnv`: the testbed's fault episode as a Gymnasium environment on the MuJoCo plant.

One step is one control period (``dt_control``, 1 ms in the shipped scenarios) of the Python
engine's loop (`deltaftc.gym.loop.Stepper`): the policy's action takes the controller's place;
the plant, the sensors, the faults, the observer, the detector and the diagnosis are the ones
every built-in controller runs against.  Documented in docs/gym.md.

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

Reward of the step from period k: ``-|q(k+1) - q_d(k+1)| / error_scale - effort_weight *
|tau_sat(k)|^2 / (3 saturation^2)`` (joint error norm of the true state after the step, in units of
``error_scale`` = 1 mm; the effort term is the saturated command's mean squared fraction of the
saturation, weight 0.01 by default).

``terminated``: the plant diverged (loop-closure violation, tilt, a MuJoCo warning, a reading
outside the model), the joint error exceeded ``max_error`` (default 50 mm), a fault or
disturbance expression is undefined, the base controller raised (status ``error``, its traceback
in ``info["traceback"]``), or a slider lock began (``unrecoverable``: no controller tracks a 3-DoF
path on two actuators).  ``truncated``: the scenario's duration was reached.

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

import dataclasses
import json
import math
import traceback
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from deltaftc.analysis.metrics import episode_metrics
from deltaftc.campaign.draws import episode_payloads
from deltaftc.campaign.spec import CampaignSpec, load_campaign
from deltaftc.controllers import REGISTRY as CONTROLLERS
from deltaftc.engine.episode import prepare_episode
from deltaftc.errors import ConfigError
from deltaftc.gym.loop import Sensed, Stepper
from deltaftc.model.robot import DeltaRobot
from deltaftc.record import SERIES, EpisodeResult
from deltaftc.scenario.scenario import ControllerSpec, Scenario, load_scenario, parse_scenario
from deltaftc.scenario.trajectory import Reference, scenario_reference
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
    ):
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
        obs: dict[str, spaces.Space] = {
            "t": _box(0.0, base_sc.duration, 1),
            "q": _box(),
            "q_ref": _box(),
            "qd_ref": _box(),
            "qdd_ref": _box(),
            "tau_prev": _box(-sat, sat),
        }
        if base_sc.camera.enabled:
            obs["p_cam"] = _box()
        if self.observe_estimates:
            obs.update({k: _box() for k in ESTIMATES})
        self.observation_space = spaces.Dict(obs)
        self._refs: dict[str, Reference] = {}
        self._models: dict[str, Any] = {}
        self._stepper: Stepper | None = None
        self._s: Sensed | None = None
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

    def _reference(self, sc: Scenario) -> Reference:
        key = json.dumps([sc.traj_times.tolist(), sc.traj_points.tolist(), sc.duration, sc.dt_control])
        if key not in self._refs:
            self._refs.clear()
            self._refs[key] = scenario_reference(sc, self.robot)
        return self._refs[key]

    def _model(self, sc: Scenario) -> Any:
        key = json.dumps([sc.plant, dataclasses.asdict(sc.plant_params)], default=str)
        if key not in self._models:
            if len(self._models) > 8:
                self._models.clear()
            self._models[key] = build_model(sc.plant, sc.plant_params)
        return self._models[key]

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
        sc = self._episode_scenario(seed, options or {})
        base = self.base if self.spec_c is None else sc.controllers[0]
        plant = Plant(sc.plant, substeps=1, model=self._model(sc))
        e = prepare_episode(sc, base, robot=self.robot, reference=self._reference(sc), plant=plant)
        self._stepper = Stepper(e, "policy" if self.mode == "direct" else f"{base.name}+policy")
        self._k = 0
        self._q_obs = np.full(3, np.nan)
        self._p_cam = np.full(3, np.nan)
        self._locks = sorted(f.onset for f in sc.faults.locked())
        self._s = self._stepper.sense(0)
        if self._s is None:  # the first reading is outside the model: nothing to control
            raise ConfigError(f"{sc.source}: the episode's first reading is outside the model ({self._stepper.reason})")
        return self._observation(self._s), self._info(self._s, None)

    def step(self, action: Any):
        st, s = self._stepper, self._s
        if st is None or s is None:
            raise RuntimeError("DeltaFTCEnv.step: call reset() first (or again: the episode has ended)")
        a = _check_action(action)
        e = st.e
        tau_cmd = a
        if self.mode == "residual":
            try:
                tau_cmd = np.asarray(e.controller.control(s.t, s.est, s.ref, s.terms), float) + a
            except Exception as exc:  # noqa: BLE001 - a plug-in's failure ends its episode, never the caller's loop
                tb = traceback.format_exc()
                st.stop(
                    s.k - 1, "error", f"t={s.t:.3f} s: controller {self.base.name!r} raised {type(exc).__name__}: {exc}"
                )
                self._s = None
                info = self._info(s, None)
                info["traceback"] = tb
                info["episode"] = self._episode_info()
                return self._observation(s), 0.0, True, False, info
        tau_sat = st.act(s, tau_cmd)
        k1 = s.k + 1
        nxt = None
        if not st.done and k1 < e.n:
            nxt = st.sense(k1)
        q = e.plant.q
        err = float(np.linalg.norm(q - e.reference.q[min(k1, e.n - 1)]))
        if not st.done and self.max_error is not None and err > self.max_error:
            st.stop(s.k, "diverged", f"t={s.t + e.scenario.dt_control:.3f} s: joint error {err * 1e3:.1f} mm > "
                    f"max_error {self.max_error * 1e3:.1f} mm")  # fmt: skip
            nxt = None
        locked = bool(self._locks) and s.t >= self._locks[0] - 1e-12  # the lock held the slider this period
        terminated = st.done or locked
        truncated = not terminated and k1 >= e.n
        sat = e.scenario.saturation
        if math.isfinite(err):
            reward = -err / self.error_scale - self.effort_weight * float(tau_sat @ tau_sat) / (3 * sat * sat)
        else:
            reward = -1e6
        info = self._info(s, tau_sat)
        self._k = k1
        if terminated or truncated:
            self._s = None
            info["episode"] = self._episode_info()
            obs = self._observation(nxt if nxt is not None else s)
        else:
            assert nxt is not None
            self._s = nxt
            obs = self._observation(nxt)
        return obs, float(reward), bool(terminated), bool(truncated), info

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
    def _observation(self, s: Sensed) -> dict[str, np.ndarray]:
        e = self._stepper.e  # type: ignore[union-attr]
        y = s.y_raw
        self._q_obs = np.where(np.isfinite(y), y, np.where(np.isfinite(self._q_obs), self._q_obs, s.y))
        o = {
            "t": np.array([s.t]),
            "q": self._q_obs.copy(),
            "q_ref": np.asarray(s.ref.q, float).copy(),
            "qd_ref": np.asarray(s.ref.qd, float).copy(),
            "qdd_ref": np.asarray(s.ref.qdd, float).copy(),
            "tau_prev": self._stepper.tau_prev.copy(),  # type: ignore[union-attr]
        }
        if "p_cam" in self.observation_space.spaces:
            if s.j1 > s.j0:
                self._p_cam = e.sensors.samples.p[s.j1 - 1].copy()
            o["p_cam"] = np.where(np.isfinite(self._p_cam), self._p_cam, e.reference.p[0])
        if self.observe_estimates:
            o.update(qd_hat=s.est.qd.copy(), z_hat=s.est.z.copy(), residual=s.residual.copy(),
                     f_hat=np.asarray(s.est.f_hat, float).copy())  # fmt: skip
        return o

    def _info(self, s: Sensed, tau_sat: np.ndarray | None) -> dict[str, Any]:
        """Ground truth and per-step metrics of period s.k (after its step when tau_sat is given)."""
        e = self._stepper.e  # type: ignore[union-attr]
        k = s.k
        row = {name: e.series[i, k] for i, name in enumerate(_SERIES_INDEX)} if tau_sat is not None else None
        sc = e.scenario
        act = [f for f in sc.faults.actuator if any(a - 1e-12 <= s.t < b for a, b in f.active_windows)]
        sen = [f for f in sc.sensor_faults if f.active(s.t)]
        classes = sorted({"actuator"} if act else set()) + (["sensor"] if sen else [])
        enc = np.zeros(3)
        for f in sen:
            if f.sensor == "encoder":
                enc[f.channel - 1] = 1.0
        info: dict[str, Any] = {
            "t": s.t,
            "fault_active": bool(act or sen),
            "fault_class": "+".join(classes) if classes else "none",
            "fault_components": [f"actuator {c}" for f in act for c in f.channels()]
            + [f"{f.sensor} {f.channel}" for f in sen],
            "fault_labels": [f.label or f.type for f in act] + [f.label or f.type for f in sen],
            "actuator_fault_channels": (row["fault_active"].copy() if row else np.zeros(3)),
            "sensor_fault_channels": enc,
            "q_true": s.q_true.copy(),
            "error_norm": float(np.linalg.norm(s.q_true - np.asarray(s.ref.q))),
            "detected": bool(s.est.detected),
        }
        if row is not None:
            info.update(
                fault_force=row["fault"].copy(),
                disturbance=row["dist"].copy(),
                tau_cmd=row["tau_cmd"].copy(),
                tau_sat=row["tau_sat"].copy(),
                tau_applied=row["tau_applied"].copy(),
                task_error_norm=float(np.linalg.norm(row["p"] - row["p_d"])),
                effort=float(row["tau_sat"] @ row["tau_sat"]) * sc.dt_control,
            )
        if self.episode_index is not None:
            info["campaign_episode"] = self.episode_index
        return info

    def _episode_info(self) -> dict[str, Any]:
        r = self.episode_result()
        return {"status": r.status, "reason": r.reason, "periods": r.n, "metrics": episode_metrics(r)}

    def episode_result(self) -> EpisodeResult:
        """The record of the current (or just ended) episode, as `run_episode` returns one."""
        if self._stepper is None:
            raise RuntimeError("DeltaFTCEnv.episode_result: no episode yet (call reset())")
        st = self._stepper
        return st.result(None if st.done else max(1, self._k))


_SERIES_INDEX = tuple(SERIES)


def _check_action(action: Any) -> np.ndarray:
    """The action as a float (3,) array; ValueError naming what is wrong with it."""
    try:
        a = np.asarray(action, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"action must be 3 slider forces in N (a sequence of 3 numbers), got {action!r}: {exc}"
        ) from None
    if a.shape != (3,):
        raise ValueError(f"action must have shape (3,) (slider forces in N), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = ", ".join(f"{i + 1}: {a[i]}" for i in range(3) if not math.isfinite(a[i]))
        raise ValueError(f"action must be finite (N), got non-finite slider forces on channel {bad}")
    return a
