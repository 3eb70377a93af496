"""IPOPT (through CasADi ``nlpsol``): gradient-based interior-point optimization."""

from __future__ import annotations

import logging
import math
import re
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

#: CasADi's words for a function evaluation that gave NaN or Inf: a numerical failure of
#: the solve (a status), unlike any other error, which is a bug and raises.
_NUMERICAL = re.compile(r"(NaN|Inf) detected|evaluation failed|Evaluation_Error")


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
        A problem with soft inequalities is always solved on the VM: its slacks
        are variables of IPOPT and ``g - s <= 0`` its constraints.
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

    def build(self, ctx) -> Ipopt:
        """Optimizer ``ipopt``."""
        return Ipopt(self)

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
        soft = problem.inequalities
        self._n_g = 0 if soft is None else soft.n_g
        if soft is not None:  # the slacks are variables, s >= 0
            self._lb = np.concatenate([self._lb, np.zeros(self._n_g)])
            self._ub = np.concatenate([self._ub, np.full(self._n_g, np.inf)])
        self._options = options
        self._timed: ca.Function | None = None  # with the deadline callback, on first use
        self._callback: _DeadlineCallback | None = None
        self._solver = self._make(options)

    def _make(self, options: dict) -> ca.Function:
        """The ``nlpsol`` with ``options`` (a copy is changed)."""
        s, problem = self.settings, self.problem
        options = {**options}
        if problem.inequalities is not None:
            return self._with_slacks(options)
        if s.hessian == "gauss-newton" and s.compile and problem.gauss_newton is not None:
            return self._compiled(options)
        z, p = ca.SX.sym("z", problem.n_z), ca.SX.sym("P", problem.n_p)
        if s.hessian == "gauss-newton":
            options["hess_lag"] = _gauss_newton_hessian(problem.residuals, z, p)
        cost = problem.cost(z, p)
        return ca.nlpsol("nmpc_ipopt", "ipopt", {"x": z, "p": p, "f": cost}, options)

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

    def _with_slacks(self, options: dict) -> ca.Function:
        """IPOPT on ``x = [z, s]``: ``J(z) + l1 sum(s) + l2 sum(s^2)`` subject to ``g(z) - s <= 0``.

        With ``gauss-newton`` the Hessian of the Lagrangian is ``2 D'D`` on z and
        ``2 l2`` on the slacks, without the constraints' curvature (a generalized
        Gauss-Newton Hessian, positive semi-definite).
        """
        problem, soft = self.problem, self.problem.inequalities
        n_z = problem.n_z
        x, p = ca.SX.sym("x", n_z + soft.n_g), ca.SX.sym("P", problem.n_p)
        z, slack = x[:n_z], x[n_z:]
        cost = problem.cost(z, p) + soft.slack_cost(slack)
        g = soft.function(z, p) - slack
        if self.settings.hessian == "gauss-newton":
            if problem.residuals is None:
                raise ValueError("IPOPT with gauss-newton and soft inequalities needs residuals")
            jac = ca.jacobian(problem.residuals(z, p), z)
            lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", soft.n_g)
            hessian = ca.diagcat(2 * ca.mtimes(jac.T, jac), 2 * soft.l2 * ca.SX.eye(soft.n_g))
            options["hess_lag"] = ca.Function(
                "nlp_hess_l",
                [x, p, lam_f, lam_g],
                [ca.triu(lam_f * hessian)],
                ["x", "p", "lam_f", "lam_g"],
                ["triu_hess_gamma_x_x"],
            )
        self._limits = soft.function
        return ca.nlpsol("nmpc_ipopt", "ipopt", {"x": x, "p": p, "f": cost, "g": g}, options)

    def prepare_deadlines(self) -> None:
        """Build the solver with the deadline's iteration callback (once)."""
        if self._timed is None:
            n_x = self.problem.n_z + self._n_g
            self._callback = _DeadlineCallback(n_x, self.problem.n_p, self._n_g)
            self._timed = self._make({**self._options, "iteration_callback": self._callback})

    def solve(
        self, params: np.ndarray, z0: np.ndarray, deadline: float | None = None, carry=None
    ) -> OptimizerResult:
        """Run IPOPT from ``z0``; success is IPOPT's own (solved, or to its acceptable level).

        With a deadline, a solver with an iteration callback (built on first
        use) stops IPOPT at its first iteration after it; the answer is then its
        last iterate. IPOPT relaxes the bounds (``bound_relax_factor``, 1e-8): the answer
        is clipped into them, with its cost evaluated again if that moved it.
        """
        start = time.perf_counter()
        n_z = self.problem.n_z
        z0 = np.clip(z0, self._lb[:n_z], self._ub[:n_z])
        x0, bounds = z0, {}
        if self._n_g:  # slacks start at the violations of the guess
            x0 = np.concatenate([z0, np.maximum(np.asarray(self._limits(z0, params)).ravel(), 0)])
            bounds = {"lbg": -np.inf, "ubg": 0.0}
        solver = self._solver
        if deadline is not None:
            self.prepare_deadlines()
            self._callback.deadline = deadline
            solver = self._timed
        try:
            sol = solver(x0=x0, p=params, lbx=self._lb, ubx=self._ub, **bounds)
        except RuntimeError as err:
            if not _NUMERICAL.search(str(err)):  # a bug (shapes, a broken function): raise
                raise RuntimeError(f"ipopt: {err}") from err
            log.debug("IPOPT failed: %s", err)
            return OptimizerResult(
                z0, float("nan"), False, f"error: {err}", 0, time.perf_counter() - start
            )
        stats = solver.stats()
        status = str(stats["return_status"])
        timed_out = deadline is not None and status == "User_Requested_Stop"
        raw = np.asarray(sol["x"]).ravel()[:n_z]
        z = np.clip(raw, self._lb[:n_z], self._ub[:n_z])  # IPOPT relaxes its bounds by 1e-8
        exact = not self._n_g and np.array_equal(z, raw)  # IPOPT's cost is that of z
        return OptimizerResult(
            z,
            float(sol["f"]) if exact else self.evaluate(params, z),
            bool(stats["success"]),
            "deadline_reached" if timed_out else status,
            int(stats.get("iter_count", 0)),
            time.perf_counter() - start,
            timed_out,
            int(status == "Invalid_Number_Detected"),  # IPOPT cuts other NaN trials silently
        )


class _DeadlineCallback(ca.Callback):
    """IPOPT iteration callback: returns 1 (stop) once ``perf_counter() >= deadline``."""

    def __init__(self, n_x: int, n_p: int, n_g: int = 0):
        ca.Callback.__init__(self)
        self._sizes = {"x": n_x, "f": 1, "g": n_g, "lam_x": n_x, "lam_g": n_g, "lam_p": n_p}
        self.deadline = math.inf
        self.construct("ipopt_deadline", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "stop"

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self._sizes[ca.nlpsol_out(i)], 1)

    def eval(self, arg):
        return [1.0 if time.perf_counter() >= self.deadline else 0.0]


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
