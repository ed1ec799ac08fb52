"""ForeignArm.fmu: a plant FMU "of another origin" for examples/foreign_plant: the dual-arm
robot in disguise, with its own names and units, as a Modelica or Simulink export would have
them. Torques in N·cm (``motor_torque_1`` .. ``_4``, ``external_torque_1`` .. ``_4``), the
load mass ``payload`` [kg] in, joint angles in degrees and rates in deg/s out
(``joint_angle_1`` .. ``_4``, ``joint_rate_1`` .. ``_4``).

Inside it is this project's plant model (``dualarm.plant.RobotPlant``, default parameters,
4 RK4 substeps), so the example can check the foreign system against the project's own run.
pythonfmu FMUs run in the host's Python: this one imports the ``dualarm`` package installed
with cosim (pip install .), it does not bundle it.

    pythonfmu build -f examples/foreign_plant/ForeignArm.py -d build/example
"""

import math

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Real

from dualarm.params import RobotParams
from dualarm.plant import RobotPlant

DEG = 180.0 / math.pi       # [deg/rad]
NCM = 100.0                 # [N·cm / (N m)]
JOINTS = (1, 2, 3, 4)


class ForeignArm(Fmi2Slave):
    author = "examples/foreign_plant"
    description = "two-arm manipulator, torques in N.cm, angles in degrees"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.plant = RobotPlant(RobotParams(), n_substeps=4)
        self.payload = 0.5
        self.start_time = 0.0
        for i in JOINTS:
            for name, causality, unit in ((f"motor_torque_{i}", Fmi2Causality.input, "N.cm"),
                                          (f"external_torque_{i}", Fmi2Causality.input, "N.cm"),
                                          (f"joint_angle_{i}", Fmi2Causality.output, "deg"),
                                          (f"joint_rate_{i}", Fmi2Causality.output, "deg/s")):
                setattr(self, name, 0.0)
                extra = {} if causality == Fmi2Causality.input else {"initial": Fmi2Initial.exact}
                self.register_variable(Real(name, causality=causality, description=f"[{unit}]",
                                            **extra))
        self.register_variable(Real("payload", causality=Fmi2Causality.input,
                                    description="load mass [kg]"))

    def _inputs(self) -> tuple:
        tau = [getattr(self, f"motor_torque_{i}") / NCM for i in JOINTS]
        dist = [getattr(self, f"external_torque_{i}") / NCM for i in JOINTS]
        return tau, dist, float(self.payload)

    def _publish(self) -> None:
        for i, q, qd in zip(JOINTS, self.plant.q, self.plant.qd):
            setattr(self, f"joint_angle_{i}", float(q) * DEG)
            setattr(self, f"joint_rate_{i}", float(qd) * DEG)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.start_time = start_time

    def exit_initialization_mode(self):
        self.plant.reset()
        self.plant.initialize(self.start_time, *self._inputs())
        self._publish()

    def do_step(self, current_time, step_size):
        self.plant.step(current_time, step_size, *self._inputs())
        self._publish()
        return True
