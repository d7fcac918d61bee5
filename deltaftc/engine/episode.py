"""One fault episode: the closed loop around the MuJoCo plant (issue "fault episodes" §1).

Each control period dt_c:
    encoder readings (MuJoCo sensors) + noise -> observer -> detector -> controller
    -> saturation |tau| <= 100 N -> actuator fault -> disturbance -> MuJoCo (substeps) -> step.

Controllers and observers see only the readings and their own analytical model; the true
state is recorded beside the estimates, for metrics.  The record is an `EpisodeResult`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from deltaftc._jit import jitable
from deltaftc.controllers import REGISTRY as CONTROLLERS
from deltaftc.fdi.detection import Detector
from deltaftc.fdi.diagnosis import Diagnoser
from deltaftc.interface import Estimate, RefSample
from deltaftc.model.robot import DeltaRobot, _mv
from deltaftc.observers import REGISTRY as OBSERVERS
from deltaftc.record import SERIES, EpisodeResult
from deltaftc.scenario.scenario import ControllerSpec, Scenario
from deltaftc.scenario.trajectory import Reference, Trajectory
from deltaftc.sim.plant import Plant
from deltaftc.sim.sensors import Camera, Encoders

# Divergence limits: an episode that crosses one stops, with the reason recorded.
MAX_CONSTRAINT_VIOLATION = 1e-3  # m
MAX_TILT = 1e-2  # rad
ENGINES = ("auto", "compiled", "python")


def make_controller(spec: ControllerSpec, robot: DeltaRobot, dt: float):
    """Instantiate a controller, resolving protocol-tuned gains (omega = 0 -> matched bandwidth)."""
    import dataclasses

    from deltaftc.controllers.tuning import matched_omega

    cls = CONTROLLERS[spec.type]
    params = spec.params
    if hasattr(params, "omega") and params.omega == 0.0:
        from deltaftc.controllers.hinf import HInfParams

        params = dataclasses.replace(params, omega=matched_omega(HInfParams(), robot.model_terms(robot.q0).Minv))
    return cls(robot, params, dt)


def run_episode(
    scenario: Scenario,
    spec: ControllerSpec,
    seed: int | None = None,
    robot: DeltaRobot | None = None,
    reference: Reference | None = None,
    progress: Callable[[int], None] | None = None,
    plant: Plant | None = None,
    engine: str = "auto",
) -> EpisodeResult:
    """Run one controller through the scenario on a fresh MuJoCo plant; never raises on divergence.

    engine: ``"python"`` (the loop below), ``"compiled"`` (`deltaftc.engine.kernel`; EngineUnavailable
    when it cannot run this scenario) or ``"auto"`` (compiled where it can, else Python).  Both
    give bit-identical results; ``extra["engine"]`` says which ran.
    """
    import time as _time

    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")

    wall0 = _time.perf_counter()
    robot = robot or DeltaRobot.default()
    seed = scenario.seed if seed is None else int(seed)
    dt = scenario.dt_control
    plant = plant or Plant(scenario.plant, substeps=1)
    ts = float(plant.model.opt.timestep)
    plant.substeps = max(1, int(round(dt / ts)))
    if abs(plant.substeps * ts - dt) > 1e-12:
        raise ValueError(f"dt_control={dt} is not a multiple of the MuJoCo timestep {ts}")
    n = int(round(scenario.duration / dt))
    t = np.arange(n) * dt
    if reference is None:
        reference = Trajectory(scenario.traj_times, scenario.traj_points).reference(robot, t)

    sat = scenario.saturation
    enc_faults = tuple(f for f in scenario.sensor_faults if f.sensor == "encoder")
    cam_faults = tuple(f for f in scenario.sensor_faults if f.sensor == "camera")
    encoders = Encoders(scenario.encoder_noise_std, enc_faults, np.random.default_rng(seed))
    camera = Camera(scenario.camera, cam_faults, np.random.default_rng([seed, 1]))
    faults = scenario.faults

    plant.set_state(reference.q[0], np.zeros(3), robot)
    observer = OBSERVERS[scenario.observer_type](robot, scenario.observer_params)
    controller = make_controller(spec, robot, dt)
    controller.reset()
    detector = Detector(scenario.detection, dt)
    diag = Diagnoser(scenario.diagnosis, detector, scenario.camera, robot, dt, scenario.encoder_noise_std)
    reconstructed = np.zeros(3, bool)

    S = {k: np.full((n, c), np.nan) for k, (c, _, _) in SERIES.items()}
    qpos = np.full((n, plant.model.nq), np.nan)
    tau_prev = np.zeros(3)
    status, reason = "ok", None
    max_viol = max_tilt = 0.0
    last = n
    # hot loop: rows and attributes bound to locals (about 1 us saved per lookup and step)
    S_q, S_qd, S_q_meas, S_q_used, S_p_cam, S_kin = (
        S[x] for x in ("q", "qd", "q_meas", "q_used", "p_cam", "kin_residual")
    )
    S_q_d, S_qd_d, S_qd_hat, S_z_hat, S_fault_est, S_residual = (
        S[x] for x in ("q_d", "qd_d", "qd_hat", "z_hat", "fault_est", "residual")
    )
    S_tau_cmd, S_tau_sat, S_fault, S_dist, S_tau_applied = (
        S[x] for x in ("tau_cmd", "tau_sat", "fault", "dist", "tau_applied")
    )
    S_p, S_p_d, S_pd, S_pd_hat = (S[x] for x in ("p", "p_d", "pd", "pd_hat"))
    ref_q, ref_qd, ref_qdd, ref_p = reference.q, reference.qd, reference.qdd, reference.p
    camera_on = scenario.camera.enabled  # a disabled camera delivers nothing and draws no noise
    isfinite = math.isfinite
    mdata = plant.data
    engine_used, loop = "python", None
    if engine != "python":
        from deltaftc.engine import kernel

        why = kernel.unsupported_reason(scenario, spec, plant)
        if why is None:
            loop = kernel.run_loop(
                plant, scenario, robot, controller, observer, detector, diag, t, reference, seed, S, qpos, progress
            )
            if loop is None:  # a sensor event: the Python engine runs the episode from the start
                r = run_episode(scenario, spec, seed, robot, reference, progress, plant, engine="python")
                r.extra["engine"] = "python (compiled engine handed over at a sensor event)"
                return r
            status, reason, last, max_viol, max_tilt = loop
            engine_used = "compiled"
        elif engine == "compiled":
            raise kernel.EngineUnavailable(why)
    for k in range(n if loop is None else 0):
        tk = t[k]
        q_true, qd_true = plant.q, plant.qd
        y_raw = encoders.read(tk, plant.encoders())
        samples = camera.step(tk, plant.platform_sensor()) if camera_on else []
        y = diag.reading(tk, y_raw, observer.qd_hat, samples)
        try:
            terms = robot.model_terms(y)
        except Exception as exc:  # reading outside the model's domain: the episode has diverged
            status, reason, last = "diverged", model_failure_reason(tk, exc), k
            break
        if k == 0:
            observer.reset(y)
        else:
            if diag.encoder_faulty.any():
                for i in np.nonzero(diag.encoder_faulty & ~reconstructed)[0]:
                    # bumpless change of source: faulty reading -> reconstruction
                    observer.reset_channel(int(i), float(y[i]), float(diag.cam_velocity[i]))
            observer.update(y, tau_prev, terms, dt)
        reconstructed = diag.encoder_faulty.copy()
        qd_hat, z_hat = observer.qd_hat, observer.z_hat
        fault_est = _matvec(terms, "M", z_hat)
        residual = detector.update(tk, fault_est)
        diag.actuator(tk)
        est = Estimate(y, qd_hat, z_hat, residual, diag.actuator_detected, diag.t_detect, qd_true)
        ref = RefSample(ref_q[k], ref_qd[k], ref_qdd[k])
        tau_cmd = controller.control(tk, est, ref, terms)
        tau_sat = tau_cmd.clip(-sat, sat)
        delta, dist = faults.evaluate(tk, q_true, qd_true, tau_sat)
        S_q[k], S_qd[k], S_q_meas[k], S_q_used[k] = q_true, qd_true, y_raw, y
        if samples:
            S_p_cam[k] = samples[-1][1]
        S_kin[k] = diag.kin_residual
        S_q_d[k], S_qd_d[k] = ref_q[k], ref_qd[k]
        S_qd_hat[k], S_z_hat[k], S_fault_est[k], S_residual[k] = qd_hat, z_hat, fault_est, residual
        S_tau_cmd[k], S_tau_sat[k], S_fault[k], S_dist[k] = tau_cmd, tau_sat, delta, dist
        S_tau_applied[k] = tau_sat + delta + dist
        S_p[k], S_p_d[k], S_pd[k] = plant.platform_pos, ref_p[k], plant.platform_vel
        S_pd_hat[k] = _matvec(terms, "J", qd_hat)
        qpos[k] = mdata.qpos
        c0, c1, c2 = tau_cmd.tolist()
        v0, v1, v2 = qd_hat.tolist()
        if not (isfinite(c0) and isfinite(c1) and isfinite(c2) and isfinite(v0) and isfinite(v1) and isfinite(v2)):
            status, reason, last = "diverged", non_finite_reason(tk), k + 1
            break
        plant.step(tau_sat, delta + dist)
        tau_prev = tau_sat
        if k % 10 == 0 or k == n - 1:
            bad, viol, tilt = health_check(plant, tk + dt)
            max_viol, max_tilt = max(max_viol, viol), max(max_tilt, tilt)
            if bad:
                status, reason, last = "diverged", bad, k + 1
                break
        if progress is not None and (k + 1) % 100 == 0:
            progress(100)
    if last < n:
        t = t[:last]
        S = {k: v[:last] for k, v in S.items()}
        qpos = qpos[:last]
    return EpisodeResult(
        controller=spec.name,
        scenario=scenario.name,
        plant=scenario.plant,
        seed=seed,
        dt=dt,
        fault_time=scenario.fault_time,
        faulty_channels=faults.faulty_channels(),
        threshold=list(scenario.detection.threshold),
        t=t,
        series=S,
        qpos=qpos,
        status=status,
        reason=reason,
        t_detect=diag.t_detect,
        alarms=[(float(a), int(c)) for a, c in detector.alarms],
        events=diag.events,
        faults=declared_faults(scenario),
        isolated_channels=sorted(diag.isolated),
        max_constraint_violation=max_viol,
        max_tilt=max_tilt,
        wall_time=_time.perf_counter() - wall0,
        extra={"controller_params": _params_dict(controller.params), "engine": engine_used},
    )


def model_failure_reason(t: float, exc: Exception) -> str:
    """The divergence reason when the controller's model cannot be evaluated at the reading."""
    return f"t={t:.3f} s: model evaluation failed: {exc}"


