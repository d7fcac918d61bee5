"""Controllers (importable as ``deltaftc.controllers``): registry name -> class, the built-ins and
the plug-ins other installed packages register (`deltaftc.plugins`)."""

from deltaftc.controllers.fl import FL
from deltaftc.controllers.ftc_fl import FTCFL
from deltaftc.controllers.ftc_hinf import FTCHInf
from deltaftc.controllers.ftc_hinf_table1 import FTCHInfTable1
from deltaftc.controllers.ftc_smc import FTCSMC
from deltaftc.controllers.hinf import HInf, HInfTable1
from deltaftc.controllers.smc import SMC

from deltaftc.interface import Controller
from deltaftc.plugins import CONTROLLER_GROUP, discover

BUILTIN: dict[str, type[Controller]] = {
    c.name: c for c in (HInf, FTCHInf, SMC, FTCSMC, FL, FTCFL, HInfTable1, FTCHInfTable1)
}
REGISTRY: dict[str, type[Controller]] = BUILTIN | discover(CONTROLLER_GROUP, Controller, BUILTIN)

__all__ = ["BUILTIN", "REGISTRY", "FL", "FTCFL", "FTCHInf", "FTCHInfTable1", "FTCSMC", "HInf", "HInfTable1", "SMC"]
