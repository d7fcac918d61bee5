"""The sensor side in the compiled engine: encoders, camera and the kinematic diagnosis give the
Python engine's episodes bit for bit.

Every series, qpos, event, alarm, metric and divergence reason of `run_episode(engine="compiled")`
equals `run_episode(engine="python")` for the shipped sensor scenarios, each sensor fault type on
an encoder and on the camera, a camera lost (missing samples, an unreachable position), encoder
faults without a camera; the diagnosis's inverse kinematics equals the robot's bit for bit.
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib

import numpy as np
import pytest
from helpers import assert_same_episode

from deltaftc.engine.episode import run_episode
from deltaftc.engine.kernel import unsupported_reason
from deltaftc.errors import WorkspaceError
from deltaftc.fdi.detection import Detector
from deltaftc.fdi.diagnosis import Diagnoser, inverse_kinematics
from deltaftc.model.robot import DeltaRobot
from deltaftc.resources import SCENARIO_DIR
from deltaftc.scenario.scenario import load_scenario, parse_scenario
from deltaftc.sim.sensors import SENSOR_FAULT_TYPES

SENSOR = tomllib.loads((SCENARIO_DIR / "sensor_faults.toml").read_text())
VALUES = {"bias": 0.003, "drift": 0.02, "gain": 0.05, "noise_burst": 2e-3}


def scenario(faults: list[dict], duration: float = 0.45, camera: bool = True, **diagnosis) -> object:
    """sensor_faults.toml, short, with its sensor faults replaced (the camera off, [diagnosis]
    keys changed if asked)."""
    d = copy.deepcopy(SENSOR)
    d["diagnosis"].update(diagnosis)
    d["scenario"]["duration"] = duration
    d["faults"]["sensor"] = faults
    if not faults:
        del d["faults"]["sensor"]
    if not camera:
        d["sensors"]["camera"]["enabled"] = False
    return parse_scenario(d, "test_sensor_engine")


def both(sc, name: str = "ftc_hinf", **kw):
    spec = sc.with_controllers([name]).controllers[0]
    a = run_episode(sc, spec, engine="python", **kw)
    b = run_episode(sc, spec, engine="compiled", **kw)
    assert a.extra["engine"] == "python" and b.extra["engine"] == "compiled"
    assert_same_episode(a, b)
    return a, b


@pytest.mark.parametrize("name", ["sensor_faults", pytest.param("mixed_faults", marks=pytest.mark.slow)])
def test_shipped_sensor_scenarios_equal_and_compiled_by_default(name):
    sc = load_scenario(SCENARIO_DIR / f"{name}.toml")
    spec = sc.controllers[0]
    assert unsupported_reason(sc, spec) is None
    a, b = both(sc, spec.name)
    assert run_episode(dataclasses.replace(sc, duration=0.05), spec).extra["engine"] == "compiled"  # auto
    # the diagnosis did its work: encoder faults found from the kinematic residual
    kinds = [(e["component"], e["type"]) for e in b.events]
    assert ("encoder", "kinematic residual") in kinds
    assert np.isfinite(b["kin_residual"]).any() and np.isfinite(b["p_cam"]).any()
    if name == "mixed_faults":
        assert b.t_detect is not None and ("actuator", "observer residual") in kinds


@pytest.mark.parametrize("sensor", ["encoder", "camera"])
@pytest.mark.parametrize("ftype", SENSOR_FAULT_TYPES)
def test_each_sensor_fault_type_equal(sensor, ftype):
    f = {"sensor": sensor, "type": ftype, "channel": 2, "onset": 0.15, "duration": 0.2}
    if ftype not in ("freeze", "dropout"):
        f["value"] = VALUES[ftype]
    a, b = both(scenario([f]))
    q_meas, p_cam = b["q_meas"], b["p_cam"]
    on = (b.t >= 0.15) & (b.t < 0.35)
    if sensor == "encoder" and ftype == "dropout":
        assert np.isnan(q_meas[on, 1]).all() and not np.isnan(q_meas[~on, 1]).any()
    if sensor == "encoder" and ftype in ("bias", "freeze", "dropout"):
        assert any(e["component"] == "encoder" and e["channel"] == 2 for e in b.events), b.events
    if sensor == "camera" and ftype == "bias":
        assert any(e["component"] == "camera" for e in b.events), b.events
    if sensor == "camera" and ftype == "dropout":  # samples still come (NaN on one axis): no timeout
        assert np.isnan(p_cam[on][:, 1]).any() and not b.events


def test_camera_timeout_and_unreachable_position_equal():
    # a timeout shorter than the camera period: the camera is dropped before its first delivery;
    # the encoder bias after it is found by the observer residual alone
    late = {"sensor": "encoder", "type": "bias", "channel": 3, "onset": 0.3, "value": 0.004}
    _, b = both(scenario([late], camera_timeout=0.001))
    assert [(e["t"], e["component"], e["type"]) for e in b.events][:1] == [(0.002, "camera", "no samples")]
    far = {"sensor": "camera", "type": "bias", "channel": 3, "onset": 0.1, "value": 1.0}  # 1 m: out of reach
    _, b = both(scenario([far]))
    assert [(e["component"], e["type"]) for e in b.events] == [("camera", "inconsistent position")]


def test_encoder_faults_without_a_camera_equal():
    faults = [
        {"sensor": "encoder", "type": "dropout", "channel": 1, "onset": 0.1, "duration": 0.05},
        {"sensor": "encoder", "type": "bias", "channel": 3, "onset": 0.2, "value": 0.002},
        {"sensor": "encoder", "type": "noise_burst", "channel": 2, "onset": 0.25, "duration": 0.1, "value": 1e-4},
    ]
    a, b = both(scenario(faults, camera=False), "hinf")
    assert np.isnan(b["p_cam"]).all() and np.isnan(b["kin_residual"]).all()
    kinds = [(e["component"], e["channel"], e["type"]) for e in b.events]
    assert kinds[:1] == [("encoder", 1, "missing samples")]
    assert ("actuator", 3, "observer residual") in kinds  # no camera: the bias is taken for an actuator fault


@pytest.mark.slow
def test_mixed_faults_other_controllers_and_seeds_equal():
    sc = dataclasses.replace(load_scenario(SCENARIO_DIR / "mixed_faults.toml"), duration=2.8)
    for name, seed in (("smc", 3), ("fl", 4), ("hinf", 5)):
        both(sc, name, seed=seed)


def test_inverse_kinematics_stage_equals_the_robot_bit_for_bit():
    sc = scenario([])
    robot = DeltaRobot.default()
    law = Diagnoser(sc.diagnosis, Detector(sc.detection, sc.dt_control), sc.camera, robot, sc.dt_control, n=1).law
    points = robot.params.p0 + np.random.default_rng(1).normal(0.0, 0.08, (3000, 3))
    unreachable = 0
    for p in points:
        ok, q = inverse_kinematics(law, tuple(p.tolist()))
        try:
            expected = robot.inverse_kinematics(p)
        except WorkspaceError:
            unreachable += 1
            assert not ok
            continue
        assert ok and q == tuple(expected.tolist())
    assert 0 < unreachable < len(points)