def non_finite_reason(t: float) -> str:
    """The divergence reason when the command or the velocity estimate is not finite."""
    return f"t={t:.3f} s: non-finite control or estimate"


HEALTH_OK, HEALTH_NON_FINITE, HEALTH_WARNING, HEALTH_VIOLATION, HEALTH_TILT = range(5)


@jitable
def health_code(finite: bool, warnings: int, violation: float, tilt: float) -> int:
    """Which divergence limit the plant crossed (HEALTH_*), HEALTH_OK for none; checked in this order."""
    if not finite:
        return HEALTH_NON_FINITE
    if warnings:
        return HEALTH_WARNING
    if violation > MAX_CONSTRAINT_VIOLATION:
        return HEALTH_VIOLATION
    if tilt > MAX_TILT:
        return HEALTH_TILT
    return HEALTH_OK


def health_reason(code: int, plant: Plant, violation: float, tilt: float, t_end: float) -> str:
    """The divergence reason recorded for a `health_code`."""
    bad = {
        HEALTH_NON_FINITE: "non-finite MuJoCo state",
        HEALTH_WARNING: "MuJoCo warning: " + _warning_text(plant),
        HEALTH_VIOLATION: f"loop-closure violation {violation:.2e} m > {MAX_CONSTRAINT_VIOLATION} m",
        HEALTH_TILT: f"platform tilt {tilt:.2e} rad > {MAX_TILT} rad",
    }[code]
    return f"t={t_end:.3f} s: {bad}"


