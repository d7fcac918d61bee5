"""Controllers (importable as ``deltaftc.controllers``): registry name -> class."""

from deltaftc.interface import Controller

from .fl import FL
from .ftc_hinf import FTCHInf
from .hinf import HInf
from .smc import SMC

REGISTRY: dict[str, type[Controller]] = {c.name: c for c in (FTCHInf, HInf, SMC, FL)}

__all__ = ["REGISTRY", "FL", "FTCHInf", "HInf", "SMC"]
