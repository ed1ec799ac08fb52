"""Test double: x += u h with the input held over the step; also publishes the u it used."""

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Real


class DblIntegrator(Fmi2Slave):
    author = "cosim tests"
    description = "forward-Euler integrator of its input"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.x = 0.0
        self.u_used = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    description="input [1]"))
        self.register_variable(Real("x", causality=Fmi2Causality.output,
                                    initial=Fmi2Initial.exact, description="integral [s]"))
        self.register_variable(Real("u_used", causality=Fmi2Causality.output,
                                    initial=Fmi2Initial.exact,
                                    description="input held over the last step [1]"))

    def do_step(self, current_time, step_size):
        self.u_used = self.u
        self.x = self.x + self.u * step_size
        return True
