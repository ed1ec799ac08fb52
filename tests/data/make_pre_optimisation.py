"""Regenerate ``pre_optimisation.npz``: results of the code *before* the speed work (issue 6).

    python tests/data/make_pre_optimisation.py

Run once, at commit b829a41 (the last commit before the optimisation), and committed with its
output. ``tests/test_pre_optimisation.py`` compares today's code against these numbers; do not
regenerate them after changing the math, or the pin no longer pins anything.

Contents (all float64):
- ``plant_*``: 50 open-loop plant steps (h = 1 ms, 4 substeps) from a carry state with a fixed
  torque sequence, Case 2's 1 kg load, grasped: q, qd, qdd, F after each step, shape (50, 4).
- ``fnn_*`` / ``bsmc_*``: 200 controller steps fed with a fixed input sequence (no plant in the
  loop): tau, s (200, 4) and c1, c2 (200,).
- ``loop_tanh_q``: q (8001, 4) of the monolithic Case 2 FNN-BSMC run, 8 s at 1 ms, with the tanh
  boundary layer (switching="tanh", boundary_layer=0.01): a loop without the sign switch, in
  which a round-off difference stays at round-off.
- ``loop_sign_*``: the default (sign) Case 2 run of both controllers: max |e| per joint on
  [2, 8) s and the peak |tau|; and the same metrics with joint 1's q0 moved by one ulp, which shows
  how far round-off alone moves them (the sliding-mode loop amplifies the last bit).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from dualarm.bsmc import BsmcController
from dualarm.closed_loop import simulate
from dualarm.fnn_bsmc import FnnBsmcController
from dualarm.params import BsmcParams, FnnBsmcParams, RobotParams
from dualarm.plant import RobotPlant

HERE = Path(__file__).resolve().parent


def plant_inputs():
    """The carry state and the torque sequence of the plant pin."""
    p = RobotParams()
    q = np.array(p.q0) + np.array([0.05, -0.04, 0.03, 0.02])
    qd = np.array([0.3, -0.2, 0.25, -0.15])
    k = np.arange(50)[:, None]
    tau = np.array([2.0, 1.0, -1.5, 0.5]) + 0.5 * np.sin(0.3 * k + np.arange(4))
    tau_dist = 0.2 * np.cos(0.2 * k + np.arange(4))
    return p, q, qd, tau, tau_dist


def controller_inputs():
    """(t, q, qd, q_ref, qd_ref, qdd_ref) sequences of the controller pins, 200 steps."""
    p = RobotParams()
    t = 1.9 + 1e-3 * np.arange(200)                   # crosses the grasp time t_g = 2 s
    w = np.arange(4)
    q_ref = np.array(p.q0) + 0.2 * np.sin(0.5 * t[:, None] + w)
    qd_ref = 0.1 * np.cos(0.5 * t[:, None] + w)
    qdd_ref = -0.05 * np.sin(0.5 * t[:, None] + w)
    q = q_ref + 0.01 * np.sin(7.0 * t[:, None] + 2 * w)
    qd = qd_ref + 0.05 * np.cos(5.0 * t[:, None] - w)
    return t, q, qd, q_ref, qd_ref, qdd_ref


def run_plant():
    p, q, qd, tau, tau_dist = plant_inputs()
    plant = RobotPlant(p, n_substeps=4)
    plant.set_state({"q": q, "qd": qd, "qdd": np.zeros(4), "F": np.zeros(4),
                     "slip_margin": np.zeros(2), "t": 2.5})
    out = {k: np.zeros((50, 4)) for k in ("q", "qd", "qdd", "F")}
    for k in range(50):
        plant.step(2.5 + k * 1e-3, 1e-3, tau[k], tau_dist[k], 1.0)
        out["q"][k], out["qd"][k], out["qdd"][k], out["F"][k] = (
            plant.q, plant.qd, plant.qdd, plant.F)
    return out


def run_controller(ctrl):
    t, q, qd, q_ref, qd_ref, qdd_ref = controller_inputs()
    ctrl.reset()
    out = {"tau": np.zeros((200, 4)), "s": np.zeros((200, 4)), "c1": np.zeros(200),
           "c2": np.zeros(200)}
    for k in range(200):
        r = ctrl.step(float(t[k]), 1e-3, q[k], qd[k], q_ref[k], qd_ref[k], qdd_ref[k])
        out["tau"][k], out["s"][k], out["c1"][k], out["c2"][k] = r.tau, r.s, r.c1, r.c2
    return out


def sign_metrics(controller, robot=None):
    r = simulate(controller, case=2, robot=robot)
    carry = r.time >= 2.0
    e = np.abs(r.q - r.q_ref)[carry].max(axis=0)
    return np.concatenate([e, [np.abs(r.tau).max()]])


def main() -> None:
    data = {}
    for k, v in run_plant().items():
        data[f"plant_{k}"] = v
    for name, ctrl in (("fnn", FnnBsmcController(FnnBsmcParams())),
                       ("bsmc", BsmcController(BsmcParams()))):
        for k, v in run_controller(ctrl).items():
            data[f"{name}_{k}"] = v
    tanh = dataclasses.replace(FnnBsmcParams(), switching="tanh", boundary_layer=0.01)
    data["loop_tanh_q"] = simulate("fnn-bsmc", case=2, controller_params=tanh).q
    base = RobotParams()
    q0 = list(base.q0)
    q0[0] = math.nextafter(q0[0], math.inf)
    nudged = dataclasses.replace(base, q0=tuple(q0))
    for controller in ("fnn-bsmc", "bsmc"):
        key = controller.replace("-", "_")
        data[f"loop_sign_{key}"] = sign_metrics(controller)
        data[f"loop_sign_{key}_ulp"] = sign_metrics(controller, nudged)
    np.savez_compressed(HERE / "pre_optimisation.npz", **data)
    for k, v in data.items():
        if k.startswith("loop_sign"):
            print(k, np.array2string(v, precision=5))


if __name__ == "__main__":
    main()
