"""`deltaftc view`: open a rerun recording in the viewer."""

from deltaftc.viz.recording import add_arguments, run

__all__ = ["add_arguments", "run"]
