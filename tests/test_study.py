"""A study's shared set-up and its progress display (deltaftc.study, deltaftc.engine.progress)."""

from __future__ import annotations

import dataclasses
import io

import numpy as np

from deltaftc.engine import episode
from deltaftc.engine.progress import Progress
from deltaftc.model.robot import DeltaRobot
from deltaftc.scenario.scenario import load_scenario
from deltaftc.scenario.trajectory import scenario_reference
from deltaftc.study import run_all


def _same(a, b) -> None:
    assert a.status == b.status and a.reason == b.reason and a.events == b.events and a.alarms == b.alarms
    for k in a.series:
        assert np.array_equal(a.series[k], b.series[k], equal_nan=True), k
    assert np.array_equal(a.qpos, b.qpos)


def test_set_up_made_once_per_reference_leaves_every_episode_unchanged():
    """Every controller of a run shares the reference and its fault-free band (made once); each
    episode equals the one run alone on a set-up of its own, bit for bit."""
    robot = DeltaRobot.default()
    sc = dataclasses.replace(load_scenario(None, robot), duration=1.7).with_controllers(["ftc_hinf", "smc"])
    ref = scenario_reference(sc, robot)
    episode._BANDS.clear()
    shared = run_all(sc, robot, ref, quiet=True)
    assert len(episode._BANDS) == 2  # the full episodes' band and the two-period compile runs' one
    for spec in sc.controllers:
        episode._BANDS.clear()
        alone = episode.run_episode(sc, spec, robot=DeltaRobot.default(), reference=scenario_reference(sc, robot))
        _same(shared[spec.name], alone)
    lo, hi = episode.shared_band(robot, ref, 10, sc.detection.uncertainty, 5)
    lo[:] = np.nan  # an episode's copy: the shared band is untouched
    assert np.isfinite(episode.shared_band(robot, ref, 10, sc.detection.uncertainty, 5)[0]).all()


class _Stream(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self._tty = tty

    def isatty(self) -> bool:
        return self._tty


def test_progress_is_one_line_per_phase_off_a_terminal_a_bar_on_one_and_nothing_when_quiet():
    robot = DeltaRobot.default()
    sc = dataclasses.replace(load_scenario(None, robot), duration=0.3).with_controllers(["ftc_hinf", "hinf"])
    ref = scenario_reference(sc, robot)
    pipe = _Stream(tty=False)
    run_all(sc, robot, ref, progress=Progress(stream=pipe))
    lines = pipe.getvalue().splitlines()
    assert [ln.split(":")[1].strip() for ln in lines] == ["compile", "episodes"]
    assert lines[1].startswith("deltaftc: episodes: 2 x 300 periods") and lines[1].endswith(" s)")
    term = _Stream(tty=True)
    run_all(sc, robot, ref, progress=Progress(stream=term))
    text = term.getvalue()
    assert "/600" in text and "period" in text and text.count("deltaftc: ") == 2  # the bar, then the lines
    quiet = _Stream(tty=True)
    shown = Progress(quiet=True, stream=quiet)
    run_all(sc, robot, ref, progress=shown)
    assert quiet.getvalue() == "" and set(shown.times) == {"compile", "episodes"}
