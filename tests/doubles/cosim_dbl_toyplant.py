"""Test double with the plant's interface: four unit-inertia joints, qdd = tau + tau_dist - qd."""

import math

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real

_OUT = dict(causality=Fmi2Causality.output, initial=Fmi2Initial.exact)
_PAR = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable)


class DblToyPlant(Fmi2Slave):
    author = "cosim tests"
    description = "toy plant with the DualArmRobot interface"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.v = {n: [0.0] * k for n, k in (("tau", 4), ("tau_dist", 4), ("q", 4), ("qd", 4),
                                            ("qdd", 4), ("F", 4), ("slip_margin", 2),
                                            ("m", 4), ("q0", 4))}
        self.v["m"] = [1.0] * 4
        self.v["slip_margin"] = [1.0, 1.0]
        self.load_mass = 0.5
        self.t_grasp = 2.0
        self.x_load = 0.0
        self.y_load = 0.0
        for name, kind in (("tau", "in"), ("tau_dist", "in"), ("q", "out"), ("qd", "out"),
                           ("qdd", "out"), ("F", "out"), ("slip_margin", "out"), ("m", "par"),
                           ("q0", "par")):
            opts = {"in": dict(causality=Fmi2Causality.input), "out": _OUT, "par": _PAR}[kind]
            for i in range(len(self.v[name])):
                self.register_variable(Real(
                    f"{name}[{i + 1}]", description=f"{name} [1]", **opts,
                    getter=lambda n=name, i=i: self.v[n][i],
                    setter=lambda x, n=name, i=i: self.v[n].__setitem__(i, x)))
        self.register_variable(Real("load_mass", causality=Fmi2Causality.input,
                                    description="load mass [kg]"))
        self.register_variable(Real("x_load", description="x [m]", **_OUT))
        self.register_variable(Real("y_load", description="y [m]", **_OUT))
        self.register_variable(Real("t_grasp", description="grasp time [s]", **_PAR))

    def exit_initialization_mode(self):
        self.v["q"] = list(self.v["q0"])
        self._outputs()

    def _outputs(self):
        q = self.v["q"]
        self.x_load = math.cos(q[0]) - math.cos(q[2])
        self.y_load = math.sin(q[0]) + math.sin(q[2])

    def do_step(self, current_time, step_size):
        v = self.v
        for i in range(4):
            v["qdd"][i] = (v["tau"][i] + v["tau_dist"][i]) / v["m"][i] - v["qd"][i]
            v["qd"][i] += step_size * v["qdd"][i]
            v["q"][i] += step_size * v["qd"][i]
        self._outputs()
        return True
