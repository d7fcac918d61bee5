"""Observers (importable as ``deltaftc.observers``): registry name -> class, the built-ins and the
plug-ins other installed packages register (`deltaftc.plugins`)."""

from deltaftc.observers.stw_tosm import STWTOSM

from deltaftc.interface import Observer
from deltaftc.plugins import OBSERVER_GROUP, discover

BUILTIN: dict[str, type[Observer]] = {STWTOSM.name: STWTOSM}
REGISTRY: dict[str, type[Observer]] = BUILTIN | discover(OBSERVER_GROUP, Observer, BUILTIN)

__all__ = ["BUILTIN", "REGISTRY", "STWTOSM"]
