"""Edge cases of the run a user meets by accident: an episode that ends at its first step, an empty
camera table."""

from __future__ import annotations

import json

import pytest

from deltaftc import cli
from deltaftc.scenario.scenario import load_scenario

SHORT = """
[scenario]
name = "edge"
duration = 0.05
controllers = ["hinf"]
[trajectory]
times = [0.0, 0.05]
points = [[0.0, 0.0, -0.42], [0.001, 0.0, -0.42]]
"""


@pytest.mark.slow
def test_an_episode_that_ends_at_its_first_step_still_gets_its_figures_and_report(tmp_path, capsys):
    path = tmp_path / "edge.toml"
    path.write_text(SHORT + '[[faults.actuator]]\ntype = "expression"\nonset = 0.0\nexpr = ["log(-1 - t)", "0", "0"]\n')
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out), "--no-recording"]) == cli.EXIT_DIVERGED
    m = json.loads((out / "metrics.json").read_text())["controllers"]["hinf"]
    assert m["status"] == "error" and "log(-1 - t) = nan" in m["reason"] and m["reason"].startswith("t=0.000 s")
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert len(figs) >= 9 and all((out / "figures" / f).stat().st_size > 5000 for f in figs)
    assert "error" in (out / "report.md").read_text()
    assert "internal error" not in capsys.readouterr().err


def test_an_empty_camera_table_is_a_camera_with_the_defaults(tmp_path):
    path = tmp_path / "cam.toml"
    path.write_text(SHORT + "[sensors.camera]\n")
    cam = load_scenario(path).camera
    assert cam.enabled and cam.rate == 200.0 and cam.latency == 0.01
    path.write_text(SHORT)
    assert not load_scenario(path).camera.enabled  # absent: no camera (the paper's setting)
