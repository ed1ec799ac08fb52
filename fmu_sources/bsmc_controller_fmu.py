"""BsmcController.fmu: backstepping sliding-mode control, eq. (21) with M-dot z2
(docs/model.md, the controllers).

K-hat is the nominal model (its parameters are the plant's names). The gain parameters are
``c1_nominal`` and ``c2_nominal``: FMI forbids a parameter and an output of one name, and the
outputs ``c1``, ``c2`` report the gains in force. Variables: dualarm.interface.BSMC; sampling:
dualarm_fmi_core.controller.
"""

from dualarm.bsmc import BsmcController as _Controller
from dualarm.interface import BSMC
from dualarm_fmi import ControllerSlave


class BsmcController(ControllerSlave):
    """BSMC with the nominal model as K-hat; tau computed in doStep(t, h), held over the step."""

    definition = BSMC
    controller_class = _Controller