def health_check(plant: Plant, t_end: float) -> tuple[str | None, float, float]:
    """(divergence reason or None, loop-closure violation, tilt) of the plant at the end of a period."""
    h = plant.health()
    code = health_code(bool(np.all(np.isfinite(plant.data.qpos))), h.warnings, h.constraint_violation_m, h.tilt_rad)
    reason = health_reason(code, plant, h.constraint_violation_m, h.tilt_rad, t_end) if code else None
    return reason, h.constraint_violation_m, h.tilt_rad


def _matvec(terms: Any, name: str, v: np.ndarray) -> np.ndarray:
    """terms.M @ v or terms.J @ v, in the closed form (`robot._mv`) the compiled engine uses too (ModelTerms)."""
    flat = getattr(terms, "f_" + name, None)
    if flat is None:
        return getattr(terms, name) @ v
    return np.array(_mv(flat, *v.tolist()))


def declared_faults(scenario: Scenario) -> list[dict[str, Any]]:
    """The scenario's faults as ground truth for the metrics (class, component, channels, onset)."""
    out = [
        {"class": "actuator", "component": "actuator", "channels": f.channels(), "onset": f.onset, "label": f.label}
        for f in scenario.faults.actuator
    ]
    out += [
        {
            "class": "sensor",
            "component": f.sensor,
            "channels": [f.channel],
            "onset": f.onset,
            "label": f.label,
            "type": f.type,
        }
        for f in scenario.sensor_faults
    ]
    return out


def _params_dict(p: Any) -> dict[str, Any]:
    import dataclasses

    out = {}
    for f in dataclasses.fields(p):
        v = getattr(p, f.name)
        out[f.name] = v if not isinstance(v, float) or math.isfinite(v) else str(v)
    return out


def _warning_text(plant: Plant) -> str:
    import mujoco

    out = []
    for i in range(len(plant.data.warning)):
        if plant.data.warning[i].number:
            try:
                out.append(mujoco.mjtWarning(i).name)
            except ValueError:
                out.append(f"warning {i}")
    return ", ".join(out) or "unknown"
