"""`deltaftc validate`: headless plant-mismatch validation."""

from deltaftc.sim.validate import add_arguments, run

__all__ = ["add_arguments", "run"]
