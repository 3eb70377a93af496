"""Plants: continuous-time systems sampled with a zero-order hold, and their faults."""

from toolbox.models.base import Plant, rk4
from toolbox.models.faults import (
    ActuatorFault,
    ActuatorFaultBase,
    BiasFault,
    DriftFault,
    FloatFault,
    StuckFault,
    actuator_faults,
    actuator_gains,
    deliver,
    delivered_torques,
)
from toolbox.models.joint_lock import LockFault, constrained_rhs
from toolbox.models.mujoco_arm import MujocoArm
from toolbox.models.robot_arm import ArmParams, RobotArm2DOF
from toolbox.models.urdf_arm import UrdfArm

__all__ = [
    "ActuatorFault",
    "ActuatorFaultBase",
    "ArmParams",
    "BiasFault",
    "DriftFault",
    "FloatFault",
    "LockFault",
    "MujocoArm",
    "Plant",
    "RobotArm2DOF",
    "StuckFault",
    "UrdfArm",
    "actuator_faults",
    "actuator_gains",
    "constrained_rhs",
    "deliver",
    "delivered_torques",
    "rk4",
]
