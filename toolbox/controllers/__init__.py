"""Controllers: the NMPC, its optimizers and the fault-tolerant decorators."""

from toolbox.controllers.adaptive import Adaptive, AdaptiveSettings
from toolbox.controllers.base import Controller, ControllerWrapper, Solution
from toolbox.controllers.nmpc import NMPC, NMPCSettings
from toolbox.controllers.optimizers import (
    Bobyqa,
    BobyqaSettings,
    Ipopt,
    IpoptSettings,
    Optimizer,
    OptimizerResult,
)
from toolbox.controllers.robust import Robust, RobustSettings

__all__ = [
    "NMPC",
    "Adaptive",
    "AdaptiveSettings",
    "Robust",
    "RobustSettings",
    "Bobyqa",
    "BobyqaSettings",
    "Controller",
    "ControllerWrapper",
    "Ipopt",
    "IpoptSettings",
    "NMPCSettings",
    "Optimizer",
    "OptimizerResult",
    "Solution",
]
