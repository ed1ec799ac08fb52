"""Test double: publishes after doStep(t, h) the float t + h it computes (a source FMU)."""

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class DblClock(Fmi2Slave):
    author = "cosim tests"
    description = "source publishing its own time"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 0.0
        self.gain = 1.0
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    initial=Fmi2Initial.exact,
                                    description="gain * time at the end of the step [s]"))
        self.register_variable(Real("gain", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable,
                                    description="scale [1]"))

    def exit_initialization_mode(self):
        self.y = 0.0

    def do_step(self, current_time, step_size):
        self.y = self.gain * (current_time + step_size)
        return True
