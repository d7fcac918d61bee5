"""Controllers (importable as ``deltaftc.controllers``): registry name -> class."""

from deltaftc.controllers.fl import FL
from deltaftc.controllers.ftc_fl import FTCFL
from deltaftc.controllers.ftc_hinf import FTCHInf
from deltaftc.controllers.ftc_smc import FTCSMC
from deltaftc.controllers.hinf import HInf
from deltaftc.controllers.smc import SMC

from deltaftc.interface import Controller

REGISTRY: dict[str, type[Controller]] = {c.name: c for c in (HInf, FTCHInf, SMC, FTCSMC, FL, FTCFL)}

__all__ = ["REGISTRY", "FL", "FTCFL", "FTCHInf", "FTCSMC", "HInf", "SMC"]
