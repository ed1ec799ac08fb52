"""The controller FMU interface shared by BsmcController and FnnBsmcController.

Inputs q, qd, q_ref, qd_ref, qdd_ref [1..4]; outputs tau, s [1..4], c1, c2; parameters the
flat names of the controller's parameter set. The nominal robot model's q0, qd0 and
max_joint_speed are not parameters: the control law does not use them.

Sampling (docs/design.md): ``doStep(t, h)`` computes tau from the inputs set before the call
and publishes it, held by the plant over [t, t + h). Until the first doStep the outputs are
tau = 0 and s = 0 (nothing has been measured yet) and c1, c2 = c1_nominal, c2_nominal.
"""

from __future__ import annotations

from typing import Any

from dualarm.params import from_flat

from .slave import DualArmSlave

#: Nominal-model entries that the control law does not use.
UNUSED_ROBOT_PARAMETERS = tuple(f"{name}[{i}]" for name in ("q0", "qd0") for i in range(1, 5)) \
    + ("max_joint_speed",)

_INPUTS = (("q", "measured joint angle [rad]"), ("qd", "measured joint speed [rad/s]"),
           ("q_ref", "joint angle reference [rad]"), ("qd_ref", "joint speed reference [rad/s]"),
           ("qdd_ref", "joint acceleration reference [rad/s2]"))


class ControllerSlave(DualArmSlave):
    """Wraps a controller object with ``reset()``, ``step(t, h, q, qd, q_ref, qd_ref,
    qdd_ref) -> ControllerOutput(tau, s, c1, c2)``, ``get_state()`` and ``set_state()``.

    A subclass sets ``params_class`` and ``controller_class``.
    """

    params_class: type
    controller_class: type

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.register_parameters(self.params_class(), exclude=UNUSED_ROBOT_PARAMETERS)
        for name, description in _INPUTS:
            self.register_inputs(name, 4, description)
        self.register_outputs("tau", 4, "joint torque command, held over the step "
                              "(0 until the first doStep) [N m]")
        self.register_outputs("s", 4, "sliding variable s = lambda z1 + M z2 "
                              "(0 until the first doStep) [N m s]")
        self.register_outputs("c1", None, "gain c1 in force (c1_nominal until the first "
                              "doStep) [1/s]")
        self.register_outputs("c2", None, "gain c2 in force (c2_nominal until the first "
                              "doStep) [N m]")
        assert [a.size for a in self.outputs.values()] == [4, 4, 1, 1]   # advance's layout
        self.controller = None
        self.finish_setup()

    def build(self, flat: dict) -> None:
        params = from_flat(self.params_class, flat)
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
        # keep none of them: the buffer views can be passed as they are.
        i = self.inputs
        result = self.controller.step(t, h, i["q"], i["qd"], i["q_ref"], i["qd_ref"],
                                      i["qdd_ref"])
        out = self.output_buffer            # tau (4), s (4), c1, c2: the registration order
        out[0:4] = result.tau
        out[4:8] = result.s
        out[8] = result.c1
        out[9] = result.c2

    def object_state(self) -> Any:
        return self.controller.get_state()

    def set_object_state(self, state: Any) -> None:
        self.controller.set_state(state)
