"""``python -m deltaftc``: the same command line as ``deltaftc``."""

from deltaftc.cli import entry

entry()
