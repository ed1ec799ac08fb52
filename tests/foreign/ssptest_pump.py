"""A foreign test FMU (tests/test_ssp_reader.py): a pump controller reading a height in mm,
with an Integer alarm count and a Boolean 'full' in, a flow, a Boolean drain command and an
Integer mode out; parameters of all three types (set from an .ssv file in the tests)."""

from pythonfmu import (Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability,
                       Integer, Real)


class SsptestPump(Fmi2Slave):
    author = "cosim tests"
    description = "proportional pump controller"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.height_mm, self.alarm_count, self.is_full = 0.0, 0, False
        self.pump_flow, self.open_drain, self.pump_mode = 0.0, False, 0
        self.gain, self.target, self.max_alarms, self.reverse = 1.0, 500.0, 3, False
        inp, out, par = Fmi2Causality.input, Fmi2Causality.output, Fmi2Causality.parameter
        tunable, discrete = Fmi2Variability.tunable, Fmi2Variability.discrete
        exact = Fmi2Initial.exact
        self.register_variable(Real("height_mm", causality=inp))
        self.register_variable(Integer("alarm_count", causality=inp, variability=discrete))
        self.register_variable(Boolean("is_full", causality=inp, variability=discrete))
        self.register_variable(Real("pump_flow", causality=out, initial=exact))
        self.register_variable(Boolean("open_drain", causality=out, initial=exact,
                                       variability=discrete))
        self.register_variable(Integer("pump_mode", causality=out, initial=exact,
                                       variability=discrete))
        self.register_variable(Real("gain", causality=par, variability=tunable))
        self.register_variable(Real("target", causality=par, variability=tunable))
        self.register_variable(Integer("max_alarms", causality=par, variability=tunable))
        self.register_variable(Boolean("reverse", causality=par, variability=tunable))

    def do_step(self, current_time, step_size):
        error = self.target - self.height_mm
        flow = max(self.gain * error, 0.0)
        self.pump_flow = -flow if self.reverse else flow
        self.open_drain = self.is_full or error < 0.0
        self.pump_mode = 1 if self.alarm_count >= self.max_alarms else 0
        return True
