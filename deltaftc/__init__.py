"""deltaftc: a MuJoCo-backed testbed for active fault-tolerant control of a 3[P2(US)] delta robot."""

from deltaftc.model.robot import DeltaRobot, RobotParams

__all__ = ["DeltaRobot", "RobotParams"]
__version__ = "0.1.0"
