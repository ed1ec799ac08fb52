"""The fixed-step co-simulation master on fmpy: any ``System`` of FMI 2.0 CS FMUs.

Clock (cosim.options): t_k from the integer k on the chosen clock, doStep(t_k, h_k); the default
``step-count`` is t_k = start + k h, never accumulated.

Algorithms (docs/design.md, "Sampling semantics"):
- gauss-seidel: instances step one after another in ``system.step_order``; each instance's inputs
  are set from the current outputs of its sources just before its own doStep, so an instance
  stepped later sees the outputs its sources published in this macro step.
- jacobi (libcosim's): every input is set from the outputs as of t_k, then every instance steps
  from t_k; a consumer therefore sees its sources one step late relative to Gauss-Seidel.

Initialization: parameters are set after instantiation; in initialization mode the inputs are set
from the sources' outputs (repeated once per instance so that a chain of direct feedthroughs
settles); row 0 holds the outputs after exitInitializationMode.

Recording: row k holds t_k and every output of every instance after the macro step that ends at
t_k. Every FMI failure, and any non-finite output, becomes a ``CosimError`` naming the instance,
the call, the time and the phase; the instances are freed and the rows computed so far are kept.
"""

from __future__ import annotations

import time as _time
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import CosimError
from .fmu_instance import FmuInstance, extract_fmu
from .options import check_run_options, time_grid
from .results import Result
from .system import System, check_system

__all__ = ["simulate"]


def simulate(system: System, stop_time: float, step_size: float,
             algorithm: str = "gauss-seidel", start_time: float = 0.0,
             clock: str = "step-count",
             progress: Callable[[float, float, float], None] | None = None) -> Result:
    """Run ``system`` from ``start_time`` for ``stop_time`` seconds in fixed steps.

    Returns a ``Result`` (rows 0..n, columns ``time`` then ``instance.variable``).
    ``clock`` is one of cosim.options.CLOCKS. Raises ``ConfigurationError`` for invalid options
    and ``CosimError`` on a failure, with the rows so far in ``error.result``. ``progress(fraction, t, wall_s)`` is
    called at every tenth of the run.
    """
    n_steps = check_run_options(stop_time, step_size, algorithm, clock, start_time)
    infos = check_system(system)
    times, steps = time_grid(start_time, step_size, n_steps, clock)

    # Column layout: each instance's outputs, in instance order.
    columns, offsets, n_cols = ["time"], {}, 0
    for inst in system.instances:
        outs = infos[inst.name].names("output")
        offsets[inst.name] = (n_cols, n_cols + len(outs))
        columns += [f"{inst.name}.{v}" for v in outs]
        n_cols += len(outs)
    index = {c: i - 1 for i, c in enumerate(columns) if i}
    current = np.zeros(n_cols)
    data = np.empty((n_steps + 1, n_cols + 1))
    slaves = {inst.name: FmuInstance(inst.name, infos[inst.name], dict(inst.parameters), current,
                                slice(*offsets[inst.name])) for inst in system.instances}
    for name, slave in slaves.items():
        conns = [c for c in system.connections if c.dst == name]
        if conns:
            slave.set_inputs_from([c.dst_var for c in conns],
                                  [index[f"{c.src}.{c.src_var}"] for c in conns])
    order = [slaves[n] for n in system.step_order]

    rows = 0
    wall0 = _time.perf_counter()
    t = times[0]
    try:
        for inst in system.instances:
            slaves[inst.name].instantiate(extract_fmu(Path(inst.fmu)), times[0], times[-1])
        for s in order:
            s.call("enterInitializationMode", t, s.fmu.enterInitializationMode,
                   phase="initialization")
            s.initialized = True
        for _ in order:
            for s in order:
                s.get_outputs(t, "enterInitializationMode", phase="initialization")
            for s in order:
                s.set_inputs(current, t, phase="initialization")
        for s in order:
            s.call("exitInitializationMode", t, s.fmu.exitInitializationMode,
                   phase="initialization")
        for s in order:
            s.get_outputs(t, "exitInitializationMode", phase="initialization")
        data[0, 0] = t
        data[0, 1:] = current
        rows = 1
        marks = {max(1, round(n_steps * j / 10)): j / 10 for j in range(1, 11)}
        gauss_seidel = algorithm == "gauss-seidel"
        for k in range(n_steps):
            t, h = times[k], steps[k]
            if gauss_seidel:
                for s in order:
                    s.set_inputs(current, t)
                    s.do_step(t, h)
                    s.get_outputs(t)
            else:
                for s in order:
                    s.set_inputs(current, t)
                for s in order:
                    s.do_step(t, h)
                for s in order:
                    s.get_outputs(t)
            data[k + 1, 0] = times[k + 1]
            data[k + 1, 1:] = current
            rows = k + 2
            if progress is not None and k + 1 in marks:
                progress(marks[k + 1], times[k + 1], _time.perf_counter() - wall0)
    except CosimError as err:
        err.result = Result(columns, data[:rows].copy(), status=str(err),
                            wall_time_s=_time.perf_counter() - wall0)
        raise
    finally:
        for s in slaves.values():
            s.free()
    return Result(columns, data, status="ok", wall_time_s=_time.perf_counter() - wall0)
