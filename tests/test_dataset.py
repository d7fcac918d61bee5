"""Labelled datasets (deltaftc/dataset): `deltaftc dataset` runs a campaign's episodes on its workers and
writes Parquet partitioned by split and run; the rows are the episode records with ground-truth labels;
the split never shares a plant draw; the data card's baseline is the built-in detector's scorecard on
the test split; a failing component ends its run as error with the traceback."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from deltaftc.controllers import REGISTRY
from deltaftc.controllers.hinf import HInf

from deltaftc.campaign.draws import episode_payloads
from deltaftc.campaign.scorecard import diagnosis_scorecard
from deltaftc.campaign.spec import load_campaign
from deltaftc.cli import main
from deltaftc.dataset import load
from deltaftc.dataset.card import RAN, assign_splits, plant_key
from deltaftc.dataset.export import export_dataset, export_task
from deltaftc.engine.episode import run_episode
from deltaftc.errors import ConfigError
from deltaftc.resources import scenario_path
from deltaftc.scenario.scenario import parse_scenario

SPEC = """
[campaign]
name = "small"
scenario = "{scenario}"
episodes = 5
seed = 11
controllers = ["ftc_hinf", "hinf"]
duration = 1.6
[draw]
variant = "realistic"
noise_seed = {{int = [0, 4294967295]}}
[draw.fault]
type = {{choice = ["bias", "loss_of_effectiveness"]}}
onset = {{uniform = [0.8, 1.2]}}
nu = {{loguniform = [20.0, 200.0]}}
channel = [1, 2, 3]
bias = {{uniform = [-40.0, 40.0]}}
k = {{uniform = [0.3, 0.8]}}
[draw.plant]
payload = {{uniform = [0.0, 0.5]}}
"""


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("spec") / "small.toml"
    p.write_text(SPEC.format(scenario=scenario_path("paper").as_posix()))
    return p


@pytest.fixture(scope="module")
def exported(spec_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "small"
    rc = main(["dataset", str(spec_file), "--out", str(out), "--workers", "2", "--controllers", "ftc_hinf,hinf",
               "--test-fraction", "0.4", "--quiet"])  # fmt: skip
    assert rc == 0
    return out


def test_the_dataset_holds_every_run_partitioned_by_split_and_run(exported, spec_file):
    ds = load(exported)
    assert len(ds.runs) == 10 and set(ds.runs["status"]) == {"ok"}
    parts = sorted(p.relative_to(exported / "data").parts[:2] for p in (exported / "data").rglob("part.parquet"))
    assert len(parts) == 10
    for _, r in ds.runs.iterrows():
        assert (f"split={r['split']}", f"run={r['run_id']}") in parts
    df = ds.frame()
    assert len(df) == 10 * 1600 == ds.runs["periods"].sum()
    card = json.loads((exported / "datacard.json").read_text())
    assert card["spec_digest"] == load_campaign(spec_file).with_controllers(["ftc_hinf", "hinf"]).digest
    assert {"q_meas1", "tau_sat3", "tau_applied2", "z_hat1", "residual3", "label_magnitude"} <= set(card["columns"])
    assert card["columns"]["residual1"]["unit"] == "N" and card["columns"]["q_meas1"]["unit"] == "m"


def test_no_plant_draw_is_in_both_splits_and_the_split_is_by_draw(exported, spec_file):
    ds = load(exported)
    keys = {s: {plant_key(r) for r in ds.runs[ds.runs.split == s].to_dict("records")} for s in ("train", "test")}
    assert keys["train"] and keys["test"] and not keys["train"] & keys["test"]
    assert ds.card["splits"]["test"]["runs"] + ds.card["splits"]["train"]["runs"] == 10
    for _, g in ds.runs.groupby("episode"):
        assert g["split"].nunique() == 1  # both controllers of an episode in one split
    spec = load_campaign(spec_file)
    payloads = episode_payloads(spec, range(5))
    # two episodes with one plant draw land together, whatever their noise and faults
    twin = dict(payloads[1], index=9, columns={**payloads[1]["columns"], "seed": 1, "fault_type": "bias"})
    sp = assign_splits(spec, [*payloads, twin], 0.4)
    assert sp[9] == sp[1]


def test_the_rows_are_the_episode_record_with_labels_from_the_ground_truth(exported, spec_file):
    ds = load(exported)
    r0 = ds.runs.iloc[2]
    df = ds.frame(columns=None)
    rows = df[df["run"] == r0["run_id"]].reset_index(drop=True)
    # the same episode run here gives the same numbers bit for bit
    spec = load_campaign(spec_file).with_controllers(["ftc_hinf", "hinf"])
    p = episode_payloads(spec, [int(r0["episode"])])[0]
    sc = dataclasses.replace(parse_scenario(p["scenario"], p["source"]), duration=spec.duration)
    sc = sc.with_controllers([r0["controller"]])
    r = run_episode(sc, sc.controllers[0])
    for s in ("q_meas", "tau_sat", "tau_applied", "fault", "z_hat", "residual", "alarm_hi"):
        for i in range(3):
            assert np.array_equal(rows[f"{s}{i + 1}"].to_numpy(), r[s][:, i], equal_nan=True), (s, i)
    onset, ch = float(r0["fault_onset"]), int(r0["fault_channel"])
    active = rows["t"].to_numpy() >= onset - 1e-12
    assert np.array_equal(rows["label_active"].to_numpy(), active)
    assert set(rows.loc[active, "label_channel"]) == {ch} and set(rows.loc[~active, "label_channel"]) == {0}
    assert set(rows.loc[active, "label_type"]) == {r0["fault_type"]} and set(rows.loc[~active, "label_class"]) == {
        "none"
    }
    assert np.array_equal(rows.loc[active, "label_magnitude"].to_numpy(), r["fault"][active, ch - 1])
    assert (rows.loc[~active, "label_fault_id"] == -1).all() and (rows.loc[active, "label_fault_id"] == 0).all()


def test_the_baseline_row_is_the_built_in_detectors_scorecard_on_the_test_split(exported):
    ds = load(exported)
    for c in ("ftc_hinf", "hinf"):
        test = [r for r in ds.runs.to_dict("records") if r["split"] == "test" and r["controller"] == c]
        want = json.loads(json.dumps(diagnosis_scorecard(test, RAN), default=str))
        got = ds.card["baseline"][c]
        assert got["runs"] == len(test) > 0
        assert got["scorecard"]["detected"] == want["detected"]
        assert got["scorecard"]["false_alarm_episodes"] == want["false_alarm_episodes"]
    assert "Baseline" in (exported / "datacard.md").read_text()


class _Broken(HInf):
    name = "broken_ctl"
    law = None  # the Python engine: control() runs

    def control(self, t, est, ref, terms):
        raise KeyError("a plug-in's own bug")


def test_a_component_that_raises_ends_its_run_as_error_with_the_traceback(monkeypatch, tmp_path, spec_file):
    monkeypatch.setitem(REGISTRY, _Broken.name, _Broken)
    spec = load_campaign(spec_file).with_controllers([_Broken.name, "hinf"]).with_duration(0.2)
    p = episode_payloads(spec, [0])[0]
    p.update(out=str(tmp_path), split="train")
    rows = export_task(p)["rows"]
    assert [r["status"] for r in rows] == ["error", "ok"]
    assert "KeyError" in rows[0]["reason"] and "a plug-in's own bug" in rows[0]["reason"]
    assert "Traceback" in rows[0]["traceback"] and "control" in rows[0]["traceback"]
    assert (tmp_path / "data" / "split=train" / "run=e000000-hinf" / "part.parquet").exists()


def test_bad_output_folders_and_options_are_refused(tmp_path, exported, spec_file):
    (tmp_path / "x.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not empty and not a dataset"):
        export_dataset(spec_file, tmp_path, episodes=1)
    with pytest.raises(ConfigError, match="already holds a dataset; pass --overwrite"):
        export_dataset(spec_file, exported, episodes=1)
    with pytest.raises(ConfigError, match="test-fraction"):
        export_dataset(spec_file, tmp_path / "new", episodes=1, test_fraction=1.5)
    with pytest.raises(ConfigError, match="not a deltaftc dataset"):
        load(tmp_path)
