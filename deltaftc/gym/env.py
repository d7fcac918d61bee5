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

Reward of the step from period k: ``-|q(k+1) - q_d(k+1)| / error_scale - effort_weight *
|tau_sat(k)|^2 / (3 saturation^2)`` (joint error norm of the true state after the step, in units of
``error_scale`` = 1 mm; the effort term is the saturated command's mean squared fraction of the
saturation, weight 0.01 by default).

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

import dataclasses
import json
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
from deltaftc.gym.loop import Stepper, View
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
        self._stepper: Stepper | CompiledStepper | None = None
        self._v: View | None = None
        self._camera = "p_cam" in self.observation_space.spaces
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
        label = "policy" if self.mode == "direct" else f"{base.name}+policy"
        why = kernel.unsupported_reason(sc, base, plant) if self.engine != "python" else "engine='python'"
        if why is None:
            self._stepper = CompiledStepper(e, label, self.mode == "residual")
        elif self.engine == "compiled":
            raise kernel.EngineUnavailable(f"DeltaFTCEnv(engine='compiled'): {why}")
        else:
            self._stepper = Stepper(e, label, self.mode == "residual")
        self.engine_used = "compiled" if why is None else "python"
        self._k = 0
        self._q_obs = np.full(3, np.nan)
        self._p_cam = np.full(3, np.nan)
        self._locks = sorted(f.onset for f in sc.faults.locked())
        self._sq = plant.slider_qpos
        self._truth = [(f.active_windows, "actuator", [f"actuator {c}" for c in f.channels()], f.label or f.type, None)
                       for f in sc.faults.actuator]  # fmt: skip
        self._truth += [(((f.onset, f.onset + f.duration),), "sensor", [f"{f.sensor} {f.channel}"], f.label or f.type,
                         f.channel if f.sensor == "encoder" else None) for f in sc.sensor_faults]  # fmt: skip
        if not self._stepper.begin():  # the first reading is outside the model: nothing to control
            raise ConfigError(f"{sc.source}: the episode's first reading is outside the model ({self._stepper.reason})")
        self._v = self._stepper.view()
        return self._observation(self._v), self._info(self._v, False)

    def step(self, action: Any):
        st, v = self._stepper, self._v
        if st is None or v is None:
            raise RuntimeError("DeltaFTCEnv.step: call reset() first (or again: the episode has ended)")
        a = _check_action(action)
        e = st.e
        st.advance(a)
        k1 = v.k + 1
        if st.traceback is not None:  # the base controller raised: the period did not run
            self._v = None
            info = self._info(v, False)
            info["traceback"] = st.traceback
            info["episode"] = self._episode_info()
            return self._observation(v), 0.0, True, False, info
        sensed = not st.done and k1 < e.n  # the next period's first half ran: its view is the observation
        q = e.plant.data.qpos[self._sq]
        err = _norm(q - e.reference.q[min(k1, e.n - 1)])
        if not st.done and self.max_error is not None and err > self.max_error:
            st.stop(v.k, "diverged", f"t={v.t + e.scenario.dt_control:.3f} s: joint error {err * 1e3:.1f} mm > "
                    f"max_error {self.max_error * 1e3:.1f} mm")  # fmt: skip
        locked = bool(self._locks) and v.t >= self._locks[0] - 1e-12  # the lock held the slider this period
        declared = e.diag.t_unrecoverable is not None  # the diagnosis declared a fault beyond an actuator's authority
        terminated = st.done or locked or declared
        truncated = not terminated and k1 >= e.n
        sat = e.scenario.saturation
        tau_sat = e.series[_TAU_SAT, v.k]
        if math.isfinite(err):
            reward = -err / self.error_scale - self.effort_weight * float(tau_sat @ tau_sat) / (3 * sat * sat)
        else:
            reward = -1e6
        info = self._info(v, True)
        self._k = k1
        nxt = st.view() if sensed else v
        obs = self._observation(nxt)
        self._v = None if terminated or truncated else nxt
        if terminated or truncated:
            info["episode"] = self._episode_info()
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
    def _observation(self, v: View) -> dict[str, np.ndarray]:
        e = self._stepper.e  # type: ignore[union-attr]
        y = v.y_raw
        if np.isfinite(y).all():
            self._q_obs = y.copy()
        else:  # a missing sample holds the previous reading (at the first period: the reading used)
            self._q_obs = np.where(np.isfinite(y), y, np.where(np.isfinite(self._q_obs), self._q_obs, v.y))
        r, k = e.reference, v.k
        o = {
            "t": np.array([v.t]),
            "q": self._q_obs.copy(),
            "q_ref": r.q[k].copy(),
            "qd_ref": r.qd[k].copy(),
            "qdd_ref": r.qdd[k].copy(),
            "tau_prev": np.array(self._stepper.tau_prev, float),  # type: ignore[union-attr]
        }
        if self._camera:
            if v.j1 > v.j0:
                self._p_cam = e.sensors.samples.p[v.j1 - 1].copy()
            o["p_cam"] = np.where(np.isfinite(self._p_cam), self._p_cam, r.p[0])
        if self.observe_estimates:
            o.update(qd_hat=np.array(v.qd_hat, float), z_hat=np.array(v.z_hat, float),
                     residual=np.array(v.residual, float), f_hat=np.array(v.f_hat, float))  # fmt: skip
        return o

    def _info(self, v: View, stepped: bool) -> dict[str, Any]:
        """Ground truth and per-step metrics of period v.k (after its step when `stepped`)."""
        e = self._stepper.e  # type: ignore[union-attr]
        k, t = v.k, v.t
        sc = e.scenario
        classes, comps, labels, enc = [], [], [], np.zeros(3)
        for windows, cls, comp, label, channel in self._truth:
            if any(a - 1e-12 <= t < b for a, b in windows):
                if cls not in classes:
                    classes.append(cls)
                comps += comp
                labels.append(label)
                if channel is not None:
                    enc[channel - 1] = 1.0
        ser = e.series
        info: dict[str, Any] = {
            "t": t,
            "fault_active": bool(classes),
            "fault_class": "+".join(sorted(classes)) if classes else "none",
            "fault_components": comps,
            "fault_labels": labels,
            "actuator_fault_channels": ser[_ACTIVE, k].copy() if stepped else np.zeros(3),
            "sensor_fault_channels": enc,
            "q_true": np.array(v.q_true, float),
            "error_norm": _norm(v.q_true - e.reference.q[k]),
            "detected": v.detected,
        }
        if stepped:
            ts = ser[_TAU_SAT, k]
            info.update(
                fault_force=ser[_FAULT, k].copy(),
                disturbance=ser[_DIST, k].copy(),
                tau_cmd=ser[_TAU_CMD, k].copy(),
                tau_sat=ts.copy(),
                tau_applied=ser[_TAU_APPLIED, k].copy(),
                task_error_norm=_norm(ser[_P, k] - ser[_P_D, k]),
                effort=float(ts @ ts) * sc.dt_control,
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


_NAMES = list(SERIES)
_TAU_SAT, _TAU_CMD, _TAU_APPLIED, _FAULT, _DIST, _ACTIVE, _P, _P_D = (
    _NAMES.index(x) for x in ("tau_sat", "tau_cmd", "tau_applied", "fault", "dist", "fault_active", "p", "p_d")
)


def _norm(x: np.ndarray) -> float:
    return math.sqrt(float(x @ x))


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
    if not np.isfinite(a).all():
        bad = ", ".join(f"{i + 1}: {a[i]}" for i in range(3) if not math.isfinite(a[i]))
        raise ValueError(f"action must be finite (N), got non-finite slider forces on channel {bad}")
    return a
