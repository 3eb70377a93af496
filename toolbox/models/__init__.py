"""Plants: continuous-time systems sampled with a zero-order hold, and their faults."""

from toolbox.models.base import Plant, rk4
from toolbox.models.faults import ActuatorFault, actuator_gains
from toolbox.models.robot_arm import ArmParams, RobotArm2DOF

__all__ = ["ActuatorFault", "ArmParams", "Plant", "RobotArm2DOF", "actuator_gains", "rk4"]
