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
    lo, hi, _split, _dmp = episode.shared_band(robot, ref, 10, sc.detection.uncertainty, 5)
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


def test_controllers_in_forked_processes_give_the_numbers_of_this_process():
    """deltaftc.engine.forked: two groups (controllers of one compiled loop together), the same
    episodes bit for bit as run here, in the scenario's order; `meanwhile` runs here meanwhile;
    one compile line, then the episodes' line."""
    from deltaftc.engine import forked

    robot = DeltaRobot.default()
    names = ["ftc_hinf", "smc", "ftc_hinf_table1", "fl"]
    sc = dataclasses.replace(load_scenario(None, robot), duration=0.6).with_controllers(names)
    ref = scenario_reference(sc, robot)
    groups = forked.groups(sc, 2)
    assert sorted(s.name for g in groups for s in g) == sorted(names) and len(groups) == 2
    together = next(g for g in groups if any(s.name == "ftc_hinf" for s in g))
    assert "ftc_hinf_table1" in [s.name for s in together]  # one loop, one process
    assert len(forked.groups(sc, 8)) == 3  # at most one process per loop
    here = run_all(sc, robot, ref, quiet=True)
    called = []
    pipe = _Stream(tty=False)
    there = run_all(sc, robot, ref, progress=Progress(stream=pipe), workers=2, meanwhile=lambda: called.append(1))
    assert list(there) == names and called == [1]
    for n in names:
        _same(here[n], there[n])
        assert here[n].t_detect == there[n].t_detect and here[n].extra["engine"] == there[n].extra["engine"]
    lines = pipe.getvalue().splitlines()
    assert [ln.split(":")[1].strip() for ln in lines] == ["compile", "episodes"]
    assert "in 2 processes" in lines[0] and lines[1].startswith("deltaftc: episodes: 4 x 600 periods")


def test_a_failure_in_a_forked_group_fails_the_run_as_itself(monkeypatch):
    """An OSError inside a group's process is raised here as an OSError (a full disk reads as one);
    another error as GroupError with the group's traceback."""
    import errno

    import pytest

    from deltaftc.engine import forked

    robot = DeltaRobot.default()
    sc = dataclasses.replace(load_scenario(None, robot), duration=0.2).with_controllers(["ftc_hinf", "smc"])
    ref = scenario_reference(sc, robot)
    real = forked.run_episode

    def failing(scenario, spec, **kw):
        if spec.name == "smc" and scenario.duration > 0.1:
            raise OSError(errno.ENOSPC, "No space left on device", "x.csv")
        return real(scenario, spec, **kw)

    monkeypatch.setattr(forked, "run_episode", failing)
    with pytest.raises(OSError) as err:
        run_all(sc, robot, ref, quiet=True, workers=2)
    assert err.value.errno == errno.ENOSPC

    def broken(scenario, spec, **kw):
        raise ValueError("a bug")

    monkeypatch.setattr(forked, "run_episode", broken)
    with pytest.raises(forked.GroupError, match="ValueError: a bug"):
        run_all(sc, robot, ref, quiet=True, workers=2)
