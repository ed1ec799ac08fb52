"""DisturbanceSource.fmu: joint disturbances and the load-mass schedule (MODEL.md section 6).

A source: after doStep(t, h) it publishes T_d and the load mass at the float t + h, and after
initialization their values at the start time (docs/design.md, sampling semantics).
"""

from dualarm.disturbance import DisturbanceSource as _Source
from dualarm.params import DisturbanceParams
from dualarm_fmi import keep_namespace
from dualarm_fmi.source import SourceSlave

keep_namespace(globals())   # pythonfmu 0.7 instantiation bug: see dualarm_fmi.slave


class DisturbanceSource(SourceSlave):
    """Scenario 1 (none) or 2 (sinusoids, steps, seeded noise, load-mass step) as f(t)."""

    description = ("Dual-arm robot scenarios: joint disturbance torques T_d and the load-mass "
                   "schedule (scenario 1: none; scenario 2: sinusoids, steps, mass step)")
    params_class = DisturbanceParams
    source_class = _Source

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.register_parameters(DisturbanceParams())
        self.register_outputs("tau_dist", 4, "joint disturbance torque T_d [N m]")
        self.register_outputs("load_mass", None, "load mass [kg]")
        self.finish_setup()

    def publish(self, t):
        tau_dist, load_mass = self.source.evaluate(t)
        self.outputs["tau_dist"][:] = tau_dist
        self.outputs["load_mass"][0] = load_mass
