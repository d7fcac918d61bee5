"""`deltaftc render`: offscreen videos of fault episodes."""

from deltaftc.viz.render import add_arguments, run

__all__ = ["add_arguments", "run"]
