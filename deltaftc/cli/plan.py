"""`deltaftc plan`: path planning around obstacles."""

from deltaftc.scenario.planning import add_arguments, run

__all__ = ["add_arguments", "run"]
