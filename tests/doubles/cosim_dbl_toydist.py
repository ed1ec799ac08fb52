"""Test double with the disturbance's interface: Case 2 adds 0.1 sin t on every joint."""

import math

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real

_OUT = dict(causality=Fmi2Causality.output, initial=Fmi2Initial.exact)


class DblToyDisturbance(Fmi2Slave):
    author = "cosim tests"
    description = "toy disturbance with the DisturbanceSource interface"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.tau_dist = [0.0] * 4
        self.load_mass = 0.5
        self.scenario = 1
        for i in range(4):
            self.register_variable(Real(f"tau_dist[{i + 1}]", description="torque [N m]",
                                        getter=lambda i=i: self.tau_dist[i], **_OUT))
        self.register_variable(Real("load_mass", description="load mass [kg]", **_OUT))
        self.register_variable(Integer("scenario", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed,
                                       description="case 1 or 2"))

    def do_step(self, current_time, step_size):
        t = current_time + step_size
        value = 0.1 * math.sin(t) if self.scenario == 2 else 0.0
        self.tau_dist = [value] * 4
        self.load_mass = 1.0 if (self.scenario == 2 and t >= 4.0) else 0.5
        return True
