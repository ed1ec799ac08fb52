"""FnnBsmcController.fmu: the fuzzy-neural adaptive sliding-mode controller, eq. (26).

RBF estimate of K with sigma-modified adaptation (30), c1 and c2 set online by the Mamdani
modifier (MODEL.md 7). The gain parameters are ``c1_nominal`` and ``c2_nominal`` (used when the
modifier is off): FMI forbids a parameter and an output of one name, and the outputs ``c1``,
``c2`` report the gains in force. Interface and sampling: dualarm_fmi.controller.
"""

from dualarm.fnn_bsmc import FnnBsmcController as _Controller
from dualarm.params import FnnBsmcParams
from dualarm_fmi import keep_namespace
from dualarm_fmi.controller import ControllerSlave

keep_namespace(globals())   # pythonfmu 0.7 instantiation bug: see dualarm_fmi.slave


class FnnBsmcController(ControllerSlave):
    """FNN-BSMC: adaptive RBF weights and fuzzy gain filters are the FMU's state."""

    description = ("Fuzzy-neural-network backstepping sliding-mode controller (FNN-BSMC) of "
                   "the dual-arm robot; parameters c1_nominal, c2_nominal are the gains when "
                   "the fuzzy modifier is off (outputs c1, c2 report the gains in force)")
    params_class = FnnBsmcParams
    controller_class = _Controller
