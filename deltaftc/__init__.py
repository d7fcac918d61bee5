"""deltaftc: a MuJoCo-backed testbed for active fault-tolerant control of a 3[P2(US)] delta robot.

The names a Python session needs are available here and imported on first use, so
``import deltaftc`` stays light::

    import deltaftc

    sc = deltaftc.load_scenario("paper")
    results = deltaftc.run_all(sc)                     # {controller: EpisodeResult}
    deltaftc.episode_metrics(results["ftc_hinf"])["ITAE"]
    results["ftc_hinf"].to_dataframe()

`EXPORTS` says where each name lives; docs/api.md walks through an example.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# public name -> "module:attribute" that defines it (the one table to edit when a name moves)
EXPORTS: dict[str, str] = {
    # the robot's analytical model
    "DeltaRobot": "deltaftc.model.robot:DeltaRobot",
    "RobotParams": "deltaftc.model.robot:RobotParams",
    # scenarios
    "Scenario": "deltaftc.scenario.scenario:Scenario",
    "load_scenario": "deltaftc.scenario.scenario:load_scenario",
    "scenario_path": "deltaftc.resources:scenario_path",
    # episodes
    "run_episode": "deltaftc.engine.episode:run_episode",
    "run_all": "deltaftc.study:run_all",
    "EpisodeResult": "deltaftc.record:EpisodeResult",
    "SERIES": "deltaftc.record:SERIES",
    # metrics
    "episode_metrics": "deltaftc.analysis.metrics:episode_metrics",
    "UNITS": "deltaftc.analysis.metrics:UNITS",
    # plant validation and path planning
    "validate": "deltaftc.sim.validate:validate",
    "plan": "deltaftc.scenario.planning:plan",
    # outputs from results
    "write_recording": "deltaftc.viz.recording.write:write_recording",
    "write_figures": "deltaftc.api:write_figures",
    "write_video": "deltaftc.viz.video.compose:render_results",
}

__all__ = ["EXPORTS", "__version__", *EXPORTS]


def __getattr__(name: str) -> Any:
    """Import an exported name from its module on first access (then cache it here)."""
    target = EXPORTS.get(name)
    if target is None:
        raise AttributeError(f"module 'deltaftc' has no attribute {name!r}")
    module, _, attr = target.partition(":")
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(EXPORTS))
