"""The FMUs' interface, defined once: file and instance names, inputs and outputs, parameters.

Every other place reads it: the FMU wrappers register their variables from it (and fill their
output buffers in the order it owns), build_fmus.py builds the FMUs it lists, cosim's dual-arm
system wires the instances by these names, the results, metrics and plots find their columns
through it, and the tests check the built model descriptions against it. The contract in words
is docs/interface.md.

Vocabulary
----------
``Port(name, size, description, unit, start)``: one input or output. ``size`` None is a scalar
FMI variable ``name``; ``size`` n is the n structured FMI 2.0 variables ``name[1]`` ...
``name[n]`` (an array of dimension n in FMI 3.0). Units are separate from the description; in
FMI 2.0 (which has no unit attribute in pythonfmu) the description carries them as
``"joint angle [rad]"``.

``FmuDefinition``: one FMU. ``outputs`` are in output order: the order of the FMU's output
variables, of its flat output buffer, and of its result columns. ``parameters`` names the
parameter set (a dataclass of ``dualarm.params``) whose flat variables are the FMU's
parameters, ``exclude`` the flat names left out, ``extra`` the parameters outside that set.

This module imports nothing but the standard library and ``dualarm.params``, so any layer may
read it.
"""

from __future__ import annotations

from typing import NamedTuple

from .errors import ParameterError
from .params import (BsmcParams, DisturbanceParams, FnnBsmcParams, RobotParams,
                     TrajectoryParams)


class InterfaceError(ValueError):
    """A component's values do not match the layout this module defines."""


class Port(NamedTuple):
    """One input or output: ``size`` None for a scalar, n for ``name[1..n]``.

    ``feedthrough`` False declares an output that does not depend on the FMU's inputs at the
    same instant (a state, or a function of the state alone, such as the plant's ``q``): the
    Co-Simulation FMUs declare it in their ModelStructure (``dependencies=""``), so that a
    master can break a feedback loop there and order a Gauss-Seidel step without being told.
    """

    name: str
    size: int | None
    description: str
    unit: str = "1"
    start: float = 0.0
    feedthrough: bool = True

    @property
    def length(self) -> int:
        """Number of scalar values (1 for a scalar)."""
        return 1 if self.size is None else self.size

    @property
    def fmi_names(self) -> tuple:
        """The FMI 2.0 scalar names: ``("q[1]", ..., "q[4]")`` or ``("x_load",)``."""
        if self.size is None:
            return (self.name,)
        return tuple(f"{self.name}[{i}]" for i in range(1, self.size + 1))

    @property
    def text(self) -> str:
        """The description with its unit, as FMI 2.0 variables carry it."""
        return f"{self.description} [{self.unit}]"


class ExtraParameter(NamedTuple):
    """A parameter outside the FMU's parameter set: ``kind`` is int, float or bool."""

    name: str
    kind: type
    start: object
    description: str
    unit: str = "1"

    @property
    def text(self) -> str:
        """The description with its unit, as FMI 2.0 variables carry it."""
        return f"{self.description} [{self.unit}]"


class FmuDefinition(NamedTuple):
    """One FMU: its model identifier (= file stem), instance name, wrapper script, variables."""

    model_identifier: str
    instance: str
    script: str
    description: str
    inputs: tuple = ()
    outputs: tuple = ()
    parameters: type | None = None
    exclude: tuple = ()
    extra: tuple = ()

    @property
    def file(self) -> str:
        """The FMU's file name, e.g. ``DualArmRobot.fmu``."""
        return f"{self.model_identifier}.fmu"

    def input_names(self) -> tuple:
        return tuple(n for p in self.inputs for n in p.fmi_names)

    def output_names(self) -> tuple:
        """Every scalar output name in output order."""
        return tuple(n for p in self.outputs for n in p.fmi_names)

    def output_length(self) -> int:
        return sum(p.length for p in self.outputs)

    def check_layout(self, layout: tuple) -> None:
        """Raise InterfaceError unless ``layout`` ((name, length), ...) matches the outputs.

        A component that writes its outputs as one flat list states its order as ``layout``.
        A name of the layout may group consecutive ports (the plant's ``load_position`` of
        length 2 is ``x_load, y_load``): the total must agree, and every name the two share
        must sit at the same offset with the same length.
        """
        mine, theirs = _spans((p.name, p.length) for p in self.outputs), _spans(layout)
        total = sum(n for _, n in layout)
        if total != self.output_length():
            raise InterfaceError(f"{self.model_identifier}: the component writes {total} "
                                 f"outputs, the interface has {self.output_length()}")
        for name in mine.keys() & theirs.keys():
            if mine[name] != theirs[name]:
                raise InterfaceError(f"{self.model_identifier}: output {name!r} is at "
                                     f"(offset, length) {theirs[name]} in the component, "
                                     f"{mine[name]} in the interface")


