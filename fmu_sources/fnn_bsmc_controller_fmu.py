"""FnnBsmcController.fmu: the fuzzy-neural adaptive sliding-mode controller, eq. (26).

RBF estimate of K with sigma-modified adaptation (30), c1 and c2 set online by the Mamdani
modifier (docs/model.md, the controllers). The gain parameters are ``c1_nominal`` and
``c2_nominal`` (used when the modifier is off): FMI forbids a parameter and an output of one
name, and the outputs ``c1``, ``c2`` report the gains in force. Variables:
dualarm.interface.FNN_BSMC; sampling: dualarm_fmi_core.controller.
"""

from dualarm.fnn_bsmc import FnnBsmcController as _Controller
from dualarm.interface import FNN_BSMC
from dualarm_fmi import ControllerSlave


class FnnBsmcController(ControllerSlave):
    """FNN-BSMC: adaptive RBF weights and fuzzy gain filters are the FMU's state."""

    definition = FNN_BSMC
    controller_class = _Controller
