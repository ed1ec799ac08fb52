"""Test double that fails at a chosen time: mode 0 raises, 1 outputs NaN, 2 discards,
3 crashes (a null read: SIGSEGV), 4 aborts (SIGABRT), 5 leaves with os._exit(3), 6 hangs
(sleeps 60 s in doStep). ``delay`` [s] is slept in every doStep (a slow FMU, for signals)."""

import ctypes
import os
import time

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real


# pythonfmu 0.7 over-releases the module namespace on every instantiation and, when a callback
# raises, three more objects (class, instance, log list); the host then segfaults at exit or at
# the next garbage collection. Same workaround as fmu_sources/dualarm_fmi/slave.py, inline
# because a double bundles no package.
ctypes.pythonapi.Py_IncRef(ctypes.py_object(globals()))


def _before_raising(slave) -> None:
    for obj in (type(slave), slave, slave.log_queue):
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))


class DblFailer(Fmi2Slave):
    author = "cosim tests"
    description = "fails at fail_time"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.fail_time = 0.5
        self.mode = 0
        self.delay = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input, description="input [1]"))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    initial=Fmi2Initial.exact, description="time [s]"))
        self.register_variable(Real("fail_time", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable,
                                    description="time of the failure [s]"))
        self.register_variable(Integer("mode", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.tunable,
                                       description="0 raise, 1 NaN output, 2 discard, "
                                                   "3 segfault, 4 abort, 5 os._exit, 6 hang"))
        self.register_variable(Real("delay", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable,
                                    description="sleep in every doStep [s]"))

    def do_step(self, current_time, step_size):
        if self.delay > 0:
            time.sleep(self.delay)
        if current_time >= self.fail_time - 1e-12:
            if self.mode == 3:
                ctypes.string_at(0)
            if self.mode == 4:
                os.abort()
            if self.mode == 5:
                os._exit(3)
            if self.mode == 6:
                time.sleep(60.0)
            if self.mode == 0:
                _before_raising(self)
                raise RuntimeError(f"deliberate failure at {current_time:.3f}")
            if self.mode == 1:
                self.y = float("nan")
                return True
            return False
        self.y = current_time + step_size
        return True
