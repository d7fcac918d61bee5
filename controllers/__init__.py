"""Controllers (importable as ``deltaftc.controllers``): registry name -> class."""

from deltaftc.controllers.fl import FL
from deltaftc.controllers.ftc_hinf import FTCHInf
from deltaftc.controllers.hinf import HInf
from deltaftc.controllers.smc import SMC

from deltaftc.interface import Controller

REGISTRY: dict[str, type[Controller]] = {c.name: c for c in (HInf, FTCHInf, SMC, FL)}

__all__ = ["REGISTRY", "FL", "FTCHInf", "HInf", "SMC"]
