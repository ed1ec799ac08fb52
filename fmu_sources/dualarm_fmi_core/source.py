"""The hooks of the source FMUs TrajectoryGenerator and DisturbanceSource, for both FMI versions.

A source's outputs are a pure function of t (docs/design.md, sampling semantics): after
initialization it publishes its values at the start time, after ``doStep(t, h)`` its values at
the float ``t + h`` (the time the FMU computes itself, which the monolithic run uses too). The
wrapped object is rebuilt only when the parameters change, so that a reset or a second
initialization with the same parameters keeps the object (its constructor may be costly: the
Reference checks its whole path).
"""

from __future__ import annotations

from dualarm.params import from_flat



class SourceCore:
    """The ``SlaveCore`` hooks of a slave that wraps ``source_class(params)`` (an object with
    ``.params``) as ``self.source``.

    Each glue's ``SourceSlave`` puts it before its ``DualArmSlave``; a wrapper sets
    ``definition`` and ``source_class`` and implements :meth:`publish`.
    """

    source_class: type
    source = None

    def build(self, flat: dict) -> None:
        params = from_flat(self.definition.parameters, flat)
        if self.source is None or self.source.params != params:
            self.source = self.source_class(params)

    def start(self, t0: float) -> None:
        self.publish(t0)

    def advance(self, t: float, h: float) -> None:
        self.publish(t + h)

    def publish(self, t: float) -> None:  # pragma: no cover - abstract
        """Write the source's values at time t [s] into the outputs."""
        raise NotImplementedError
