"""Test double with the trajectory's interface: q_ref_i = a sin(t + i), analytic rates."""

import math

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real

_OUT = dict(causality=Fmi2Causality.output, initial=Fmi2Initial.exact)
_PAR = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable)


class DblToyReference(Fmi2Slave):
    author = "cosim tests"
    description = "toy reference with the TrajectoryGenerator interface"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.v = {n: [0.0] * 4 for n in ("q_ref", "qd_ref", "qdd_ref")}
        self.a = 0.1
        self.x0 = 0.0
        self.y0 = 0.6
        self.t_grasp = 2.0
        self.x_load_ref = 0.0
        self.y_load_ref = 0.0
        for name in self.v:
            for i in range(4):
                self.register_variable(Real(f"{name}[{i + 1}]", description=f"{name} [1]",
                                            getter=lambda n=name, i=i: self.v[n][i], **_OUT))
        self.register_variable(Real("x_load_ref", description="x [m]", **_OUT))
        self.register_variable(Real("y_load_ref", description="y [m]", **_OUT))
        for name in ("a", "x0", "y0", "t_grasp"):
            self.register_variable(Real(name, description=f"{name} [1]", **_PAR))
        self._evaluate(0.0)

    def exit_initialization_mode(self):
        self._evaluate(0.0)

    def _evaluate(self, t):
        for i in range(4):
            self.v["q_ref"][i] = self.a * math.sin(t + i)
            self.v["qd_ref"][i] = self.a * math.cos(t + i)
            self.v["qdd_ref"][i] = -self.a * math.sin(t + i)
        self.x_load_ref = self.x0 + 0.1 * math.cos(t)
        self.y_load_ref = self.y0 + 0.1 * math.sin(t)

    def do_step(self, current_time, step_size):
        self._evaluate(current_time + step_size)
        return True
