"""Batch mode (deltaftc.engine.batch): B compiled episodes run together on threads give what B one-at-a-time
`run_episode(..., engine="python")` calls give, bit for bit, and unsupported scenarios say why.

Episodes are short (0.25 s) to keep the file fast; the mixes exercise per-episode fault types,
onsets, growth rates, channels, expression constants, noise seeds and perturbed plants.
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib

import numpy as np
import pytest
from helpers import assert_same_episode as assert_same

from deltaftc.campaign import comparable, read_results, run_campaign
from deltaftc.campaign.worker import batch_tasks
from deltaftc.engine.batch import BatchUnsupportedError, run_batch
from deltaftc.engine.episode import run_episode
from deltaftc.resources import DEFAULT_SCENARIO, SCENARIO_DIR
from deltaftc.scenario.scenario import load_scenario, parse_scenario
from deltaftc.sim.mjcf import build_model
from deltaftc.sim.plant import Plant
from deltaftc.sim.plant_params import PlantParams

PAPER = tomllib.loads(DEFAULT_SCENARIO.read_text())
DURATION = 0.25
EQ48 = PAPER["faults"]["actuator"][0]["expr"]


def scenario(faults: list[dict] | None = None, **changes) -> object:
    """The paper scenario (short), with its actuator faults replaced and some keys changed."""
    d = copy.deepcopy(PAPER)
    d["scenario"]["duration"] = DURATION
    if faults is not None:
        d["faults"]["actuator"] = faults
        if not faults:
            del d["faults"]["actuator"]
    for k, v in changes.items():
        sec, key = k.split(".")
        d.setdefault(sec, {})[key] = v
    return parse_scenario(d, "test_batch")


MIX = [
    # (faults, seed): every fault type, with different onsets, growth rates, channels, constants
    ([{"type": "expression", "label": "eq 48", "onset": 0.1, "nu": 30.0, "expr": EQ48}], 0),
    (
        [
            {
                "type": "expression",
                "label": "eq 48 x0.7",
                "onset": 0.15,
                "nu": 80.0,
                "expr": [f"(0.7)*({e})" for e in EQ48],
            }
        ],
        5,
    ),
    ([{"type": "bias", "channel": 2, "value": 25.0, "onset": 0.08, "nu": "inf"}], 1),
    ([{"type": "loss_of_effectiveness", "channel": 1, "k": 0.5, "onset": 0.12, "nu": 40.0}], 2),
    ([{"type": "stuck", "channel": 3, "value": 10.0, "onset": 0.1}], 3),
    ([], 4),
]


@pytest.fixture(scope="module")
def mixed():
    scs = [scenario(f) for f, _ in MIX]
    return scs, [s for _, s in MIX]


@pytest.mark.parametrize("ctype", ["ftc_hinf", "hinf", "smc", "fl"])
def test_batch_equals_one_at_a_time_mixed_faults(mixed, ctype):
    scs, seeds = mixed
    spec = scs[0].with_controllers([ctype]).controllers[0]
    batch = run_batch(scs[0], spec, seeds, scenarios=scs)
    assert len(batch) == len(scs)
    for s, seed, rb in zip(scs, seeds, batch, strict=True):
        ra = run_episode(s, spec, seed=seed, engine="python")
        assert_same(ra, rb)
    if ctype == "ftc_hinf":  # the mix is not trivial: faults were detected and compensated
        assert any(r.t_detect is not None for r in batch)


def test_batch_same_scenario_different_seeds():
    sc = load_scenario()
    sc = dataclasses.replace(sc, duration=DURATION)
    spec = sc.controllers[0]
    seeds = [0, 1, 2]
    batch = run_batch(sc, spec, seeds)
    for seed, rb in zip(seeds, batch, strict=True):
        assert rb.seed == seed
        assert_same(run_episode(sc, spec, seed=seed, engine="python"), rb)
    assert not np.array_equal(batch[0]["q_meas"], batch[1]["q_meas"])  # the seeds do matter


def test_batch_with_perturbed_plants_and_a_diverging_episode():
    sc_ok = scenario([{"type": "bias", "channel": 1, "value": -15.0, "onset": 0.1}])
    sc_bad = scenario([{"type": "bias", "channel": 3, "value": 3000.0, "onset": 0.05}])  # beyond saturation
    scs = [sc_ok, sc_bad, sc_ok]
    params = [{"payload": 0.3}, {}, {"m_e": 0.55, "slider_frictionloss": 0.6}]
    models = [build_model("realistic", PlantParams.nominal().replace(**p)) for p in params]
    spec = sc_ok.controllers[0]
    seeds = [7, 8, 9]
    batch = run_batch(sc_ok, spec, seeds, scenarios=scs, plants=[Plant("realistic", model=m) for m in models])
    for s, seed, m, rb in zip(scs, seeds, models, batch, strict=True):
        assert_same(run_episode(s, spec, seed=seed, plant=Plant("realistic", model=m), engine="python"), rb)
    assert batch[1].status == "diverged" and batch[0].status == "ok"
    assert len(batch[1].t) < len(batch[0].t)


def test_empty_batch():
    sc = scenario()
    assert run_batch(sc, sc.controllers[0], []) == []


def test_unsupported_features_raise_clear_errors():
    sc = scenario()
    spec = sc.controllers[0]
    with pytest.raises(BatchUnsupportedError, match="observer"):
        run_batch(dataclasses.replace(sc, observer_type="other"), spec, [0])
    odd = dataclasses.replace(spec, type="mystery", name="mystery")
    with pytest.raises(BatchUnsupportedError, match="mystery.*supports hinf, ftc_hinf, smc, ftc_smc, fl, ftc_fl"):
        run_batch(sc, odd, [0])
    longer = dataclasses.replace(sc, duration=2 * DURATION)  # episodes are independent: any mix runs
    moved = dataclasses.replace(sc, traj_points=sc.traj_points + 0.001)
    rs = run_batch(sc, spec, [0, 1, 2], scenarios=[sc, longer, moved], threads=2)
    assert [r.n for r in rs] == [250, 500, 250]
    assert_same(rs[2], run_episode(moved, spec, seed=2, engine="python"))
    assert issubclass(BatchUnsupportedError, ValueError)
    with pytest.raises(ValueError, match="scenarios has 1 entries for 2 seeds"):
        run_batch(sc, spec, [0, 1], scenarios=[sc])


# ---------------------------------------------------------------- the sensor side in batch mode
@pytest.mark.slow
def test_batch_sensor_episodes_equal_one_at_a_time():
    # camera and encoder faults run in batch mode too: mixed_faults cut after its encoder bias, a frozen
    # encoder, a camera bias, encoder faults without a camera, each with its own seed, on two threads
    mixed = dataclasses.replace(load_scenario(SCENARIO_DIR / "mixed_faults.toml"), duration=2.7)
    sensor = dataclasses.replace(load_scenario(SCENARIO_DIR / "sensor_faults.toml"), duration=0.4)
    sf = sensor.sensor_faults
    cam = dataclasses.replace(sf[0], sensor="camera", channel=2, onset=0.15, value=0.003)
    scs = [
        mixed,
        dataclasses.replace(sensor, sensor_faults=(dataclasses.replace(sf[1], onset=0.15),)),
        dataclasses.replace(sensor, sensor_faults=(cam,)),
        dataclasses.replace(sensor, sensor_faults=(dataclasses.replace(sf[0], onset=0.1),), camera=scenario().camera),
    ]
    spec = mixed.controllers[0]
    seeds = [0, 1, 2, 3]
    batch = run_batch(scs[0], spec, seeds, scenarios=scs, threads=2)
    for s, seed, rb in zip(scs, seeds, batch, strict=True):
        assert rb.extra["engine"] == "compiled"
        assert_same(run_episode(s, spec, seed=seed, engine="python"), rb)
    found = [e["component"] for e in batch[0].events if e["class"] == "sensor" or e["type"] == "observer residual"]
    assert found == ["actuator", "encoder"]  # the eq 48 fault, then the encoder bias
    assert [e["type"] for e in batch[1].events][:1] == ["frozen reading"]
    assert [e["component"] for e in batch[2].events][:1] == ["camera"]


# ---------------------------------------------------------------- campaigns in batch mode
TINY_CAMPAIGN = """
[campaign]
name = "tiny-batch"
scenario = "paper.toml"
episodes = 5
seed = 3
controllers = ["ftc_hinf", "hinf"]
duration = 0.25

