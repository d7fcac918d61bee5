"""Sensor faults: injection, detection, classification, isolation, accommodation."""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib

import numpy as np
import pytest

from deltaftc.analysis.metrics import episode_metrics
from deltaftc.engine.episode import run_episode
from deltaftc.resources import SCENARIO_DIR
from deltaftc.scenario.scenario import load_scenario, parse_scenario
from deltaftc.sim.sensors import CameraParams, SensorFault, camera_step, read_encoders, sensor_draws, sensor_streams

SENSOR = SCENARIO_DIR / "sensor_faults.toml"
MIXED = SCENARIO_DIR / "mixed_faults.toml"


def _scenario(path, **changes):
    d = tomllib.loads(path.read_text())
    for k, v in changes.items():
        sec, key = k.split(".", 1)
        if "." in key:
            sub, key = key.split(".")
            d[sec][sub][key] = v
        else:
            d.setdefault(sec, {})[key] = v
    return parse_scenario(d, str(path))


# ------------------------------------------------------------------ unit: fault models
@pytest.mark.parametrize(
    ("ftype", "value", "check"),
    [
        ("bias", 0.005, lambda t, q, y: y - q == pytest.approx(0.005)),
        ("drift", 0.01, lambda t, q, y: y - q == pytest.approx(0.01 * (t - 1.0))),
        ("gain", 0.1, lambda t, q, y: y == pytest.approx(1.1 * q)),
        ("dropout", 0.0, lambda t, q, y: math.isnan(y)),
    ],
)
def test_encoder_fault_models(ftype, value, check):
    fault = SensorFault("encoder", ftype, 2, onset=1.0, duration=1.0, value=value)
    q = np.array([0.1, 0.2, 0.3])
    times = [0.5, 1.0, 1.5, 1.99, 2.5]
    ys = _encoder_readings(times, 0.0, (fault,), [q] * len(times))
    assert ys[0] == pytest.approx(q)  # before onset: healthy
    for t, y in zip(times[1:4], ys[1:4], strict=True):
        assert check(t, q[1], y[1])
        assert y[0] == q[0] and y[2] == q[2]  # other channels untouched
    assert ys[4][1] == pytest.approx(q[1])  # after onset + duration: healthy again


def _encoder_readings(times, std, faults, qs, seed=0):
    """The encoder readings at `times` of the noise-free positions qs, through the engines' stages."""
    s = sensor_streams(np.array(times, float), std, faults, CameraParams(), (), seed)
    out = []
    for k, (t, q) in enumerate(zip(times, qs, strict=True)):
        y = np.empty(3)
        read_encoders(s, k, t, q, y)
        out.append(y)
    return out


def test_freeze_and_noise_burst():
    freeze = (SensorFault("encoder", "freeze", 1, onset=1.0),)
    y0, y1 = _encoder_readings([1.0, 1.1], 1e-6, freeze, [np.array([0.1, 0.2, 0.3]), np.array([0.2, 0.2, 0.3])])
    assert y1[0] == y0[0]  # stuck at the reading at onset
    assert y1[1] != y0[1]  # the other channels live (noisy)
    burst = (SensorFault("encoder", "noise_burst", 3, onset=0.0, value=1e-3),)
    samples = np.array(
        [y[2] for y in _encoder_readings([0.1 * k for k in range(2000)], 0.0, burst, [np.zeros(3)] * 2000)]
    )
    assert samples.std() == pytest.approx(1e-3, rel=0.1)


def test_draws_follow_one_reading_after_the_other():
    # noise, then the active bursts, reading by reading: the order a generator stepped per reading gives
    burst = (SensorFault("encoder", "noise_burst", 2, onset=0.2, duration=0.3, value=1e-3),)
    times = np.arange(10) * 0.1
    noise, bursts = sensor_draws(burst, times, 1e-6, False, np.random.default_rng(3))
    rng = np.random.default_rng(3)
    for k, t in enumerate(times):
        assert np.array_equal(noise[k], rng.normal(0.0, 1e-6, 3))
        assert bursts[k, 0] == (rng.normal(0.0, 1e-3) if 0.2 <= t < 0.5 else 0.0)


def test_camera_rate_and_latency():
    cam = CameraParams(enabled=True, rate=200.0, noise_std=0.0, latency=0.01)
    times = np.arange(100) * 1e-3
    s = sensor_streams(times, 0.0, (), cam, (), 0)
    delivered = []
    for k, t in enumerate(times):
        j0, j1 = camera_step(s, k, t, np.array([t, 0.0, 0.0]))
        for j in range(j0, j1):
            delivered.append((t, s.samples.t[j], s.samples.p[j, 0]))
    # a sample every 5 ms, delivered 10 ms after it was taken, showing the position at t_s
    assert [round(ts, 6) for _, ts, _ in delivered[:4]] == [0.0, 0.005, 0.01, 0.015]
    assert all(abs(t - ts - 0.01) < 1e-9 and abs(x - ts) < 1e-12 for t, ts, x in delivered)
    assert len(delivered) == 18  # samples at 0..85 ms delivered by 99 ms


# ------------------------------------------------------------------ the 5 mm encoder bias
@pytest.fixture(scope="module")
def bias_runs():
    """sensor_faults.toml cut before the freeze: the bias alone, with and without accommodation."""
    out = {}
    for acc in (True, False):
        sc = _scenario(SENSOR, **{"diagnosis.accommodate_sensors": acc})
        sc = dataclasses.replace(sc, duration=2.9, sensor_faults=sc.sensor_faults[:1]).with_controllers(["ftc_hinf"])
        out[acc] = run_episode(sc, sc.controllers[0])
    return out


