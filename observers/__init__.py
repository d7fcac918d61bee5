"""Observers (importable as ``deltaftc.observers``): registry name -> class."""

from deltaftc.interface import Observer

from .stw_tosm import STWTOSM

REGISTRY: dict[str, type[Observer]] = {STWTOSM.name: STWTOSM}

__all__ = ["REGISTRY", "STWTOSM"]
