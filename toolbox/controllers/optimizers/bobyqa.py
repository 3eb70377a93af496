"""BOBYQA (NLopt LN_BOBYQA): derivative-free bound-constrained optimization, the paper's choice."""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from toolbox.config_loader import OMIT_DEFAULT, require
from toolbox.controllers.codegen import compile_function
from toolbox.controllers.optimizers.base import Optimizer, OptimizerResult, Solver
from toolbox.controllers.optimizers.problem import Problem

log = logging.getLogger(__name__)

_NLOPT_STATUS = {
    1: "success",
    2: "stopval_reached",
    3: "ftol_reached",
    4: "xtol_reached",
    5: "maxeval_reached",
    6: "maxtime_reached",
}
#: What the objective gives NLopt for a non-finite cost (at least; see BobyqaSolver.solve).
NON_FINITE_PENALTY = 1e10
#: NLopt results that are convergence (maxeval and maxtime are not).
_CONVERGED = frozenset({1, 2, 3, 4})


@dataclass(frozen=True)
class BobyqaSettings:
    """NLopt LN_BOBYQA options.

    Attributes
    ----------
    xtol_rel, ftol_rel : float
        Relative stopping tolerances on the moves and on the cost (0 disables).
    xtol_abs : float
        Absolute stopping tolerance on each move, N m (0 disables).
    max_evals : int
        Cap on cost evaluations per solve.
    initial_step : float
        Initial trust-region radius, N m (0: NLopt's default from the bounds,
        which is far too large for warm-started solves: slower and farther
        from the optimum, docs/performance.md).
    step_floor : float
        Adaptive initial radius, N m (0 disables, the default): when > 0, a
        solve told how far the previous solve of the same problem moved from
        its warm start (``d``, inf-norm) starts with the
        radius ``d`` clipped to ``[step_floor, initial_step]`` (the solver hands
        ``d`` on as its :attr:`~OptimizerResult.carry`): a warm start
        whose optimum barely moves needs no 0.3 N m region, which BOBYQA
        would otherwise spend evaluations shrinking (docs/performance.md,
        "Robust BOBYQA"). Needs ``initial_step > 0``.
    compile : bool
        Evaluate the cost through C code compiled with the system's compiler
        (cached on disk, see :mod:`toolbox.controllers.codegen`); falls back to
        CasADi's virtual machine, with a warning, when no compiler works.
    """

    xtol_rel: float = 0.0
    ftol_rel: float = 1e-6
    xtol_abs: float = 1e-2
    max_evals: int = 400
    initial_step: float = 0.3
    step_floor: float = field(default=0.0, metadata={OMIT_DEFAULT: True})
    compile: bool = True

    def build(self, ctx) -> Bobyqa:
        """Optimizer ``bobyqa``."""
        return Bobyqa(self)

    def __post_init__(self):
        for key in ("xtol_rel", "ftol_rel", "xtol_abs", "initial_step", "step_floor"):
            require(getattr(self, key) >= 0, key, f"must be >= 0, got {getattr(self, key)}")
        require(self.max_evals >= 1, "max_evals", f"must be >= 1, got {self.max_evals}")
        if self.step_floor > 0:
            require(
                0 < self.step_floor <= self.initial_step,
                "step_floor",
                f"needs 0 < step_floor <= initial_step, got {self.step_floor} and "
                f"initial_step {self.initial_step}",
            )


class Bobyqa(Optimizer):
    """Derivative-free bound-constrained optimization (NLopt LN_BOBYQA), the paper's choice.

    Uses only the cost (with soft inequalities: plus their penalty on
    ``max(g, 0)``, :attr:`Problem.objective`); its solver evaluates it through a
    CasADi function buffer: one call with preallocated arrays, no per-call
    argument conversion.
    """

    name = "bobyqa"

    def __init__(self, settings: BobyqaSettings | None = None):
        self.settings = BobyqaSettings() if settings is None else settings

    def setup(self, problem: Problem) -> BobyqaSolver:
        return BobyqaSolver(problem, self.settings)