[success]
rms_error_after_fault = 0.005

[draw]
variant = "realistic"

[draw.fault]
type = {choice = ["expression", "bias", "loss_of_effectiveness", "stuck"]}
onset = {uniform = [0.08, 0.15]}
nu = {loguniform = [10.0, 100.0]}
channel = [1, 2, 3]
scale = {uniform = [0.5, 1.5]}
bias = {uniform = [-20.0, 20.0]}
k = {uniform = [0.2, 0.6]}
stuck = {uniform = [-10.0, 10.0]}

[draw.plant]
payload = {uniform = [0.0, 0.3]}
m_e_scale = {uniform = [0.9, 1.1]}
"""


@pytest.mark.slow
def test_campaign_batch_equals_one_at_a_time(tmp_path):

    from deltaftc import cli

    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY_CAMPAIGN)
    run_campaign(spec, tmp_path / "one", workers=1, figures=False)
    ref = comparable(read_results(tmp_path / "one"))
    assert len(ref) == 10 and all(r["status"] == "ok" for r in ref)
    assert len({r["fault_type"] for r in ref}) > 1
    # batches of 3 and 2 episodes, one worker
    o = run_campaign(spec, tmp_path / "batch", workers=1, figures=False, batch=3)
    assert o.ran == 5
    assert comparable(read_results(tmp_path / "batch")) == ref
    # the CLI: 2 workers, batches of up to 4 (3 + 2 to keep both busy)
    argv = ["campaign", str(spec), "--out", str(tmp_path / "cli"), "--workers", "2", "--batch", "4"]
    assert cli.main([*argv, "--no-figures", "--quiet"]) == 0
    assert comparable(read_results(tmp_path / "cli")) == ref


def test_campaign_batch_tasks_and_bad_batch(tmp_path):

    from deltaftc.errors import ConfigError

    ps = [{"index": i} for i in range(7)]
    assert batch_tasks(ps, 1, 2) is ps
    t = batch_tasks(ps, 3, 1)
    assert [len(x["batch"]) for x in t] == [3, 3, 1] and [x["index"] for x in t] == [0, 3, 6]
    assert [len(x["batch"]) for x in batch_tasks(ps, 64, 2)] == [4, 3]
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY_CAMPAIGN)
    with pytest.raises(ConfigError, match="--batch must be >= 1"):
        run_campaign(spec, tmp_path / "x", batch=0)
    assert not (tmp_path / "x").exists()  # refused before anything is written


def test_cli_bad_batch_exits_2_without_output(tmp_path, capsys):
    from deltaftc.cli import main

    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY_CAMPAIGN)
    assert main(["campaign", str(spec), "--batch", "0", "--out", str(tmp_path / "y")]) == 2
    cap = capsys.readouterr()
    assert "--batch must be >= 1, got 0" in cap.err and cap.out == ""
    assert not (tmp_path / "y").exists()
