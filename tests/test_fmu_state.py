"""The built FMUs through fmpy, second part: instance independence, reset, FMU state, the
pythonfmu 0.7 reference-count workarounds, a start time other than zero, and libcosim.

"Bit for bit" means exact float equality, as in test_fmus.py: the sliding-mode loop amplifies
any last-bit difference (docs/fmi_notes.md §1).
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmu_instance import (H, FmuInstance as Instance, controller_inputs,  # noqa: E402
                          controller_run, need as _need, open_loop_plant_run)

from dualarm.params import TrajectoryParams  # noqa: E402

V4 = lambda name: [f"{name}[{i}]" for i in range(1, 5)]  # noqa: E731
REPO = Path(__file__).resolve().parents[1]


# --- independence, reset, FMU state -------------------------------------------------------


def test_two_plant_instances_are_independent(unzipped, fmu_paths):
    _need(fmu_paths, "DualArmRobot")
    runs = {}
    for m1 in (1.0, 1.3):
        inst = Instance(unzipped, "DualArmRobot", f"alone{m1}")
        inst.initialize({"m[1]": m1, "t_grasp": 0.05})
        runs[m1] = open_loop_plant_run(inst, 200)
        inst.free()
    assert runs[1.0] != runs[1.3]
    a = Instance(unzipped, "DualArmRobot", "a")
    b = Instance(unzipped, "DualArmRobot", "b")
    a.initialize({"m[1]": 1.0, "t_grasp": 0.05})
    b.initialize({"m[1]": 1.3, "t_grasp": 0.05})
    rows = {1.0: [a.outputs()], 1.3: [b.outputs()]}
    for k in range(200):   # interleaved: any shared state would show
        t = k * H
        for inst, m1 in ((a, 1.0), (b, 1.3)):
            inst.set({f"tau[{j + 1}]": 0.4 * math.sin(3.0 * t + j) for j in range(4)})
            inst.slave.doStep(t, H)
            rows[m1].append(inst.outputs())
    assert rows == runs
    a.free()
    b.free()


def test_two_fnn_controller_instances_are_independent(unzipped, fmu_paths):
    _need(fmu_paths, "FnnBsmcController")
    runs = {}
    for gamma in (100.0, 300.0):
        inst = Instance(unzipped, "FnnBsmcController")
        inst.initialize({"gamma": gamma})
        runs[gamma] = controller_run(inst, 200)
        inst.free()
    assert runs[100.0] != runs[300.0]
    a = Instance(unzipped, "FnnBsmcController", "a")
    b = Instance(unzipped, "FnnBsmcController", "b")
    a.initialize({"gamma": 100.0})
    b.initialize({"gamma": 300.0})
    rows = {100.0: [], 300.0: []}
    for k in range(200):
        t = k * H
        for inst, gamma in ((a, 100.0), (b, 300.0)):
            inst.set(controller_inputs(t))
            inst.slave.doStep(t, H)
            rows[gamma].append(inst.outputs())
    assert rows == runs
    a.free()
    b.free()


@pytest.mark.parametrize("name", ["DualArmRobot", "FnnBsmcController"])
def test_reset_and_reinitialize_reproduce(unzipped, fmu_paths, name):
    _need(fmu_paths, name)
    run = open_loop_plant_run if name == "DualArmRobot" else controller_run
    params = {"m[2]": 1.1, "t_grasp": 0.05} if name == "DualArmRobot" else {"eta": 2.5}
    inst = Instance(unzipped, name)
    inst.initialize(params)
    first = run(inst, 200)
    inst.slave.reset()
    inst.initialize(params)
    assert run(inst, 200) == first
    inst.free()


class ClosedLoop:
    """Plant + FNN-BSMC + trajectory + disturbance (case 2), Gauss-Seidel as in design.md:
    controller, then plant, then the sources, at t_k = k h."""

    CONNECTIONS = (("trajectory", "controller", ("q_ref", "qd_ref", "qdd_ref")),
                   ("plant", "controller", ("q", "qd")),
                   ("controller", "plant", ("tau",)),
                   ("disturbance", "plant", ("tau_dist", "load_mass")))
    ORDER = ("controller", "plant", "trajectory", "disturbance")

    def __init__(self, unzipped):
        self.fmus = {"plant": Instance(unzipped, "DualArmRobot", "plant"),
                     "controller": Instance(unzipped, "FnnBsmcController", "controller"),
                     "trajectory": Instance(unzipped, "TrajectoryGenerator", "trajectory"),
                     "disturbance": Instance(unzipped, "DisturbanceSource", "disturbance")}
        for inst in self.fmus.values():
            inst.initialize()

    def _inputs_of(self, target):
        for source, dest, names in self.CONNECTIONS:
            if dest == target:
                src = self.fmus[source]
                for n in names:
                    variables = [n] if n == "load_mass" else V4(n)
                    values = src.get(variables)
                    self.fmus[dest].set(dict(zip(variables, values)))

    def run(self, k_start, k_stop):
        for k in range(k_start, k_stop):
            for name in self.ORDER:
                self._inputs_of(name)
                self.fmus[name].slave.doStep(k * H, H)

    def snapshot(self):
        return {name: inst.outputs() for name, inst in self.fmus.items()}

    def free(self):
        for inst in self.fmus.values():
            inst.free()


def test_fmu_state_get_set_and_serialize_reproduce(unzipped, fmu_paths):
    """Save at t = 3 s (after the grasp: load forces and adapted weights matter), run to 5 s,
    restore, re-run to 5 s: identical to the last bit, via get/set and via (de)serialise."""
    _need(fmu_paths, "DualArmRobot", "FnnBsmcController", "TrajectoryGenerator",
          "DisturbanceSource")
    k3, k5 = round(3.0 / H), round(5.0 / H)
    loop = ClosedLoop(unzipped)
    loop.run(0, k3)
    states = {n: inst.slave.getFMUstate() for n, inst in loop.fmus.items()}
    blobs = {n: inst.slave.serializeFMUstate(states[n]) for n, inst in loop.fmus.items()}
    at_3 = loop.snapshot()
    loop.run(k3, k5)
    at_5 = loop.snapshot()
    assert at_5 != at_3

    for n, inst in loop.fmus.items():
        inst.slave.setFMUstate(states[n])
    assert loop.snapshot() == at_3
    loop.run(k3, k5)
    assert loop.snapshot() == at_5

    # Deserialise into fresh, uninitialised instances: the bytes carry everything.
    fresh = ClosedLoop.__new__(ClosedLoop)
    fresh.fmus = {n: Instance(unzipped, i.slave.modelIdentifier, n)
                  for n, i in loop.fmus.items()}
    for n, inst in fresh.fmus.items():
        inst.slave.setFMUstate(inst.slave.deSerializeFMUstate(blobs[n]))
    assert fresh.snapshot() == at_3
    fresh.run(k3, k5)
    assert fresh.snapshot() == at_5
    for n, inst in loop.fmus.items():
        inst.slave.freeFMUstate(states[n])
    loop.free()
    fresh.free()


def test_state_of_another_model_is_rejected(unzipped, fmu_paths):
    _need(fmu_paths, "DualArmRobot", "TrajectoryGenerator")
    plant = Instance(unzipped, "DualArmRobot")
    plant.initialize()
    blob = plant.slave.serializeFMUstate(plant.slave.getFMUstate())
    traj = Instance(unzipped, "TrajectoryGenerator")
    with pytest.raises(FMICallException):
        traj.slave.setFMUstate(traj.slave.deSerializeFMUstate(blob))
    assert "DualArmRobot" in traj.log
    plant.free()
    traj.slave.freeInstance()


# --- pythonfmu 0.7 reference-count bugs (worked around in dualarm_fmi.slave) ---------------


def test_many_instantiations_and_failures_in_one_process(unzipped, fmu_paths):
    """Each fmi2Instantiate over-releases the wrapper module's namespace and each failed call
    over-releases the instance: without the workarounds this segfaults within a few rounds."""
    import gc

    _need(fmu_paths, "BsmcController")
    for k in range(25):
        inst = Instance(unzipped, "BsmcController")
        inst.initialize()
        inst.slave.doStep(0.0, H)
        if k % 2:
            with pytest.raises(FMICallException):
                inst.slave.doStep(0.5, H)
            inst.slave.freeInstance()
        else:
            inst.free()
        gc.collect()


def test_start_time_other_than_zero(unzipped, fmu_paths):
    """t0 comes from setupExperiment: outputs at t0, first doStep expected at t0."""
    _need(fmu_paths, "TrajectoryGenerator")
    from dualarm.trajectory import Reference

    inst = Instance(unzipped, "TrajectoryGenerator")
    inst.initialize(t0=1.25)
    assert inst.get(V4("q_ref")) == Reference(TrajectoryParams()).evaluate(1.25).q_ref.tolist()
    with pytest.raises(FMICallException):
        inst.slave.doStep(0.0, H)
    assert "1.25" in inst.log
    inst.slave.freeInstance()


def test_closed_loop_runs_in_libcosim(fmu_paths):
    """libcosim (an independent FMI engine, Jacobi on its integer-nanosecond clock) runs the
    four FMUs of case 2 for 0.5 s; its communication points pass the FMUs' check."""
    libcosim = pytest.importorskip("libcosimpy.CosimExecution")
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    _need(fmu_paths, "DualArmRobot", "FnnBsmcController", "TrajectoryGenerator",
          "DisturbanceSource")
    log_output_level(CosimLogLevel.WARNING)
    execution = libcosim.CosimExecution.from_step_size(step_size=int(1e6))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    names = {"plant": "DualArmRobot", "controller": "FnnBsmcController",
             "trajectory": "TrajectoryGenerator", "disturbance": "DisturbanceSource"}
    index = {i: execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu_paths[n]),
                                                          instance_name=i))
             for i, n in names.items()}
    refs = {i: {v.name.decode(): v.reference for v in execution.slave_variables(index[i])}
            for i in names}
    for source, dest, variables in ClosedLoop.CONNECTIONS:
        for n in variables:
            for v in ([n] if n == "load_mass" else V4(n)):
                execution.connect_real_variables(index[source], refs[source][v], index[dest],
                                                 refs[dest][v])
    assert execution.simulate_until(target_time=int(0.5e9))
    q = observer.last_real_values(index["plant"], [refs["plant"][v] for v in V4("q")])
    q_ref = observer.last_real_values(index["trajectory"],
                                      [refs["trajectory"][v] for v in V4("q_ref")])
    assert max(abs(a - b) for a, b in zip(q, q_ref)) < 0.05   # converged from 0.1 rad offsets
