"""Benchmark of the math package (not a test): prints wall times, asserts nothing.

    python benchmarks/bench_closed_loop.py [--stop-time 8] [--step-size 1e-3]

Prints the per-call cost of the plant derivative (forward dynamics, before and after the grasp),
of one plant step, of one step of each controller, and the wall time and real-time factor of the
monolithic Case 2 run for both controllers.
"""

from __future__ import annotations

import argparse
import timeit

import numpy as np

from dualarm.bsmc import BsmcController
from dualarm.closed_loop import simulate
from dualarm.dynamics import forward_dynamics
from dualarm.fnn_bsmc import FnnBsmcController
from dualarm.params import BsmcParams, FnnBsmcParams, RobotParams
from dualarm.plant import RobotPlant


def per_call_us(fn, number: int = 2000) -> float:
    """Best of 5 repeats, in microseconds per call."""
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=8.0)
    parser.add_argument("--step-size", type=float, default=1e-3)
    args = parser.parse_args()

    p = RobotParams()
    rng = np.random.default_rng(0)
    q = np.array(p.q0) + 0.1 * rng.standard_normal(4)
    qd = 0.5 * rng.standard_normal(4)
    tau = rng.standard_normal(4)
    zero = np.zeros(4)
    guess = forward_dynamics(q, qd, tau, zero, 0.5, True, p)[0]
    print(f"forward_dynamics, free        : {per_call_us(lambda: forward_dynamics(q, qd, tau, zero, 0.5, False, p)):8.1f} us/call")
    print(f"forward_dynamics, grasped     : {per_call_us(lambda: forward_dynamics(q, qd, tau, zero, 0.5, True, p, guess)):8.1f} us/call")
    plant = RobotPlant(p, n_substeps=4)
    plant.reset()
    plant.initialize(0.0, zero, zero, 0.5)
    state = plant.get_state()

    def plant_step():
        plant.set_state(state)
        plant.step(2.5, args.step_size, tau, zero, 0.5)
    print(f"RobotPlant.step (4 substeps)  : {per_call_us(plant_step, 500):8.1f} us/call (grasped)")
    q_ref, qd_ref, qdd_ref = q + 0.01, qd, zero
    for name, ctrl in (("BsmcController.step", BsmcController(BsmcParams())),
                       ("FnnBsmcController.step", FnnBsmcController(FnnBsmcParams()))):
        ctrl.reset()
        us = per_call_us(lambda: ctrl.step(2.5, args.step_size, q, qd, q_ref, qd_ref, qdd_ref))
        print(f"{name:30s}: {us:8.1f} us/call")
    for controller in ("fnn-bsmc", "bsmc"):
        result = simulate(controller, case=2, stop_time=args.stop_time, step_size=args.step_size)
        print(f"monolithic Case 2 {controller:8s} {args.stop_time:g} s at h={args.step_size:g} s: "
              f"{result.wall_time_s:6.2f} s wall, real-time factor "
              f"{result.metrics['real_time_factor']:.2f} ({result.status})")


if __name__ == "__main__":
    main()
