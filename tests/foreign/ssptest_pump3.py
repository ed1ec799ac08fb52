"""ssptest_pump.py as an FMI 3.0 FMU (pythonfmu3): the same pump controller, Float64, Int32
and Boolean variables, for a system that mixes FMI 2.0 and 3.0 (tests/test_ssp_reader.py)."""

from pythonfmu3 import (Boolean, Fmi3Causality, Fmi3Initial, Fmi3Slave, Fmi3Variability,
                        Float64, Int32)


class SsptestPump3(Fmi3Slave):
    author = "cosim tests"
    description = "proportional pump controller (FMI 3.0)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.height_mm, self.alarm_count, self.is_full = 0.0, 0, False
        self.pump_flow, self.open_drain, self.pump_mode = 0.0, False, 0
        self.gain, self.target, self.max_alarms, self.reverse = 1.0, 500.0, 3, False
        inp, out, par = Fmi3Causality.input, Fmi3Causality.output, Fmi3Causality.parameter
        tunable, discrete = Fmi3Variability.tunable, Fmi3Variability.discrete
        exact = Fmi3Initial.exact
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Float64("height_mm", causality=inp, start=0.0))
        self.register_variable(Int32("alarm_count", causality=inp, variability=discrete,
                                     start=0))
        self.register_variable(Boolean("is_full", causality=inp, variability=discrete,
                                       start=False))
        self.register_variable(Float64("pump_flow", causality=out, initial=exact, start=0.0))
        self.register_variable(Boolean("open_drain", causality=out, variability=discrete,
                                       initial=exact, start=False))
        self.register_variable(Int32("pump_mode", causality=out, variability=discrete,
                                     initial=exact, start=0))
        self.register_variable(Float64("gain", causality=par, variability=tunable, start=1.0))
        self.register_variable(Float64("target", causality=par, variability=tunable,
                                       start=500.0))
        self.register_variable(Int32("max_alarms", causality=par, variability=tunable,
                                     start=3))
        self.register_variable(Boolean("reverse", causality=par, variability=tunable,
                                       start=False))

    def do_step(self, current_time, step_size):
        error = self.target - self.height_mm
        flow = max(self.gain * error, 0.0)
        self.pump_flow = -flow if self.reverse else flow
        self.open_drain = self.is_full or error < 0.0
        self.pump_mode = 1 if self.alarm_count >= self.max_alarms else 0
        self.time = current_time + step_size
        return True
