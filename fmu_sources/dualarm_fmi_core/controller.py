"""The hooks of the controller FMUs BsmcController and FnnBsmcController, for both FMI versions.

Variables: the controllers' ``dualarm.interface`` definitions (inputs q, qd, q_ref, qd_ref,
qdd_ref [1..4]; outputs tau, s [1..4], c1, c2; parameters the flat names of the controller's
parameter set, less the nominal model's q0, qd0 and max_joint_speed, which the control law does
not use).

Sampling (docs/design.md): ``doStep(t, h)`` computes tau from the inputs set before the call
and publishes it, held by the plant over [t, t + h). Until the first doStep the outputs are
tau = 0 and s = 0 (nothing has been measured yet) and c1, c2 = c1_nominal, c2_nominal.
"""

from __future__ import annotations

from typing import Any

from dualarm.params import from_flat



class ControllerCore:
    """The ``SlaveCore`` hooks of a slave that wraps a controller object with ``reset()``,
    ``step_values(t, h, q, qd, q_ref, qd_ref, qdd_ref)`` (ten floats: tau (4), s (4), c1, c2,
    the order of the controller's outputs in the interface), ``get_state()`` and
    ``set_state()``.

    Each glue's ``ControllerSlave`` puts it before its ``DualArmSlave``; a wrapper sets
    ``definition`` and ``controller_class``.
    """

    controller_class: type
    controller = None

    def build(self, flat: dict) -> None:
        params = from_flat(self.definition.parameters, flat)
        self.controller = self.controller_class(params)

    def start(self, t0: float) -> None:
        self.controller.reset()
        out = self.outputs
        out["tau"][:] = 0.0
        out["s"][:] = 0.0
        out["c1"][0] = self.controller.params.c1_nominal
        out["c2"][0] = self.controller.params.c2_nominal

    def advance(self, t: float, h: float) -> None:
        # The controllers validate and copy their inputs at once (bsmc.validate_inputs) and
        # keep none of them: the buffer views can be passed as they are. The outputs in one
        # assignment, in the interface's order (tau, s, c1, c2).
        i = self.inputs
        self.output_buffer[:] = self.controller.step_values(t, h, i["q"], i["qd"], i["q_ref"],
                                                            i["qd_ref"], i["qdd_ref"])

    def object_state(self) -> Any:
        return self.controller.get_state()

    def set_object_state(self, state: Any) -> None:
        self.controller.set_state(state)
