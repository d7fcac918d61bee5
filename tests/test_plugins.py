"""Plug-ins through entry points (deltaftc/plugins.py): a controller of another package, found by its
distribution's metadata, runs by name from a scenario; a broken plug-in is refused by name, with why."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import tomllib

import numpy as np
import pytest
from deltaftc.controllers import BUILTIN, REGISTRY

from deltaftc import plugins
from deltaftc.campaign.worker import run_payload
from deltaftc.engine.episode import run_episode
from deltaftc.engine.kernel import EngineUnavailable
from deltaftc.errors import ConfigError
from deltaftc.fdi.detection import BUILTIN_DETECTORS, DETECTORS, Detector
from deltaftc.interface import Controller
from deltaftc.scenario.scenario import load_scenario

PLUGIN = '''
"""A PD computed-torque controller and two detectors from another package (Python engine only)."""
from dataclasses import dataclass

from deltaftc.fdi.detection import Detector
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


@dataclass(frozen=True)
class FixedParams:
    threshold: float = 5.0  # N on |M z_hat|


class FixedThreshold(Detector):
    """The fixed-threshold detector of the paper's first version: |M z_hat| > threshold."""
    name = "fixed_thr"
    Params = FixedParams

    def update(self, k, t, fe, qd, tau_prev, terms):
        s, thr = self.state, self.options.threshold
        for i in range(3):
            s.residual[i] = s.estimate[i] = fe[i]
            on = abs(fe[i]) > thr
            if on and not s.alarm_on[i]:
                self.alarms.append((t, i + 1))
            s.alarm_on[i] = on
        return s.residual


class RaisingDetector(Detector):
    name = "raising_det"

    def update(self, k, t, fe, qd, tau_prev, terms):
        if t > 0.05:
            raise FloatingPointError("the detector's own bug")
        return super().update(k, t, fe, qd, tau_prev, terms)
'''
ENTRY_POINTS = """
[deltaftc.controllers]
my_pd = my_plugin:MyPD
hinf = my_plugin:MyPD

[deltaftc.observers]
bad_obs = my_plugin:Missing

[deltaftc.detectors]
fixed_thr = my_plugin:FixedThreshold
raising_det = my_plugin:RaisingDetector
band = my_plugin:FixedThreshold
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


DETECTOR_SCENARIO = """
[scenario]
name = "plugin_detector"
duration = 0.4
controllers = ["hinf"]
[trajectory]
times = [0.0, 0.4]
points = [[0.0, 0.0, -0.42], [0.01, 0.0, -0.42]]
[[faults.actuator]]
type = "bias"
channel = 2
value = 30.0
onset = 0.2
[detection]
type = "fixed_thr"
[detection.options]
threshold = 4.0
"""


def test_a_plugin_detector_runs_by_name_in_the_python_engine(installed, tmp_path, monkeypatch):
    found = plugins.discover(plugins.DETECTOR_GROUP, Detector, BUILTIN_DETECTORS)
    assert sorted(found) == ["fixed_thr", "raising_det"] and "the name of a built-in" in plugins.IGNORED["band"]
    for name, cls in found.items():
        monkeypatch.setitem(DETECTORS, name, cls)
    path = tmp_path / "d.toml"
    path.write_text(DETECTOR_SCENARIO)
    sc = load_scenario(path)
    assert sc.detector_type == "fixed_thr" and sc.detector_options.threshold == 4.0
    r = run_episode(sc, sc.controllers[0])
    assert r.status == "ok" and r.extra["engine"] == "python"
    assert np.array_equal(r["residual"], r["fault_est"])  # the plug-in's residual: M z_hat itself
    on = np.abs(r["fault_est"]) > 4.0  # its alarms: the rising edges of |M z_hat| > 4 N, channel by channel
    rising = on & ~np.vstack([np.zeros((1, 3), bool), on[:-1]])
    assert r.alarms == sorted((float(r.t[k]), c + 1) for k, c in zip(*np.nonzero(rising), strict=True))
    assert r.alarms and min(r.alarms)[0] >= 0.2 and 2 in r.isolated_channels  # after the onset, the faulty channel
    with pytest.raises(EngineUnavailable, match="detector 'fixed_thr' is a plug-in, which runs in the Python engine"):
        run_episode(sc, sc.controllers[0], engine="compiled")


def test_an_unknown_or_failing_plugin_detector(installed, tmp_path, monkeypatch):
    monkeypatch.setitem(DETECTORS, "raising_det", plugins.discover(plugins.DETECTOR_GROUP, Detector, {})["raising_det"])
    path = tmp_path / "d.toml"
    path.write_text(DETECTOR_SCENARIO.replace('type = "fixed_thr"', 'type = "nope"'))
    with pytest.raises(ConfigError, match=r"key 'detection.type' must be one of \['band', .*got 'nope'"):
        load_scenario(path)
    raw = tomllib.loads(DETECTOR_SCENARIO.replace('type = "fixed_thr"', 'type = "raising_det"').replace(
        "[detection.options]\nthreshold = 4.0\n", ""))  # fmt: skip
    out = run_payload(
        {"index": 0, "scenario": raw, "source": "d.toml", "controllers": ["hinf", "smc"], "duration": 0.3}
    )
    rows = out["rows"]  # the campaign worker: each episode ends as error, the campaign goes on
    assert [r["status"] for r in rows] == ["error", "error"]
    assert "FloatingPointError: the detector's own bug" in rows[0]["reason"]
    assert "Traceback" in rows[0]["traceback"] and "in update" in rows[0]["traceback"]
