"""The monolithic closed-loop run: plant, reference, disturbance and controller in one process.

No FMI is involved. The sampling is exactly that of the co-simulation (docs/design.md):

- communication points t_k = k h from the integer k;
- the controller is evaluated at t_k from the plant state at t_k and the reference and
  disturbance values published at t_k; its torque is held over [t_k, t_k + h);
- the sources (reference, disturbance) are evaluated at the float ``t_(k-1) + h``, the time a
  source FMU computes for its outputs after ``doStep(t_(k-1), h)``;
- row k of every series holds the values after step k - 1 (row 0: the initial values), so
  ``tau`` row k is the torque applied over [t_(k-1), t_k), as the master records it.

With these rules the Gauss-Seidel co-simulation calls the same functions with the same floats in
the same order, and agrees with this run to the last bit.
"""

from __future__ import annotations

import dataclasses
import time as _time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import interface
from .bsmc import BsmcController
from .disturbance import DisturbanceSource
from .errors import DivergenceError, InputError, ParameterError
from .fnn_bsmc import FnnBsmcController
from .metrics import tracking_metrics
from .params import (BsmcParams, DisturbanceParams, FnnBsmcParams, RobotParams,
                     TrajectoryParams)
from .plant import RobotPlant
from .timing import step_count
from .trajectory import Reference

#: The controller choices, as the FMUs' interface names them.
CONTROLLERS = tuple(interface.CONTROLLERS)


@dataclass
class ClosedLoopResult:
    """Time series of a closed-loop run; N rows, one per communication point.

    Shapes: time (N,) [s]; q, qd, q_ref, qd_ref (N, 4) [rad, rad/s]; tau, s, tau_dist (N, 4)
    [N m, N m s, N m]; F (N, 4) [N]; slip_margin (N, 2) [N]; c1 (N,) [1/s]; c2 (N,) [N m];
    load_mass (N,) [kg]; load_position, load_position_ref (N, 2) [m].
    """

    time: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    tau: np.ndarray
    s: np.ndarray
    c1: np.ndarray
    c2: np.ndarray
    F: np.ndarray
    slip_margin: np.ndarray
    tau_dist: np.ndarray
    load_mass: np.ndarray
    load_position: np.ndarray
    load_position_ref: np.ndarray
    status: str = "ok"
    wall_time_s: float = 0.0
    metrics: dict = field(default_factory=dict)


def make_controller(controller: str, params=None):
    """Return a fresh BsmcController or FnnBsmcController ("bsmc" or "fnn-bsmc")."""
    if controller == "bsmc":
        return BsmcController(params if params is not None else BsmcParams())
    if controller == "fnn-bsmc":
        return FnnBsmcController(params if params is not None else FnnBsmcParams())
    raise ParameterError(f"controller={controller!r} is invalid: expected one of {CONTROLLERS}")


def simulate(controller: str = "fnn-bsmc", case: int = 2, stop_time: float = 8.0,
             step_size: float = 1e-3, *, robot: RobotParams | None = None,
             trajectory: TrajectoryParams | None = None,
             disturbance: DisturbanceParams | None = None, controller_params=None,
             n_substeps: int = 4,
             progress: Callable[[float], None] | None = None) -> ClosedLoopResult:
    """Run the closed loop from t = 0 to ``stop_time`` with communication step ``step_size``.

    Parameters
    ----------
    controller : "fnn-bsmc" or "bsmc".
    case : 1 or 2, the scenario (sets ``DisturbanceParams.scenario``).
    stop_time, step_size : [s]; a whole number of steps (``timing.step_count``, which raises
        TimingError otherwise).
    robot, trajectory, disturbance, controller_params : parameter sets (defaults: nominal).
    n_substeps : RK4 substeps of the plant per communication step.
    progress : called with the fraction done, about every 5 %.

    Returns
    -------
    ClosedLoopResult. A failure during the run (divergence, an input error) does not raise: the
    rows computed so far are kept and ``status`` names the component, the time and the reason.
    """
    n_steps = step_count(stop_time, step_size)
    case = interface.check_case(case)
    robot = robot if robot is not None else RobotParams()
    disturbance = dataclasses.replace(disturbance if disturbance is not None
                                      else DisturbanceParams(), scenario=case)
    plant = RobotPlant(robot, n_substeps=n_substeps)
    reference = Reference(trajectory if trajectory is not None else TrajectoryParams())
    source = DisturbanceSource(disturbance)
    ctrl = make_controller(controller, controller_params)

    n = n_steps + 1
    rec = {name: np.zeros((n, 4)) for name in
           ("q", "qd", "q_ref", "qd_ref", "tau", "s", "F", "tau_dist")}
    rec.update(c1=np.zeros(n), c2=np.zeros(n), load_mass=np.zeros(n),
               slip_margin=np.zeros((n, 2)), load_position=np.zeros((n, 2)),
               load_position_ref=np.zeros((n, 2)))
    time = np.arange(n) * step_size

    t_src = 0.0
    ref = reference.evaluate(t_src)
    tau_dist, load_mass = source.evaluate(t_src)
    plant.reset()
    plant.initialize(0.0, np.zeros(4), tau_dist, load_mass)

    def record(k, out):
        rec["q"][k], rec["qd"][k] = plant.q, plant.qd
        rec["F"][k], rec["slip_margin"][k] = plant.F, plant.slip_margin
        rec["load_position"][k] = plant.load_position
        rec["q_ref"][k], rec["qd_ref"][k] = ref.q_ref, ref.qd_ref
        rec["load_position_ref"][k] = (ref.x_load_ref, ref.y_load_ref)
        rec["tau_dist"][k], rec["load_mass"][k] = tau_dist, load_mass
        if out is not None:
            rec["tau"][k], rec["s"][k] = out.tau, out.s
            rec["c1"][k], rec["c2"][k] = out.c1, out.c2

    record(0, None)
    status, rows = "ok", n
    every = max(1, n_steps // 20)
    wall = _time.perf_counter()
    for k in range(n_steps):
        t = k * step_size
        component = "controller"
        try:
            out = ctrl.step(t, step_size, plant.q, plant.qd, ref.q_ref, ref.qd_ref,
                            ref.qdd_ref)
            component = "plant"
            plant.step(t, step_size, out.tau, tau_dist, load_mass)
            component = "reference"
            t_src = t + step_size
            ref = reference.evaluate(t_src)
            component = "disturbance"
            tau_dist, load_mass = source.evaluate(t_src)
        except (DivergenceError, InputError, ValueError) as exc:
            status = f"{component} failed at t={t:.6g} s: {exc}"
            rows = k + 1
            break
        record(k + 1, out)
        if progress is not None and (k + 1) % every == 0:
            progress((k + 1) / n_steps)
    wall = _time.perf_counter() - wall

    arrays = {name: value[:rows] for name, value in rec.items()}
    result = ClosedLoopResult(time=time[:rows], status=status, wall_time_s=wall, **arrays)
    result.metrics = tracking_metrics(result.time, result.q, result.q_ref, result.tau,
                                      result.slip_margin, t_grasp=robot.t_grasp)
    result.metrics.update(status=status, wall_time_s=wall,
                          real_time_factor=(float(result.time[-1]) / wall if wall > 0 else None))
    return result
