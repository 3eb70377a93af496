"""Controllers: the NMPC, the LQR baseline, its optimizers and the fault-tolerant decorators."""

from toolbox.controllers.adaptive import Adaptive, AdaptiveSettings
from toolbox.controllers.base import Controller, ControllerWrapper, Solution
from toolbox.controllers.lqr import LQR, LQRSettings
from toolbox.controllers.nmpc import NMPC, NMPCSettings
from toolbox.controllers.optimizers import (
    Bobyqa,
    BobyqaSettings,
    Fatrop,
    FatropSettings,
    Ipopt,
    IpoptSettings,
    Optimizer,
    OptimizerResult,
    Problem,
    Rti,
    RtiSettings,
    Solver,
    Sqp,
    SqpSettings,
    box_qp,
)
from toolbox.controllers.robust import Robust, RobustSettings

__all__ = [
    "LQR",
    "NMPC",
    "Adaptive",
    "AdaptiveSettings",
    "Robust",
    "RobustSettings",
    "Bobyqa",
    "BobyqaSettings",
    "Controller",
    "ControllerWrapper",
    "Fatrop",
    "FatropSettings",
    "Ipopt",
    "IpoptSettings",
    "Rti",
    "RtiSettings",
    "Sqp",
    "SqpSettings",
    "LQRSettings",
    "NMPCSettings",
    "Optimizer",
    "OptimizerResult",
    "Problem",
    "Solution",
    "Solver",
    "box_qp",
]
