"""Shared fixtures (kept small: each test module builds what else it needs)."""

import numpy as np
import pytest

from deltaftc.model.robot import DeltaRobot


@pytest.fixture(scope="session")
def robot() -> DeltaRobot:
    """The robot of the shipped parameter file."""
    return DeltaRobot.default()


@pytest.fixture(scope="session")
def workspace_points(robot: DeltaRobot) -> np.ndarray:
    """60 platform positions spread over the usable workspace (fixed seed)."""
    rng = np.random.default_rng(1234)
    pts: list[np.ndarray] = []
    while len(pts) < 60:
        p = rng.uniform([-0.35, -0.35, -0.6], [0.35, 0.35, -0.15])
        if robot.in_workspace(p):
            pts.append(p)
    return np.array(pts)
