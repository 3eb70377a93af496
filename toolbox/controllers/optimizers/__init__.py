"""Optimizers behind one interface: minimize a CasADi cost ``J(z, P)`` over box-bounded ``z``.

The controller describes its problem (:class:`Problem`); an :class:`Optimizer`
configuration binds to it with :meth:`Optimizer.setup`, which returns a new
:class:`Solver`. Nothing here knows the NMPC.
"""

from toolbox.controllers.optimizers.base import Optimizer, OptimizerResult, Solver
from toolbox.controllers.optimizers.bobyqa import Bobyqa, BobyqaSettings
from toolbox.controllers.optimizers.fatrop import Fatrop, FatropSettings
from toolbox.controllers.optimizers.ipopt import Ipopt, IpoptSettings
from toolbox.controllers.optimizers.problem import (
    Problem,
    Shooting,
    SoftInequalities,
    gauss_newton_from_residuals,
    with_newton_step,
)
from toolbox.controllers.optimizers.rti import Rti, RtiSettings
from toolbox.controllers.optimizers.sqp import Sqp, SqpSettings, box_qp

__all__ = [
    "Bobyqa",
    "BobyqaSettings",
    "Fatrop",
    "FatropSettings",
    "Ipopt",
    "IpoptSettings",
    "Optimizer",
    "OptimizerResult",
    "Problem",
    "Rti",
    "RtiSettings",
    "Shooting",
    "SoftInequalities",
    "Solver",
    "Sqp",
    "SqpSettings",
    "box_qp",
    "gauss_newton_from_residuals",
    "with_newton_step",
]
