"""A user's controller FMU (plain pythonfmu) that bundles its own package named ``dualarm``
(tests/foreign/own_dualarm/dualarm): tau = dualarm.sliding_mode.saturated(PD torque, 1e6).

With its own package the torques are dualarm.marker.TAU; with the host's ``dualarm`` (the
project's, which the host process imported first) they would be the PD torques."""

import ctypes

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Real

import dualarm
from dualarm.sliding_mode import saturated

# pythonfmu 0.7 over-releases the module namespace on every instantiation (as the test
# doubles in tests/doubles say); keep it alive.
ctypes.pythonapi.Py_IncRef(ctypes.py_object(globals()))


class OwnDualarmController(Fmi2Slave):
    author = "cosim tests"
    description = "PD torque through the user's own dualarm.sliding_mode.saturated"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.own_copy = 1.0 if getattr(dualarm, "OWN_COPY", False) else 0.0
        for name in ("q", "qd", "q_ref", "qd_ref", "qdd_ref", "tau"):
            setattr(self, name, [0.0] * 4)
        for name in ("q", "qd", "q_ref", "qd_ref", "qdd_ref"):
            for i in range(4):
                self.register_variable(Real(
                    f"{name}[{i + 1}]", causality=Fmi2Causality.input, description=f"{name}",
                    getter=lambda n=name, i=i: getattr(self, n)[i],
                    setter=lambda v, n=name, i=i: getattr(self, n).__setitem__(i, v)))
        for i in range(4):
            self.register_variable(Real(
                f"tau[{i + 1}]", causality=Fmi2Causality.output, initial=Fmi2Initial.exact,
                description="joint torque [N m]", getter=lambda i=i: self.tau[i]))
        self.register_variable(Real("own_copy", causality=Fmi2Causality.output,
                                    initial=Fmi2Initial.exact,
                                    description="1 when the module imported its own dualarm"))

    def do_step(self, current_time, step_size):
        pd = [self.qdd_ref[i] + 100.0 * (self.q_ref[i] - self.q[i])
              + 20.0 * (self.qd_ref[i] - self.qd[i]) for i in range(4)]
        self.tau = saturated(pd, 1e6)
        return True
