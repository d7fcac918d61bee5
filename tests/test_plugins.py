"""Plug-ins through entry points (deltaftc/plugins.py): a controller of another package, found by its
distribution's metadata, runs by name from a scenario; a broken plug-in is refused by name, with why."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from deltaftc.controllers import BUILTIN, REGISTRY

from deltaftc import plugins
from deltaftc.engine.episode import run_episode
from deltaftc.errors import ConfigError
from deltaftc.interface import Controller
from deltaftc.scenario.scenario import load_scenario

PLUGIN = '''
"""A PD computed-torque controller from another package (Python engine only: no compiled law)."""
from dataclasses import dataclass

from deltaftc.interface import Controller


@dataclass(frozen=True)
class MyPDParams:
    kp: float = 400.0
    kd: float = 40.0


class MyPD(Controller):
    name = "my_pd"
    Params = MyPDParams

    def control(self, t, est, ref, terms):
        v = ref.qdd - self.params.kd * (est.qd - ref.qd) - self.params.kp * (est.q - ref.q)
        return terms.M @ v + terms.C(est.qd) @ est.qd + terms.G
'''
ENTRY_POINTS = """
[deltaftc.controllers]
my_pd = my_plugin:MyPD
hinf = my_plugin:MyPD

[deltaftc.observers]
bad_obs = my_plugin:Missing
"""
SCENARIO = """
[scenario]
name = "plugin"
duration = 0.3
controllers = ["my_pd", "hinf"]
[trajectory]
times = [0.0, 0.3]
points = [[0.0, 0.0, -0.42], [0.01, 0.0, -0.42]]
[controller.my_pd]
kp = 300.0
"""


@pytest.fixture()
def installed(tmp_path, monkeypatch):
    """A distribution 'my-plugin' with its entry points, on sys.path (as `pip install` would leave it)."""
    (tmp_path / "my_plugin.py").write_text(textwrap.dedent(PLUGIN))
    info = tmp_path / "my_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(plugins, "BROKEN", {})
    monkeypatch.setattr(plugins, "IGNORED", {})
    return tmp_path


def test_a_plugin_controller_is_found_and_runs_by_name(installed, tmp_path, monkeypatch):
    found = plugins.discover(plugins.CONTROLLER_GROUP, Controller, BUILTIN)
    assert list(found) == ["my_pd"] and found["my_pd"].__module__ == "my_plugin"
    assert plugins.broken("hinf") is None and "the name of a built-in" in plugins.IGNORED["hinf"]  # built-in wins
    monkeypatch.setitem(REGISTRY, "my_pd", found["my_pd"])
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO)
    sc = load_scenario(path)
    spec = sc.controllers[0]
    assert spec.type == "my_pd" and spec.params.kp == 300.0 and spec.params.kd == 40.0
    r = run_episode(sc, spec)
    assert r.status == "ok" and r.extra["engine"] == "python"  # no compiled law: the Python engine
    assert np.linalg.norm(r["q"] - r["q_d"], axis=1).max() < 2e-3  # and it tracks the MuJoCo plant


def test_a_broken_plugin_is_refused_with_its_entry_point_and_error(installed, tmp_path):
    plugins.discover(plugins.OBSERVER_GROUP, object, {})
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO.replace('["my_pd", "hinf"]', '["hinf"]').replace("[controller.my_pd]\nkp = 300.0\n", "")
                    + '[observer]\ntype = "bad_obs"\n')  # fmt: skip
    with pytest.raises(ConfigError, match=r"plug-in 'bad_obs' \(my_plugin:Missing.*failed to load: AttributeError"):
        load_scenario(path)


@pytest.mark.slow
def test_a_plugin_runs_from_the_command_line_in_a_fresh_process(installed, tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO)
    env = dict(os.environ, PYTHONPATH=str(installed), MUJOCO_GL=os.environ.get("MUJOCO_GL") or "egl")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "deltaftc", "run", str(path), "--out", str(out), "--no-figures", "--no-recording"]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    m = json.loads((out / "metrics.json").read_text())["controllers"]
    assert set(m) == {"my_pd", "hinf"} and m["my_pd"]["status"] == "ok" and m["my_pd"]["ITAE"] > 0