class BobyqaSolver(Solver):
    """LN_BOBYQA bound to one problem.

    Attributes
    ----------
    function_ : casadi.Function
        The cost as evaluated (compiled, or the given Function on the VM).
    """

    def __init__(self, problem: Problem, settings: BobyqaSettings):
        import nlopt

        self.problem, self.settings = problem, settings
        self._lb, self._ub = problem.lower, problem.upper
        self._z = np.zeros(problem.n_z)
        self._p = np.zeros(problem.n_p)
        self._out = np.zeros(1)
        # with soft inequalities the objective is the cost plus their exact penalty
        objective = problem.objective
        self.function_ = compile_function(objective) if settings.compile else objective
        self._buffer, self._eval = self.function_.buffer()
        self._buffer.set_arg(0, memoryview(self._z))
        self._buffer.set_arg(1, memoryview(self._p))
        self._buffer.set_res(0, memoryview(self._out))
        self._evals = self._non_finite = 0
        self._error: Exception | None = None
        self._best, self._best_cost = np.zeros(problem.n_z), math.inf
        opt = nlopt.opt(nlopt.LN_BOBYQA, problem.n_z)
        opt.set_lower_bounds(self._lb)
        opt.set_upper_bounds(self._ub)
        opt.set_min_objective(self._objective)
        opt.set_xtol_rel(settings.xtol_rel)
        opt.set_ftol_rel(settings.ftol_rel)
        opt.set_xtol_abs(settings.xtol_abs)
        opt.set_maxeval(settings.max_evals)
        if settings.initial_step > 0:
            opt.set_initial_step(settings.initial_step)
        self._opt = opt

    def initial_radius(self, moved: float | None) -> float:
        """The initial trust-region radius, N m, for a solve whose predecessor moved ``moved``.

        ``initial_step`` unless ``step_floor > 0`` and ``moved`` is given; then
        ``moved`` clipped to ``[step_floor, initial_step]`` (a non-finite
        ``moved`` gives ``initial_step``).
        """
        s = self.settings
        if not s.step_floor > 0 or moved is None or not math.isfinite(moved):
            return s.initial_step
        return float(min(max(moved, s.step_floor), s.initial_step))

    def _objective(self, z, grad):
        self._z[:] = z
        try:
            self._eval()
        except Exception as err:  # a bug in the cost, not a numerical failure: stop, then raise
            self._error = err
            self._opt.force_stop()
            return math.inf
        self._evals += 1
        cost = float(self._out[0])
        if not math.isfinite(cost):
            # a high finite value steers the quadratic model away from the region
            self._non_finite += 1
            return max(NON_FINITE_PENALTY, 1e3 * (1.0 + abs(self._best_cost)))
        if cost < self._best_cost:
            self._best_cost = cost
            self._best[:] = z
        return cost

    def evaluate(self, params: np.ndarray, z: np.ndarray) -> float:
        """Cost at z for params, through the same fast path the optimizer uses."""
        self._p[:] = params
        self._z[:] = z
        self._eval()
        return float(self._out[0])

    def solve(
        self,
        params: np.ndarray,
        z0: np.ndarray,
        deadline: float | None = None,
        carry: float | None = None,
    ) -> OptimizerResult:
        """Run LN_BOBYQA; the answer is the best point it evaluated.

        ``carry``: how far (inf-norm, N m) the previous solve of this problem
        moved from its warm start; with ``step_floor > 0`` it sets this solve's
        initial radius (:meth:`initial_radius`), else it is ignored. The
        result's ``carry`` is this solve's move.

        Success is NLopt's convergence (ftol, xtol, stopval); the eval cap, the
        deadline (NLopt's ``maxtime``, checked after each evaluation) and NLopt's
        errors (round-off limited, ...) are failures, with NLopt's reason in
        ``status``. A non-finite cost is given to NLopt as a high penalty
        (:data:`NON_FINITE_PENALTY`, or 1000 times the best cost if higher) and
        counted in ``n_non_finite``; the answer is never such a point.
        """
        import nlopt

        start = time.perf_counter()
        self._p[:] = params
        self._evals = self._non_finite = 0
        guess = np.asarray(z0, float)
        z0 = np.clip(guess, self._lb, self._ub)
        self._best[:] = z0
        self._best_cost = math.inf
        self._error = None
        timed_out = False
        if self.settings.step_floor > 0:
            self._opt.set_initial_step(self.initial_radius(carry))
        remaining = math.inf if deadline is None else deadline - start
        if remaining <= 0:
            status, success, timed_out = "deadline_reached", False, True
            self._objective(z0, None)
        else:
            self._opt.set_maxtime(0.0 if deadline is None else remaining)
            try:
                self._opt.optimize(z0)
                code = self._opt.last_optimize_result()
                timed_out = code == nlopt.MAXTIME_REACHED
                status = "deadline_reached" if timed_out else _NLOPT_STATUS.get(code, str(code))
                success = code in _CONVERGED
            except (nlopt.RoundoffLimited, nlopt.ForcedStop, RuntimeError) as err:
                # round-off or NLopt's own failure: the best point evaluated stands
                if self._error is not None:
                    raise RuntimeError(f"bobyqa: the cost raised {self._error!r}") from self._error
                log.debug("BOBYQA failed: %s", err)
                status, success = f"error: {type(err).__name__} {err}".strip(), False
            if self._error is not None:
                raise RuntimeError(f"bobyqa: the cost raised {self._error!r}") from self._error
        cost = self._best_cost
        if not math.isfinite(cost):  # nothing finite was evaluated
            cost, success, status = float("nan"), False, "non-finite cost"
        return OptimizerResult(
            self._best.copy(),
            cost,
            success,
            status,
            self._evals,
            time.perf_counter() - start,
            timed_out,
            self._non_finite,
            carry=float(np.max(np.abs(self._best - guess))) if guess.size else 0.0,
        )
