"""Test double: a PD controller with the controller interface (tau from the inputs at t_k)."""

import ctypes

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


# pythonfmu 0.7 over-releases the module namespace on every instantiation and, when a callback
# raises, three more objects (class, instance, log list); the host then segfaults at exit or at
# the next garbage collection. Same workaround as fmu_sources/dualarm_fmi/slave.py, inline
# because a double bundles no package.
ctypes.pythonapi.Py_IncRef(ctypes.py_object(globals()))


def _before_raising(slave) -> None:
    for obj in (type(slave), slave, slave.log_queue):
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))


class DblPdController(Fmi2Slave):
    author = "cosim tests"
    description = "tau = qdd_ref + kp (q_ref - q) + kd (qd_ref - qd), per joint"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.kp = 100.0
        self.kd = 20.0
        self.fail_time = 1e9
        for name in ("q", "qd", "q_ref", "qd_ref", "qdd_ref", "tau"):
            setattr(self, name, [0.0] * 4)
        for name in ("q", "qd", "q_ref", "qd_ref", "qdd_ref"):
            for i in range(4):
                self.register_variable(Real(
                    f"{name}[{i + 1}]", causality=Fmi2Causality.input, description=f"{name} [1]",
                    getter=lambda n=name, i=i: getattr(self, n)[i],
                    setter=lambda v, n=name, i=i: getattr(self, n).__setitem__(i, v)))
        for i in range(4):
            self.register_variable(Real(
                f"tau[{i + 1}]", causality=Fmi2Causality.output, initial=Fmi2Initial.exact,
                description="joint torque [N m]", getter=lambda i=i: self.tau[i]))
        for name in ("kp", "kd", "fail_time"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable,
                                        description=f"{name} gain"))

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_time - 1e-12:
            _before_raising(self)
            raise RuntimeError(f"deliberate failure of the PD double at t={current_time:.3f}")
        self.tau = [self.qdd_ref[i] + self.kp * (self.q_ref[i] - self.q[i])
                    + self.kd * (self.qd_ref[i] - self.qd[i]) for i in range(4)]
        return True
