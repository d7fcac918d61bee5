"""The Python API: the lazy exports of `deltaftc`, run_all against run_episode, the dataframe of
an episode, and the code blocks of docs/api.md run as written."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import assert_same_episode

import deltaftc
from deltaftc.engine.episode import run_episode
from deltaftc.model.robot import DeltaRobot
from deltaftc.record import SERIES
from deltaftc.scenario.scenario import load_scenario
from deltaftc.scenario.trajectory import scenario_reference

ROOT = Path(__file__).resolve().parents[1]
API_DOC = ROOT / "docs" / "api.md"


def python_blocks(md: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", md, flags=re.S | re.M)


def test_import_is_light_and_every_export_resolves():
    code = "import sys, deltaftc; print(sorted(m for m in ('numpy', 'mujoco', 'matplotlib') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    for name, target in deltaftc.EXPORTS.items():
        value = getattr(deltaftc, name)
        module, _, attr = target.partition(":")
        assert value is getattr(sys.modules[module], attr)
        if callable(value):
            assert value.__doc__ and len(value.__doc__.strip()) > 20, name
    assert set(deltaftc.EXPORTS) <= set(dir(deltaftc)) and set(deltaftc.EXPORTS) <= set(deltaftc.__all__)
    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        deltaftc.nonexistent  # noqa: B018


def test_run_all_equals_run_episode_and_dataframe():
    robot = DeltaRobot.default()
    sc = dataclasses.replace(load_scenario("paper", robot), duration=0.2).with_controllers(["ftc_hinf", "smc"])
    results = deltaftc.run_all(sc, robot, quiet=True)
    assert list(results) == ["ftc_hinf", "smc"]
    ref = scenario_reference(sc, robot)
    assert len(ref.t) == 200 and ref.t[1] == sc.dt_control
    for spec in sc.controllers:
        r = results[spec.name]
        assert r.n == 200 and r.status == "ok"
        assert_same_episode(run_episode(sc, spec, robot=robot, reference=ref), r)
    r = results["ftc_hinf"]
    df = r.to_dataframe()
    assert df.shape == (200, 3 * len(r.series)) and df.index.name == "t"
    assert np.array_equal(df.index.to_numpy(), r.t)
    assert np.array_equal(df["q2"].to_numpy(), r["q"][:, 1]) and np.array_equal(df["p_z"].to_numpy(), r["p"][:, 2])
    assert df.attrs["units"]["t"] == "s" and df.attrs["units"]["tau_sat3"] == "N" and df.attrs["units"]["pd_y"] == "m/s"
    assert set(df.attrs["units"]) == {"t", *df.columns}
    assert df.attrs["meta"]["controller"] == "ftc_hinf"
    assert {c.rstrip("123").removesuffix("_x").removesuffix("_y").removesuffix("_z") for c in df.columns} == set(SERIES)


def test_plan_matches_the_scenario_trajectory():
    p = deltaftc.plan("paper")
    sc = load_scenario("paper")
    assert p.mode == "obstacles" and np.array_equal(p.times, sc.traj_times) and np.array_equal(p.points, sc.traj_points)
    assert p.report.min_clearance >= p.margin and p.report.max_force < p.report.force_allowed
    doc = p.to_dict()
    assert doc["accuracy_points"]["times"] == p.times.tolist() and len(doc["obstacles"]) == len(p.obstacles) > 0


def test_docs_api_examples_run(tmp_path, monkeypatch, capsys):
    blocks = python_blocks(API_DOC.read_text())
    assert len(blocks) == 2
    monkeypatch.chdir(tmp_path)
    for code in blocks:
        exec(compile(code, str(API_DOC), "exec"), {"__name__": "__docs__"})
    out = capsys.readouterr().out
    itae = {m[0]: float(m[1]) for m in re.findall(r"^(ftc_hinf|hinf)\s+ok\s+ITAE (\S+)", out, flags=re.M)}
    assert set(itae) == {"ftc_hinf", "hinf"} and all(0 < v < 1 for v in itae.values())
    assert (tmp_path / "out/api_example/figures/fig04_joint_errors.png").stat().st_size > 10_000
    assert "largest error on slider 1:" in out and "min clearance" in out