def test_bias_detected_classified_isolated(bias_runs):
    m = episode_metrics(bias_runs[True])
    (f,) = m["faults"]
    assert f["delay"] is not None and 0 <= f["delay"] <= 0.05
    assert f["classified_as"][0] == {"class": "sensor", "component": "encoder", "channel": 2}
    assert m["false_alarms"] == 0
    assert all(e["class"] == "sensor" for e in m["events"])  # no actuator fault invented


def test_bias_accommodation_keeps_true_tracking(bias_runs):
    r = bias_runs[True]
    e = np.linalg.norm(r["q"] - r["q_d"], axis=1)
    before = e[(r.t >= 0.3) & (r.t < 2.0)]
    after = e[r.t >= 2.0]
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    assert rms(after) < max(1e-3, 5 * rms(before))  # m: sub-millimetre through the fault (0.16 mm before it)
    off = bias_runs[False]
    e_off = np.linalg.norm(off["q"] - off["q_d"], axis=1)[off.t >= 2.0]
    assert rms(after) < 0.25 * rms(e_off)  # against the loop that keeps using the biased reading
    # the reconstruction is within tens of micrometres of the true slider position
    rec = r["q_used"][r.t > 2.05, 1] - r["q"][r.t > 2.05, 1]
    assert np.abs(rec).max() < 1e-4


def test_without_accommodation_the_true_error_shows_the_bias(bias_runs):
    r = bias_runs[False]
    late = r.t > 2.3
    e2 = (r["q"] - r["q_d"])[late, 1]
    assert e2.mean() == pytest.approx(-0.005, abs=0.0015)  # the controller tracks the wrong reading
    assert episode_metrics(r)["faults"][0]["delay"] <= 0.05  # still diagnosed, just not accommodated


def test_freeze_detected_and_accommodated():
    sc = _scenario(SENSOR)
    sc = dataclasses.replace(sc, sensor_faults=sc.sensor_faults[1:]).with_controllers(["hinf"])
    r = run_episode(sc, sc.controllers[0])
    m = episode_metrics(r)
    (f,) = m["faults"]
    assert f["classified_as"][0] == {"class": "sensor", "component": "encoder", "channel": 1}
    assert f["delay"] <= 0.01 and m["false_alarms"] == 0
    e = np.linalg.norm(r["q"] - r["q_d"], axis=1)
    assert e[r.t > 3.0].max() < 3e-3  # the robot keeps following the path on the reconstruction


def test_camera_fault_is_not_blamed_on_an_encoder():
    d = tomllib.loads(SENSOR.read_text())
    d["scenario"]["duration"] = 2.4
    d["scenario"]["controllers"] = ["hinf"]
    d["faults"]["sensor"] = [{"sensor": "camera", "type": "bias", "channel": 1, "onset": 2.0, "value": 0.003}]
    sc = parse_scenario(copy.deepcopy(d), "camera-bias")
    r = run_episode(sc, sc.controllers[0])
    m = episode_metrics(r)
    assert m["events"] and m["events"][0]["component"] == "camera"
    assert m["faults"][0]["delay"] <= 0.05 and m["false_alarms"] == 0
    assert not np.any(np.isnan(r["q_used"]))
    # the camera is dropped: the encoders keep control, nothing reconstructed
    assert np.array_equal(r["q_used"][r.t > 2.1], r["q_meas"][r.t > 2.1])


def test_encoder_dropout_is_detected_and_bridged():
    d = tomllib.loads(SENSOR.read_text())
    d["scenario"]["duration"] = 2.5
    d["scenario"]["controllers"] = ["hinf"]
    d["faults"]["sensor"] = [{"sensor": "encoder", "type": "dropout", "channel": 3, "onset": 2.0, "duration": 0.2}]
    sc = parse_scenario(d, "dropout")
    r = run_episode(sc, sc.controllers[0])
    m = episode_metrics(r)
    assert m["faults"][0]["delay"] == pytest.approx(0.0, abs=1e-9)
    assert m["faults"][0]["classified_as"][0]["channel"] == 3
    assert np.isnan(r["q_meas"][(r.t >= 2.0) & (r.t < 2.2), 2]).all()
    assert not np.isnan(r["q_used"]).any()
    assert np.linalg.norm(r["q"] - r["q_d"], axis=1).max() < 3e-3


# ------------------------------------------------------------------ mixed faults, 20 seeds
@pytest.mark.slow
def test_mixed_faults_over_20_noise_seeds():
    sc = dataclasses.replace(load_scenario(MIXED), duration=2.75).with_controllers(["ftc_hinf"])
    for seed in range(20):
        m = episode_metrics(run_episode(sc, sc.controllers[0], seed=seed))
        act, sens = m["faults"]
        assert act["class"] == "actuator" and act["delay"] is not None and act["delay"] <= 0.1, seed
        assert 2 in m["isolated_channels"], seed
        assert sens["delay"] is not None and sens["delay"] <= 0.05, seed
        assert sens["classified_as"][0] == {"class": "sensor", "component": "encoder", "channel": 3}, seed
        assert m["false_alarms"] == 0, (seed, m["false_alarm_times"])
