"""Test double that raises inside doStep at fail_time, with the dualarm_fmi workarounds of
pythonfmu 0.7's reference-count bugs (see fmu_sources/dualarm_fmi/slave.py): without them a
failed call over-releases three objects and the host segfaults later (at exit or the next
garbage collection), which would hide what the master does with the failure."""

import ctypes

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real

ctypes.pythonapi.Py_IncRef(ctypes.py_object(globals()))   # instantiation over-release


class DblRaiser(Fmi2Slave):
    author = "cosim tests"
    description = "raises inside doStep at fail_time"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.fail_time = 0.5
        self.register_variable(Real("u", causality=Fmi2Causality.input, description="input [1]"))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    initial=Fmi2Initial.exact, description="time [s]"))
        self.register_variable(Real("fail_time", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable,
                                    description="time of the failure [s]"))

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_time - 1e-12:
            for obj in (type(self), self, self.log_queue):   # error-path over-release
                ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
            raise RuntimeError(f"deliberate failure at {current_time:.3f}")
        self.y = current_time + step_size
        return True