def _spans(layout) -> dict:
    """{name: (offset, length)} of a flat layout ((name, length), ...)."""
    spans, offset = {}, 0
    for name, n in layout:
        spans[name] = (offset, n)
        offset += n
    return spans


_JOINT = 4
_NOMINAL = RobotParams()

PLANT = FmuDefinition(
    model_identifier="DualArmRobot", instance="plant", script="dual_arm_robot_fmu.py",
    description=("Planar dual-arm robot (two 2-link arms) carrying a load held by friction; "
                 "fixed-step RK4 with inputs held over each communication step"),
    inputs=(Port("tau", _JOINT, "joint torque tau", "N m"),
            Port("tau_dist", _JOINT, "joint disturbance torque T_d", "N m"),
            Port("load_mass", None, "load mass m (start = nominal)", "kg",
                 start=_NOMINAL.load_mass)),
    outputs=(Port("q", _JOINT, "joint angle", "rad", feedthrough=False),
             Port("qd", _JOINT, "joint speed", "rad/s", feedthrough=False),
             Port("qdd", _JOINT, "joint acceleration", "rad/s2"),
             Port("x_load", None, "load centre x", "m", feedthrough=False),
             Port("y_load", None, "load centre y", "m", feedthrough=False),
             Port("F", 4, "grasp forces (F1, F_s1y, F2, F_s2y)", "N"),
             Port("slip_margin", 2, "slip margin mu F_i - |friction demand| of hand i "
                  "(>= 0: no slip)", "N")),
    parameters=RobotParams, exclude=("load_mass",),
    extra=(ExtraParameter("n_substeps", int, 4,
                          "RK4 substeps per communication step (integer >= 1)"),))

TRAJECTORY = FmuDefinition(
    model_identifier="TrajectoryGenerator", instance="trajectory",
    script="trajectory_generator_fmu.py",
    description=("Dual-arm robot reference: approach to the load, then a semicircular carry "
                 "around the obstacle; joint references by closed-form inverse kinematics"),
    outputs=(Port("q_ref", _JOINT, "joint angle reference", "rad"),
             Port("qd_ref", _JOINT, "joint speed reference", "rad/s"),
             Port("qdd_ref", _JOINT, "joint acceleration reference", "rad/s2"),
             Port("x_load_ref", None, "load centre x reference", "m"),
             Port("y_load_ref", None, "load centre y reference", "m")),
    parameters=TrajectoryParams)

#: Nominal-model entries of the controllers' robot set that the control law does not use.
UNUSED_ROBOT_PARAMETERS = tuple(f"{name}[{i}]" for name in ("q0", "qd0")
                                for i in range(1, 5)) + ("max_joint_speed",)

_CONTROLLER_INPUTS = (Port("q", _JOINT, "measured joint angle", "rad"),
                      Port("qd", _JOINT, "measured joint speed", "rad/s"),
                      Port("q_ref", _JOINT, "joint angle reference", "rad"),
                      Port("qd_ref", _JOINT, "joint speed reference", "rad/s"),
                      Port("qdd_ref", _JOINT, "joint acceleration reference", "rad/s2"))
_CONTROLLER_OUTPUTS = (
    Port("tau", _JOINT, "joint torque command, held over the step (0 until the first doStep)",
         "N m"),
    Port("s", _JOINT, "sliding variable s = lambda z1 + M z2 (0 until the first doStep)",
         "N m s"),
    Port("c1", None, "gain c1 in force (c1_nominal until the first doStep)", "1/s"),
    Port("c2", None, "gain c2 in force (c2_nominal until the first doStep)", "N m"))


def _controller(model_identifier: str, script: str, description: str,
                parameters: type) -> FmuDefinition:
    """A controller FMU: the controller interface, its own parameter set."""
    return FmuDefinition(model_identifier=model_identifier, instance="controller",
                         script=script, description=description, inputs=_CONTROLLER_INPUTS,
                         outputs=_CONTROLLER_OUTPUTS, parameters=parameters,
                         exclude=UNUSED_ROBOT_PARAMETERS)


BSMC = _controller(
    "BsmcController", "bsmc_controller_fmu.py",
    "Backstepping sliding-mode controller (BSMC) of the dual-arm robot, nominal-model "
    "compensation; parameters c1_nominal, c2_nominal are the gains c1, c2 (outputs c1, c2 "
    "report the gains in force)", BsmcParams)

