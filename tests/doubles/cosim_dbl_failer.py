"""Test double that fails at a chosen time: mode 0 raises, 1 outputs NaN, 2 discards."""

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real


class DblFailer(Fmi2Slave):
    author = "cosim tests"
    description = "fails at fail_time"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.fail_time = 0.5
        self.mode = 0
        self.register_variable(Real("u", causality=Fmi2Causality.input, description="input [1]"))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    initial=Fmi2Initial.exact, description="time [s]"))
        self.register_variable(Real("fail_time", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable,
                                    description="time of the failure [s]"))
        self.register_variable(Integer("mode", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.tunable,
                                       description="0 raise, 1 NaN output, 2 discard"))

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_time - 1e-12:
            if self.mode == 0:
                raise RuntimeError(f"deliberate failure at {current_time:.3f}")
            if self.mode == 1:
                self.y = float("nan")
                return True
            return False
        self.y = current_time + step_size
        return True
