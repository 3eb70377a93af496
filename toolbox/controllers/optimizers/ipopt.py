"""IPOPT (through CasADi ``nlpsol``): gradient-based interior-point optimization."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from toolbox.config_loader import require
from toolbox.controllers.codegen import FAST_FLAGS, compile_function
from toolbox.controllers.optimizers.base import Optimizer, OptimizerResult, Solver
from toolbox.controllers.optimizers.problem import Problem

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class IpoptSettings:
    """IPOPT options (through CasADi ``nlpsol``).

    Attributes
    ----------
    max_iter : int
        Iteration cap per solve.
    tol : float
        IPOPT's convergence tolerance.
    hessian : {"gauss-newton", "exact", "limited-memory"}
        Gauss-Newton ``2 J'J`` from the Jacobian ``J`` of the cost's residuals
        (the cost is a sum of squares; needs the problem's residuals, which the
        NMPC provides), the exact Hessian by algorithmic differentiation, or L-BFGS.
    compile : bool
        With ``gauss-newton`` and a problem with a Gauss-Newton function (the NMPC's
        structure-aware one): cost, gradient and Hessian from it, compiled to C
        (fast to compile, cached on disk; CasADi's virtual machine when no
        compiler works). Else IPOPT differentiates the expanded cost on the VM.
    warm_start : bool
        Start the interior point close to the initial guess (the NMPC's shifted
        plan): ``warm_start_init_point``, ``mu_init`` 1e-4 and bound pushes 1e-6;
        2 instead of 5 iterations per step, same optimum (docs/performance.md).
    """

    max_iter: int = 100
    tol: float = 1e-8
    hessian: Literal["gauss-newton", "exact", "limited-memory"] = "gauss-newton"
    compile: bool = True
    warm_start: bool = True

    def __post_init__(self):
        require(self.max_iter >= 1, "max_iter", f"must be >= 1, got {self.max_iter}")
        require(self.tol > 0, "tol", f"must be > 0, got {self.tol}")


class Ipopt(Optimizer):
    """Gradient-based interior-point optimization with exact CasADi derivatives."""

    name = "ipopt"

    def __init__(self, settings: IpoptSettings | None = None):
        self.settings = IpoptSettings() if settings is None else settings

    @property
    def uses(self) -> frozenset[str]:
        s = self.settings
        if s.hessian != "gauss-newton":
            return frozenset()
        return frozenset({"residuals", "gauss_newton"} if s.compile else {"residuals"})

    def setup(self, problem: Problem) -> IpoptSolver:
        s = self.settings
        if s.hessian == "gauss-newton" and problem.residuals is None:
            if not (s.compile and problem.gauss_newton is not None):
                raise ValueError(
                    "IPOPT with hessian='gauss-newton' needs the cost's residuals "
                    "(Problem.residuals, given by the NMPC); got none"
                )
        return IpoptSolver(problem, s)


class IpoptSolver(Solver):
    """IPOPT bound to one problem.

    Attributes
    ----------
    functions_ : tuple of casadi.Function
        With the compiled Gauss-Newton path: the compiled cost and Gauss-Newton function.
    """

    def __init__(self, problem: Problem, settings: IpoptSettings):
        self.problem, self.settings = problem, settings
        s = settings
        options = {
            "print_time": False,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "max_iter": s.max_iter,
                "tol": s.tol,
                "hessian_approximation": (
                    "limited-memory" if s.hessian == "limited-memory" else "exact"
                ),
            },
        }
        if s.warm_start:
            options["ipopt"].update(
                {
                    "warm_start_init_point": "yes",
                    "mu_init": 1e-4,
                    "warm_start_bound_push": 1e-6,
                    "warm_start_mult_bound_push": 1e-6,
                }
            )
        self._lb, self._ub = problem.lower, problem.upper
        cost = problem.cost
        if s.hessian == "gauss-newton" and s.compile and problem.gauss_newton is not None:
            self._solver = self._compiled(options)
            return
        z, p = ca.SX.sym("z", problem.n_z), ca.SX.sym("P", problem.n_p)
        if s.hessian == "gauss-newton":
            options["hess_lag"] = _gauss_newton_hessian(problem.residuals, z, p)
        self._solver = ca.nlpsol("nmpc_ipopt", "ipopt", {"x": z, "p": p, "f": cost(z, p)}, options)

    def _compiled(self, options: dict) -> ca.Function:
        """IPOPT on compiled cost, gradient ``2 D'r`` and Gauss-Newton Hessian ``2 D'D``."""
        problem = self.problem
        # finite differences only so that CasADi can build (unused) derivative functions
        fd = {"enable_fd": True}
        cost_c = compile_function(problem.cost, options=fd)
        gn = compile_function(problem.gauss_newton, flags=FAST_FLAGS, options=fd)
        z, p = ca.MX.sym("z", problem.n_z), ca.MX.sym("P", problem.n_p)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", 0)
        value, half_grad, half_hess, _ = gn(z, p)
        options["grad_f"] = ca.Function(
            "nlp_grad_f", [z, p], [value, 2 * half_grad], ["x", "p"], ["f", "grad_f_x"]
        )
        options["hess_lag"] = ca.Function(
            "nlp_hess_l",
            [z, p, lam_f, lam_g],
            [ca.triu(2 * lam_f * half_hess)],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        )
        self.functions_ = (cost_c, gn)
        options["calc_lam_p"] = False  # would differentiate the compiled cost
        return ca.nlpsol("nmpc_ipopt", "ipopt", {"x": z, "p": p, "f": cost_c(z, p)}, options)

    def solve(self, params: np.ndarray, z0: np.ndarray) -> OptimizerResult:
        start = time.perf_counter()
        z0 = np.clip(z0, self._lb, self._ub)
        try:
            sol = self._solver(x0=z0, p=params, lbx=self._lb, ubx=self._ub)
        except RuntimeError as err:
            log.debug("IPOPT failed: %s", err)
            return OptimizerResult(
                z0, float("nan"), False, f"error: {err}", 0, time.perf_counter() - start
            )
        stats = self._solver.stats()
        return OptimizerResult(
            np.asarray(sol["x"]).ravel(),
            float(sol["f"]),
            bool(stats["success"]),
            str(stats["return_status"]),
            int(stats.get("iter_count", 0)),
            time.perf_counter() - start,
        )


def _gauss_newton_hessian(residuals: ca.Function, z: ca.SX, p: ca.SX) -> ca.Function:
    """IPOPT's Hessian of the Lagrangian, ``lam_f 2 J'J`` (upper triangle), for ``sum(r**2)``."""
    jac = ca.jacobian(residuals(z, p), z)
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", 0)
    hessian = ca.triu(lam_f * 2 * ca.mtimes(jac.T, jac))
    return ca.Function(
        "nlp_hess_l",
        [z, p, lam_f, lam_g],
        [hessian],
        ["x", "p", "lam_f", "lam_g"],
        ["triu_hess_gamma_x_x"],
    )
