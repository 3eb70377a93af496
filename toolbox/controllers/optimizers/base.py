"""The optimizer interface: an :class:`Optimizer` binds to a problem as a :class:`Solver`.

``Optimizer.setup(problem)`` is called once per controller and returns a new
solver each time (nothing is rebuilt per step; the optimizer itself does not
change, so one configuration can serve several controllers);
``Solver.solve`` runs once per step with the step's parameter vector ``P``
and an initial guess ``z0``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolbox.controllers.optimizers.problem import Problem


@dataclass
class OptimizerResult:
    """Answer of one solve.

    Attributes
    ----------
    z : ndarray (n_z,)
        Best point found (within the bounds).
    cost : float
        Cost at ``z``.
    success : bool
        Whether the optimizer reports convergence.
    status : str
        The optimizer's own status text.
    n_evals : int
        Cost evaluations (BOBYQA) or iterations (IPOPT, SQP).
    solve_time : float
        Wall time in s.
    timed_out : bool
        Whether the solve was stopped at its deadline (``success`` is then
        False and ``z`` is the best point, or last iterate, found so far).
    n_non_finite : int
        Cost evaluations (BOBYQA) or line-search trials (SQP) that were not
        finite; ``z`` and ``cost`` are never such a point.
    carry : object or None
        What the solver wants back at the next sample's solve of the same
        problem with the same parameters, if this solve's plan is kept
        (BOBYQA: how far it moved from its guess). None: nothing.
    """

    z: np.ndarray
    cost: float
    success: bool
    status: str
    n_evals: int
    solve_time: float
    timed_out: bool = False
    n_non_finite: int = 0
    carry: Any = None


class Solver(ABC):
    """An optimizer bound to one :class:`Problem` (made by :meth:`Optimizer.setup`).

    Attributes
    ----------
    problem : Problem
        The problem it minimizes.
    """

    problem: Problem

    @abstractmethod
    def solve(
        self, params: np.ndarray, z0: np.ndarray, deadline: float | None = None, carry=None
    ) -> OptimizerResult:
        """Minimize for the parameter vector ``params`` (n_P,) from the guess ``z0`` (n_z,).

        ``deadline``: an absolute :func:`time.perf_counter` time, s; the solve
        stops there (or at its first check after it) and returns the best point
        found so far with ``timed_out`` set. None: no time limit.
        ``carry``: the :attr:`OptimizerResult.carry` of the last solve with these
        parameters whose plan was committed (None at the first): how a solver
        keeps state between samples. A solve changes no state of the solver's
        that another solve could see; what it hands on travels in ``carry``.
        """

    def evaluate(self, params: np.ndarray, z: np.ndarray) -> float:
        """The objective (the cost, plus the penalty of any soft inequalities) at ``z`` for
        ``params``, on the solver's fastest path (default: the VM)."""
        return float(self.problem.objective(z, params))

    def prepare_deadlines(self) -> None:  # noqa: B027 - optional hook
        """Build now whatever solves with a deadline need (not in the first timed solve)."""


class Optimizer(ABC):
    """Configuration of an optimizer for ``cost(z, P)`` subject to ``lower <= z <= upper``.

    Attributes
    ----------
    name : str
        Short name (``bobyqa``, ``ipopt``, ``sqp``).
    settings :
        The optimizer's frozen settings dataclass.
    """

    name: str = ""
    settings: object = None

    @property
    def uses(self) -> frozenset[str]:
        """Optional parts of the :class:`Problem` this configuration uses.

        A subset of ``{"residuals", "gauss_newton"}``. A controller builds only
        these (the Gauss-Newton function costs time to build); :meth:`setup`
        raises ValueError if one it cannot do without is missing.
        """
        return frozenset()

    @abstractmethod
    def setup(self, problem: Problem) -> Solver:
        """A new solver bound to ``problem``; the optimizer itself is not changed."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.settings!r})"
