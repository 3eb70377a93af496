"""Gauss-Newton SQP for least-squares costs: with box constraints and its box QP, or, for a
problem with soft inequalities, with a QP on CasADi's conic plugins."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from toolbox.config_loader import OMIT_DEFAULT, require
from toolbox.controllers.codegen import FAST_FLAGS, compile_function
from toolbox.controllers.optimizers.base import Optimizer, OptimizerResult, Solver
from toolbox.controllers.optimizers.problem import Problem, gauss_newton_from_residuals
from toolbox.controllers.optimizers.slack_qp import QP_SOLVERS, SlackQP


@dataclass(frozen=True)
class SqpSettings:
    """Gauss-Newton SQP options (``optimizer: sqp``).

    Attributes
    ----------
    max_iter : int
        Iteration cap per solve (one Gauss-Newton QP per iteration).
    xtol : float
        Converged when the largest move of a full Gauss-Newton step is below
        this, N m; that last step is taken if it lowers the cost.
    ftol_rel : float
        ... or when a step lowers the cost by less than this fraction of it.
    model_tol : float
        ... or after a full step whose cost decrease matched the Gauss-Newton
        model's prediction to this fraction of the new cost (the model is
        accurate there, so the step landed on its minimizer, the optimum, to
        about that fraction of the cost; saves the confirming linearization,
        which robust scenarios need every step). 0 disables.
    compile : bool
        Evaluate the cost and the Gauss-Newton function through C code compiled
        with the system's compiler (cached on disk, see
        :mod:`toolbox.controllers.codegen`); falls back to CasADi's virtual
        machine, with a warning, when no compiler works.
    qp_solver : {"auto", "daqp", "qpoases", "proxqp"}
        CasADi QP plugin of the iterations of a problem with soft inequalities
        (joint limits); ``auto``: the first of these the CasADi build has. A
        problem without them uses the dense box QP.
    """

    max_iter: int = 30
    xtol: float = 1e-4
    ftol_rel: float = 1e-10
    model_tol: float = 1e-2
    compile: bool = True
    qp_solver: str = field(default="auto", metadata={OMIT_DEFAULT: True})

    def build(self, ctx) -> Sqp:
        """Optimizer ``sqp``."""
        return Sqp(self)

    def __post_init__(self):
        require(self.max_iter >= 1, "max_iter", f"must be >= 1, got {self.max_iter}")
        require(self.xtol > 0, "xtol", f"must be > 0, got {self.xtol}")
        require(self.ftol_rel >= 0, "ftol_rel", f"must be >= 0, got {self.ftol_rel}")
        require(self.model_tol >= 0, "model_tol", f"must be >= 0, got {self.model_tol}")
        require(
            self.qp_solver in ("auto", *QP_SOLVERS),
            "qp_solver",
            f"expected auto or one of {', '.join(QP_SOLVERS)}, got {self.qp_solver!r}",
        )


class Sqp(Optimizer):
    """Gauss-Newton SQP with box constraints for least-squares costs (fast gradient-based path).

    Each iteration minimizes the Gauss-Newton model ``|r + D d|^2`` within the
    bounds (a dense box-constrained QP of n_z variables, solved by a primal
    active-set method in numpy, :func:`box_qp`) and backtracks along the step
    until the cost decreases enough (Armijo). Needs the cost's least-squares
    structure: the problem's Gauss-Newton function (the NMPC's is
    structure-aware, :meth:`toolbox.controllers.nmpc.NMPC.gauss_newton_function`),
    or else its residuals, which it then differentiates itself
    (:func:`~toolbox.controllers.optimizers.problem.gauss_newton_from_residuals`).
    ``n_evals`` counts iterations. A problem with soft inequalities gets
    :class:`SoftSqpSolver` instead (a QP with general inequalities per iteration).
    """

    name = "sqp"

    def __init__(self, settings: SqpSettings | None = None):
        self.settings = SqpSettings() if settings is None else settings

    @property
    def uses(self) -> frozenset[str]:
        return frozenset({"residuals", "gauss_newton"})

    def setup(self, problem: Problem) -> SqpSolver:
        if problem.gauss_newton is None and problem.residuals is None:
            raise ValueError(
                "the sqp optimizer needs the cost's residuals (Problem.residuals or "
                "Problem.gauss_newton, given by the NMPC); got none"
            )
        if problem.inequalities is not None:
            return SoftSqpSolver(problem, self.settings)
        return SqpSolver(problem, self.settings)


class SqpSolver(Solver):
    """The SQP iteration bound to one problem.

    Attributes
    ----------
    cost_function_, gauss_newton_function_ : casadi.Function
        The cost and the Gauss-Newton function as evaluated (compiled, or on the VM).
    """

    def __init__(self, problem: Problem, settings: SqpSettings):
        self.problem, self.settings = problem, settings
        n_z, n_p = problem.n_z, problem.n_p
        gn = problem.gauss_newton
        if gn is None:
            gn = gauss_newton_from_residuals(problem.residuals)
        if settings.compile:
            self.cost_function_ = compile_function(problem.cost)
            self.gauss_newton_function_ = compile_function(gn, flags=FAST_FLAGS)
        else:
            self.cost_function_, self.gauss_newton_function_ = problem.cost, gn
        self._lb, self._ub = problem.lower, problem.upper
        self._z, self._p = np.zeros(n_z), np.zeros(n_p)
        self._c, self._g, self._h = np.zeros(1), np.zeros(n_z), np.zeros(n_z * n_z)
        self._newton = np.zeros(n_z)
        self._j = np.zeros(1)
        self._cost_buffer, self._cost_eval = self.cost_function_.buffer()
        self._cost_buffer.set_arg(0, memoryview(self._z))
        self._cost_buffer.set_arg(1, memoryview(self._p))
        self._cost_buffer.set_res(0, memoryview(self._j))
        self._gn_buffer, self._gn_eval = self.gauss_newton_function_.buffer()
        self._gn_buffer.set_arg(0, memoryview(self._z))
        self._gn_buffer.set_arg(1, memoryview(self._p))
        for i, out in enumerate((self._c, self._g, self._h, self._newton)):
            self._gn_buffer.set_res(i, memoryview(out))
        # CasADi stores matrices column-major; H is symmetric, so the flat order does not matter
        self._hess = self._h.reshape(n_z, n_z)

    def _cost(self, z) -> float:
        self._z[:] = z
        self._cost_eval()
        return float(self._j[0])

    def evaluate(self, params: np.ndarray, z: np.ndarray) -> float:
        """Cost at z for params, on the compiled cost when it is."""
        self._p[:] = params
        return self._cost(z)

    def _linearize(self, z) -> float:
        self._z[:] = z
        self._gn_eval()
        return float(self._c[0])

    def solve(
        self, params: np.ndarray, z0: np.ndarray, deadline: float | None = None, carry=None
    ) -> OptimizerResult:
        """Gauss-Newton iterations from ``z0``; the answer is the last accepted iterate.

        Success: a stationary point (no model decrease), a step below ``xtol``,
        the model or the cost converged (``model_tol``, ``ftol_rel``), or a line
        search that fails where the predicted decrease is below ``ftol_rel`` of
        the cost (round-off). Failure: the iteration cap, a non-finite cost or
        step, a line search that fails farther from stationarity, the deadline
        (checked before each iteration).
        """
        start = time.perf_counter()
        s = self.settings
        self._p[:] = params
        lb, ub = self._lb, self._ub
        z = np.clip(np.asarray(z0, float), lb, ub)
        cost = self._linearize(z)
        success, status, iters, timed_out = False, "max_iter_reached", 0, False
        non_finite = 0
        round_off = max(s.ftol_rel, 64 * np.finfo(float).eps)
        # g, H and the Newton step are read from the output buffers before the next
        # linearization overwrites them (no copies: about 1 us per numpy call counts here)
        g, h = self._g, self._hess
        for iters in range(1, s.max_iter + 1):  # noqa: B007 - iters is reported
            if not math.isfinite(cost):
                status = "non-finite cost"
                break
            if deadline is not None and time.perf_counter() >= deadline:
                status, timed_out, iters = "deadline_reached", True, iters - 1
                break
            d, lo, hi = self._newton, lb - z, ub - z
            slope = float(g @ d)  # half the directional derivative of the cost
            if not math.isfinite(slope):
                status = "non-finite step"
                break
            if np.all(d >= lo) and np.all(d <= hi):  # the Newton step solves the QP
                predicted = -slope  # decrease of the Gauss-Newton model, d'Hd = -g'd
            else:
                d = box_qp(h, g, lo, hi)
                slope = float(g @ d)
                predicted = -(2 * slope + float(d @ h @ d))
            if predicted <= 0:
                success, status = True, "stationary"
                break
            small_step = float(np.max(np.abs(d))) <= s.xtol
            alpha, z_new = 1.0, np.clip(z + d, lb, ub)
            trial = self._cost(z_new)
            while not (math.isfinite(trial) and trial <= cost + 1e-4 * alpha * 2 * slope):
                non_finite += not math.isfinite(trial)
                alpha *= 0.5
                if alpha < 1e-6 or small_step:
                    break
                z_new = np.clip(z + alpha * d, lb, ub)
                trial = self._cost(z_new)
            if small_step and alpha < 1.0:
                success, status = True, "xtol_reached"  # a step below xtol does not decrease
                break
            if alpha < 1e-6:
                if predicted <= round_off * abs(cost):
                    success, status = True, "stationary to round-off"
                else:
                    reason = "non-finite cost" if not math.isfinite(trial) else "no decrease"
                    status = f"line search failed ({reason})"
                break
            actual = cost - trial
            z, cost = z_new, trial
            if small_step:
                success, status = True, "xtol_reached"
                break
            if alpha == 1.0 and abs(actual - predicted) <= s.model_tol * min(predicted, trial):
                # the model predicted the full step's decrease to a small fraction of
                # the remaining cost: the step landed on the optimum to about that fraction
                success, status = True, "model_converged"
                break
            if actual <= s.ftol_rel * abs(cost + actual):
                success, status = True, "ftol_reached"
                break
            cost = self._linearize(z)
        elapsed = time.perf_counter() - start
        return OptimizerResult(z, cost, success, status, iters, elapsed, timed_out, non_finite)


class SoftSqpSolver(Solver):
    """Gauss-Newton SQP on a problem with soft inequalities (:class:`SlackQP` per iteration).

    Each iteration linearizes the residuals and the inequalities, solves the QP
    in the moves and the slacks, and backtracks on the exact-penalty merit
    :attr:`Problem.objective` (Armijo on the QP model's predicted decrease).
    Success: a predicted decrease below ``ftol_rel`` of the merit (or round-off),
    a step below ``xtol``, or a merit decrease below ``ftol_rel``; failure: the
    iteration cap, a failed QP or line search, a non-finite merit, the deadline.

    Attributes
    ----------
    qp_ : SlackQP
        The QP (``qp_.solver`` names the plugin).
    """

    def __init__(self, problem: Problem, settings: SqpSettings):
        self.problem, self.settings = problem, settings
        soft = problem.inequalities
        gn = problem.gauss_newton or gauss_newton_from_residuals(problem.residuals)
        functions = (problem.objective, gn, soft.linearization())
        if settings.compile:
            functions = tuple(compile_function(f, flags=FAST_FLAGS) for f in functions)
        self._merit, self._gn, self._lin = functions
        self.qp_ = SlackQP(problem.n_z, soft, settings.qp_solver)

    def evaluate(self, params: np.ndarray, z: np.ndarray) -> float:
        return float(self._merit(z, params))

    def solve(
        self, params: np.ndarray, z0: np.ndarray, deadline: float | None = None, carry=None
    ) -> OptimizerResult:
        start, s = time.perf_counter(), self.settings
        lb, ub = self.problem.lower, self.problem.upper
        z = np.clip(np.asarray(z0, float), lb, ub)
        merit = self.evaluate(params, z)
        success, status, iters, timed_out = False, "max_iter_reached", 0, False
        round_off = max(s.ftol_rel, 64 * np.finfo(float).eps)
        for iters in range(1, s.max_iter + 1):  # noqa: B007 - iters is reported
            if not math.isfinite(merit):
                status = "non-finite cost"
                break
            if deadline is not None and time.perf_counter() >= deadline:
                status, timed_out, iters = "deadline_reached", True, iters - 1
                break
            cost, g, h, _ = (np.asarray(v, float) for v in self._gn(z, params))
            c, jac = (np.asarray(v, float) for v in self._lin(z, params))
            d, _, model, solved = self.qp_.solve(g.ravel(), h, c.ravel(), jac, lb - z, ub - z)
            if not solved:
                status = f"QP failed ({self.qp_.solver})"
                break
            predicted = merit - (cost.item() + model)
            if predicted <= round_off * abs(merit):
                success, status = True, "stationary"
                break
            alpha = 1.0
            trial = self.evaluate(params, np.clip(z + d, lb, ub))
            while not (math.isfinite(trial) and trial <= merit - 1e-4 * alpha * predicted):
                alpha *= 0.5
                if alpha < 1e-6:
                    break
                trial = self.evaluate(params, np.clip(z + alpha * d, lb, ub))
            if alpha < 1e-6:
                status = "line search failed"
                break
            z, decrease, merit = np.clip(z + alpha * d, lb, ub), merit - trial, trial
            if alpha * float(np.max(np.abs(d))) <= s.xtol:
                success, status = True, "xtol_reached"
                break
            if decrease <= s.ftol_rel * abs(merit + decrease):
                success, status = True, "ftol_reached"
                break
        elapsed = time.perf_counter() - start
        return OptimizerResult(z, merit, success, status, iters, elapsed, timed_out)


def box_qp(h: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Minimize ``d'Hd / 2 + g'd`` subject to ``lo <= d <= hi`` (``lo <= 0 <= hi``).

    Primal active-set method from the feasible point 0, for a small dense
    symmetric positive-definite H (a tiny ridge is added if it is not).
    """
    n = g.size
    ridge = 1e-12 * max(1.0, float(np.trace(h)) / n)
    h = h + ridge * np.eye(n)
    d = np.linalg.solve(h, -g)  # fast path: the unconstrained minimizer is feasible
    if np.all(d >= lo) and np.all(d <= hi):
        return d
    d = np.zeros(n)
    # -1: at the lower bound, +1: at the upper bound, 0: free
    active = np.zeros(n, int)
    active[(lo >= 0) & (g > 0)] = -1
    active[(hi <= 0) & (g < 0)] = 1
    for _ in range(4 * n + 10):
        free = active == 0
        target = d.copy()
        if free.any():
            rhs = -(g[free] + h[np.ix_(free, ~free)] @ d[~free])
            target[free] = np.linalg.solve(h[np.ix_(free, free)], rhs)
        step = target - d
        # longest feasible fraction of the step
        with np.errstate(divide="ignore", invalid="ignore"):
            t_lo = np.where(step < 0, (lo - d) / step, np.inf)
            t_hi = np.where(step > 0, (hi - d) / step, np.inf)
        t_bound = np.minimum(t_lo, t_hi)
        t_bound[~free] = np.inf
        blocking = int(np.argmin(t_bound))
        if t_bound[blocking] < 1.0:
            d = d + max(t_bound[blocking], 0.0) * step
            active[blocking] = -1 if step[blocking] < 0 else 1
            d[blocking] = lo[blocking] if step[blocking] < 0 else hi[blocking]
            continue
        d = target
        grad = h @ d + g
        # multipliers: at a lower bound the gradient must be >= 0, at an upper one <= 0
        wrong = np.where(active == -1, -grad, np.where(active == 1, grad, 0.0))
        worst = int(np.argmax(wrong))
        if wrong[worst] <= 1e-12 * (1.0 + np.abs(g).max()):
            return np.clip(d, lo, hi)
        active[worst] = 0
    return np.clip(d, lo, hi)
