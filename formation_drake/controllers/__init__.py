"""The built-in controllers, one file each, registered through the public `register`.

fsmc (the paper's fuzzy sliding-mode speed loops), smc (constant switching gain),
smc_sat (constant gain, boundary layer) and fagntsmc (the paper's comparison "F
algorithm") are all ``speed_loops`` blocks behind the builder's position loop (Fig. 4).
"""

from formation_drake.controllers.fagntsmc import fagntsmc
from formation_drake.controllers.fsmc import fsmc
from formation_drake.controllers.smc import smc
from formation_drake.controllers.smc_sat import smc_sat
from formation_drake.registry import register

register("fsmc", fsmc)
register("smc", smc)
register("smc_sat", smc_sat)
register("fagntsmc", fagntsmc)
