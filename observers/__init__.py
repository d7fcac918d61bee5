"""Observers (importable as ``deltaftc.observers``): registry name -> class."""

from deltaftc.observers.stw_tosm import STWTOSM

from deltaftc.interface import Observer

REGISTRY: dict[str, type[Observer]] = {STWTOSM.name: STWTOSM}

__all__ = ["REGISTRY", "STWTOSM"]
