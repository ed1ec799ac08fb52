"""DisturbanceSource.fmu: joint disturbances and the load-mass schedule (docs/model.md, the
disturbances).

A source: after doStep(t, h) it publishes T_d and the load mass at the float t + h, and after
initialization their values at the start time (docs/design.md, sampling semantics).
Variables: dualarm.interface.DISTURBANCE.
"""

from dualarm.disturbance import VALUES, DisturbanceSource as _Source
from dualarm.interface import DISTURBANCE
from dualarm_fmi import SourceSlave

# publish fills the output buffer from DisturbanceSource.values in one assignment: its order
# (VALUES) must be the interface's.
DISTURBANCE.check_layout(VALUES)


class DisturbanceSource(SourceSlave):
    """Scenario 1 (none) or 2 (sinusoids, steps, seeded noise, load-mass step) as f(t)."""

    definition = DISTURBANCE
    source_class = _Source

    def publish(self, t):
        self.output_buffer[:] = self.source.values(t)
