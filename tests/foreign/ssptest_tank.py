"""A foreign test FMU (tests/test_ssp_reader.py): a water tank, with names, types and
parameters unlike the dual-arm FMUs'. Level [m] by forward Euler; an Integer mode halves the
inflow, a Boolean opens the drain; it counts overflows (Integer) and says when it is full
(Boolean)."""

from pythonfmu import (Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability,
                       Integer, Real)


class SsptestTank(Fmi2Slave):
    author = "cosim tests"
    description = "water tank with a drain"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.inflow, self.drain_open, self.mode = 0.0, False, 0
        self.level, self.overflows, self.full = 0.0, 0, False
        self.area, self.level0, self.capacity, self.leak = 2.0, 0.1, 1.0, 0.05
        inp, out, par = Fmi2Causality.input, Fmi2Causality.output, Fmi2Causality.parameter
        tunable, discrete = Fmi2Variability.tunable, Fmi2Variability.discrete
        exact = Fmi2Initial.exact
        self.register_variable(Real("inflow", causality=inp, description="[m3/s]"))
        self.register_variable(Boolean("drain_open", causality=inp, variability=discrete))
        self.register_variable(Integer("mode", causality=inp, variability=discrete))
        self.register_variable(Real("level", causality=out, initial=exact))
        self.register_variable(Integer("overflows", causality=out, initial=exact,
                                       variability=discrete))
        self.register_variable(Boolean("full", causality=out, initial=exact,
                                       variability=discrete))
        for name in ("area", "level0", "capacity", "leak"):
            self.register_variable(Real(name, causality=par, variability=tunable))

    def exit_initialization_mode(self):
        self.level = self.level0

    def do_step(self, current_time, step_size):
        inflow = self.inflow if self.mode == 0 else 0.5 * self.inflow
        drain = self.leak * self.level if self.drain_open else 0.0
        self.level = self.level + step_size * (inflow - drain) / self.area
        if self.level > self.capacity:
            self.level = self.capacity
            self.overflows += 1
        self.full = self.level >= self.capacity
        return True