FNN_BSMC = _controller(
    "FnnBsmcController", "fnn_bsmc_controller_fmu.py",
    "Fuzzy-neural-network backstepping sliding-mode controller (FNN-BSMC) of the dual-arm "
    "robot; parameters c1_nominal, c2_nominal are the gains when the fuzzy modifier is off "
    "(outputs c1, c2 report the gains in force)", FnnBsmcParams)

DISTURBANCE = FmuDefinition(
    model_identifier="DisturbanceSource", instance="disturbance",
    script="disturbance_source_fmu.py",
    description=("Dual-arm robot scenarios: joint disturbance torques T_d and the load-mass "
                 "schedule (scenario 1: none; scenario 2: sinusoids, steps, mass step)"),
    outputs=(Port("tau_dist", _JOINT, "joint disturbance torque T_d", "N m"),
             Port("load_mass", None, "load mass", "kg")),
    parameters=DisturbanceParams)

#: Every FMU, in build order.
FMUS = (PLANT, TRAJECTORY, BSMC, FNN_BSMC, DISTURBANCE)

#: The plant as an FMI 3.0 Model Exchange FMU (docs/fmi3.md, "The Model Exchange plant"): the
#: plant's variables without n_substeps (the host integrates). Not in FMUS: FMI 3.0 only, and
#: no co-simulation system uses it.
PLANT_ME = PLANT._replace(
    model_identifier="DualArmRobotME", script="dual_arm_robot_me_fmu.py",
    description=("Planar dual-arm robot (two 2-link arms) carrying a load held by friction; "
                 "Model Exchange: continuous states q, qd, the grasp at t_grasp a time event"),
    extra=())

#: The built-in controller choices of the command line and the API, first = default.
CONTROLLERS = {"fnn-bsmc": FNN_BSMC, "bsmc": BSMC}

#: What a controller FMU must have to be swapped in: these inputs and ``tau``. Any other input
#: it has is connected when a source of the same name exists.
CONTROLLER_REQUIRED_INPUTS = tuple(n for p in _CONTROLLER_INPUTS for n in p.fmi_names)
CONTROLLER_REQUIRED_OUTPUTS = _CONTROLLER_OUTPUTS[0].fmi_names

#: The parameter that selects the scenario (case 1 or 2).
CASE_PARAMETER = (DISTURBANCE.instance, "scenario")

#: Scenario parameters: one fact of the simulated world of which several instances hold a
#: copy, so every listed instance that has the parameter must hold the same value (cosim
#: warns otherwise; docs/interface.md §2). A vector's name stands for each of its elements.
#: Every other parameter is the instance's own, and so is the controllers' nominal model
#: (m, l, k, I, b, mu, d1, d2, g, load_mass, paper_literal): it may differ from the plant on
#: purpose, since robustness to model mismatch is what the controllers are tested for.
SCENARIO_PARAMETERS = {
    # the grasp, one event: the reference ends its approach and starts the carry, the plant's
    # load forces start acting and the controllers' nominal model adds the load
    "t_grasp": (PLANT.instance, TRAJECTORY.instance, FNN_BSMC.instance),
    # the robot's start posture: the reference starts at the hands of q0 + dq_offset, so the
    # initial error is dq_offset only if the trajectory's q0 is the plant's
    "q0": (PLANT.instance, TRAJECTORY.instance),
    # the arms' kinematics: the reference's inverse kinematics must be the plant's, or its
    # joint angles put the plant's hands off the path and not d1 apart on the load
    "l": (PLANT.instance, TRAJECTORY.instance),
    "d1": (PLANT.instance, TRAJECTORY.instance),
    "d2": (PLANT.instance, TRAJECTORY.instance),
}


def by_model_identifier(name: str) -> FmuDefinition:
    for fmu in FMUS:
        if fmu.model_identifier == name:
            return fmu
    raise KeyError(f"no FMU named {name!r} (FMUs: "
                   f"{', '.join(f.model_identifier for f in FMUS)})")


#: The scenarios: case 1 (no disturbance), case 2 (joint disturbances and the load-mass step).
CASES = (1, 2)


def check_case(case) -> int:
    """``case`` as an int of CASES; ParameterError "case=3 is invalid: expected 1 or 2"."""
    if isinstance(case, bool) or case not in CASES:
        raise ParameterError(f"case={case!r} is invalid: expected "
                             + " or ".join(map(str, CASES)))
    return int(case)
