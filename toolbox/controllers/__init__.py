"""Controllers: the NMPC, its optimizers and the fault-tolerant decorators."""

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

__all__ = [
    "NMPC",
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
