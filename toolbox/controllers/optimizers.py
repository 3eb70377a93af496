"""Optimizers behind one interface: minimize a CasADi cost ``J(z, P)`` over box-bounded ``z``.

The NMPC owns the cost; an optimizer only minimizes it. ``setup`` is called
once per controller (nothing is rebuilt per step); ``solve`` once per step
with the step's parameter vector ``P`` and an initial guess ``z0``.
"""

from __future__ import annotations

import logging
import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from toolbox.config_loader import require
from toolbox.controllers.codegen import FAST_FLAGS, compile_function

log = logging.getLogger(__name__)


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
        Cost evaluations (BOBYQA) or iterations (IPOPT).
    solve_time : float
        Wall time in s.
    """

    z: np.ndarray
    cost: float
    success: bool
    status: str
    n_evals: int
    solve_time: float


class Optimizer(ABC):
    """Minimizes ``cost(z, P)`` subject to ``lb <= z <= ub``."""

    name: str = ""
    wants_residuals: bool = False
    """True if the optimizer uses the least-squares form: the NMPC then calls
    :meth:`set_residuals` before :meth:`setup`."""

    wants_gauss_newton: bool = False
    """True if the optimizer uses the NMPC's structure-aware Gauss-Newton function: the
    NMPC then calls :meth:`set_gauss_newton` (after :meth:`set_residuals`) before :meth:`setup`."""

    def set_residuals(self, residuals: ca.Function) -> None:  # noqa: B027 - optional hook
        """Take residuals ``r(z, P)`` with ``cost(z, P) == sum(r**2)`` (optional hook)."""

    def set_gauss_newton(self, function: ca.Function) -> None:  # noqa: B027 - optional hook
        """Take ``(z, P) -> (J, g, H, d)`` (:meth:`NMPC.gauss_newton_function`, optional hook)."""

    @abstractmethod
    def setup(self, cost: ca.Function, lb: np.ndarray, ub: np.ndarray) -> None:
        """Prepare for a cost Function with inputs (z[n_z], P[n_P]) and a scalar output."""

    @abstractmethod
    def solve(self, params: np.ndarray, z0: np.ndarray) -> OptimizerResult:
        """Minimize for the parameter vector ``params`` from the initial guess ``z0``."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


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
    compile: bool = True

    def __post_init__(self):
        for key in ("xtol_rel", "ftol_rel", "xtol_abs", "initial_step"):
            require(getattr(self, key) >= 0, key, f"must be >= 0, got {getattr(self, key)}")
        require(self.max_evals >= 1, "max_evals", f"must be >= 1, got {self.max_evals}")


class Bobyqa(Optimizer):
    """Derivative-free bound-constrained optimization (NLopt LN_BOBYQA), the paper's choice.

    The cost is evaluated through a CasADi function buffer: one call with
    preallocated arrays, no per-call argument conversion.
    """

    name = "bobyqa"

    def __init__(self, settings: BobyqaSettings | None = None):
        self.settings = BobyqaSettings() if settings is None else settings

    def setup(self, cost: ca.Function, lb: np.ndarray, ub: np.ndarray) -> None:
        import nlopt

        n_z = cost.nnz_in(0)
        self._lb, self._ub = np.asarray(lb, float), np.asarray(ub, float)
        self._z = np.zeros(n_z)
        self._p = np.zeros(cost.nnz_in(1))
        self._out = np.zeros(1)
        self.function_ = compile_function(cost) if self.settings.compile else cost
        self._buffer, self._eval = self.function_.buffer()
        self._buffer.set_arg(0, memoryview(self._z))
        self._buffer.set_arg(1, memoryview(self._p))
        self._buffer.set_res(0, memoryview(self._out))
        self._evals = 0
        opt = nlopt.opt(nlopt.LN_BOBYQA, n_z)
        opt.set_lower_bounds(self._lb)
        opt.set_upper_bounds(self._ub)
        opt.set_min_objective(self._objective)
        s = self.settings
        opt.set_xtol_rel(s.xtol_rel)
        opt.set_ftol_rel(s.ftol_rel)
        opt.set_xtol_abs(s.xtol_abs)
        opt.set_maxeval(s.max_evals)
        if s.initial_step > 0:
            opt.set_initial_step(s.initial_step)
        self._opt = opt

    def _objective(self, z, grad):
        self._z[:] = z
        self._eval()
        self._evals += 1
        return float(self._out[0])

    def evaluate(self, params: np.ndarray, z: np.ndarray) -> float:
        """Cost at z for params, through the same fast path the optimizer uses."""
        self._p[:] = params
        return self._objective(z, None)

    def solve(self, params: np.ndarray, z0: np.ndarray) -> OptimizerResult:
        import nlopt

        start = time.perf_counter()
        self._p[:] = params
        self._evals = 0
        z0 = np.clip(z0, self._lb, self._ub)
        try:
            z = self._opt.optimize(z0)
            cost = self._opt.last_optimum_value()
            code = self._opt.last_optimize_result()
            status = _NLOPT_STATUS.get(code, str(code))
            success = code > 0 and code != nlopt.MAXEVAL_REACHED
        except (nlopt.RoundoffLimited, RuntimeError, ValueError) as err:
            # NLopt raises on round-off or internal errors; keep the initial guess
            log.debug("BOBYQA failed: %s", err)
            z, cost, status, success = z0, self.evaluate(params, z0), f"error: {err}", False
        return OptimizerResult(
            np.asarray(z, float),
            float(cost),
            success,
            status,
            self._evals,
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


_NLOPT_STATUS = {
    1: "success",
    2: "stopval_reached",
    3: "ftol_reached",
    4: "xtol_reached",
    5: "maxeval_reached",
    6: "maxtime_reached",
}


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
        (the cost is a sum of squares; needs an NMPC, which provides them),
        the exact Hessian by algorithmic differentiation, or L-BFGS.
    compile : bool
        With ``gauss-newton`` and an NMPC: cost, gradient and Hessian from the
        NMPC's structure-aware Gauss-Newton function, compiled to C (fast to
        compile, cached on disk; CasADi's virtual machine when no compiler works).
        Else IPOPT differentiates the expanded cost on the VM.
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
        self._residuals = None
        self._gauss_newton = None

    @property
    def wants_residuals(self) -> bool:
        return self.settings.hessian == "gauss-newton"

    @property
    def wants_gauss_newton(self) -> bool:
        return self.settings.hessian == "gauss-newton" and self.settings.compile

    def set_residuals(self, residuals: ca.Function) -> None:
        self._residuals = residuals

    def set_gauss_newton(self, function: ca.Function) -> None:
        """Take ``(z, P) -> (J, g, H, d)`` (see :class:`Sqp`), used with ``compile``."""
        self._gauss_newton = function

    def setup(self, cost: ca.Function, lb: np.ndarray, ub: np.ndarray) -> None:
        z = ca.SX.sym("z", cost.nnz_in(0))
        p = ca.SX.sym("P", cost.nnz_in(1))
        s = self.settings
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
        self._lb, self._ub = np.asarray(lb, float), np.asarray(ub, float)
        if self.wants_gauss_newton and self._gauss_newton is not None:
            self._setup_compiled(cost, options)
            return
        if s.hessian == "gauss-newton":
            if self._residuals is None:
                raise ValueError(
                    "IPOPT with hessian='gauss-newton' needs the cost's residuals "
                    "(set_residuals, done by the NMPC); got none"
                )
            options["hess_lag"] = _gauss_newton_hessian(self._residuals, z, p)
        self._solver = ca.nlpsol("nmpc_ipopt", "ipopt", {"x": z, "p": p, "f": cost(z, p)}, options)

    def _setup_compiled(self, cost: ca.Function, options: dict) -> None:
        """IPOPT on compiled cost, gradient ``2 D'r`` and Gauss-Newton Hessian ``2 D'D``."""
        # finite differences only so that CasADi can build (unused) derivative functions
        fd = {"enable_fd": True}
        cost_c = compile_function(cost, options=fd)
        gn = compile_function(self._gauss_newton, flags=FAST_FLAGS, options=fd)
        z, p = ca.MX.sym("z", cost.nnz_in(0)), ca.MX.sym("P", cost.nnz_in(1))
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
        self._solver = ca.nlpsol(
            "nmpc_ipopt", "ipopt", {"x": z, "p": p, "f": cost_c(z, p)}, options
        )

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
    """

    max_iter: int = 30
    xtol: float = 1e-4
    ftol_rel: float = 1e-10
    model_tol: float = 1e-2
    compile: bool = True

    def __post_init__(self):
        require(self.max_iter >= 1, "max_iter", f"must be >= 1, got {self.max_iter}")
        require(self.xtol > 0, "xtol", f"must be > 0, got {self.xtol}")
        require(self.ftol_rel >= 0, "ftol_rel", f"must be >= 0, got {self.ftol_rel}")
        require(self.model_tol >= 0, "model_tol", f"must be >= 0, got {self.model_tol}")


class Sqp(Optimizer):
    """Gauss-Newton SQP with box constraints for least-squares costs (fast gradient-based path).

    Each iteration minimizes the Gauss-Newton model ``|r + D d|^2`` within the
    bounds (a dense box-constrained QP of n_z variables, solved by a primal
    active-set method in numpy) and backtracks along the step until the cost
    decreases enough (Armijo). Needs the cost's residuals: the NMPC hands over
    a structure-aware function of cost, gradient and Gauss-Newton Hessian
    (:meth:`toolbox.controllers.nmpc.NMPC.gauss_newton_function`); given only
    residuals (:meth:`set_residuals`), it differentiates them itself.
    ``n_evals`` counts iterations.
    """

    name = "sqp"
    wants_residuals = True
    wants_gauss_newton = True

    def __init__(self, settings: SqpSettings | None = None):
        self.settings = SqpSettings() if settings is None else settings
        self._residuals = None
        self._gauss_newton = None

    def set_residuals(self, residuals: ca.Function) -> None:
        self._residuals = residuals

    def set_gauss_newton(self, function: ca.Function) -> None:
        """Take ``(z, P) -> (J, g, H, d)``: cost ``r'r``, ``D'r``, ``D'D`` with ``D = dr/dz``,
        and the unconstrained step ``d = -H^-1 g`` (:meth:`NMPC.gauss_newton_function`)."""
        self._gauss_newton = function

    def setup(self, cost: ca.Function, lb: np.ndarray, ub: np.ndarray) -> None:
        n_z, n_p = cost.nnz_in(0), cost.nnz_in(1)
        gn = self._gauss_newton
        if gn is None:
            if self._residuals is None:
                raise ValueError(
                    "the sqp optimizer needs the cost's residuals (set_residuals or "
                    "set_gauss_newton, done by the NMPC); got none"
                )
            gn = _gauss_newton_function(self._residuals)
        if self.settings.compile:
            self.cost_function_ = compile_function(cost)
            self.gauss_newton_function_ = compile_function(gn, flags=FAST_FLAGS)
        else:
            self.cost_function_, self.gauss_newton_function_ = cost, gn
        self._lb, self._ub = np.asarray(lb, float), np.asarray(ub, float)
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

    def _linearize(self, z) -> float:
        self._z[:] = z
        self._gn_eval()
        return float(self._c[0])

    def solve(self, params: np.ndarray, z0: np.ndarray) -> OptimizerResult:
        start = time.perf_counter()
        s = self.settings
        self._p[:] = params
        lb, ub = self._lb, self._ub
        z = np.clip(np.asarray(z0, float), lb, ub)
        cost = self._linearize(z)
        success, status, iters = False, "max_iter_reached", 0
        # g, H and the Newton step are read from the output buffers before the next
        # linearization overwrites them (no copies: about 1 us per numpy call counts here)
        g, h = self._g, self._hess
        for iters in range(1, s.max_iter + 1):  # noqa: B007 - iters is reported
            if not math.isfinite(cost):
                status = "non-finite cost"
                break
            d, lo, hi = self._newton, lb - z, ub - z
            slope = float(g @ d)  # half the directional derivative of the cost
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
                alpha *= 0.5
                if alpha < 1e-6 or small_step:
                    break
                z_new = np.clip(z + alpha * d, lb, ub)
                trial = self._cost(z_new)
            if alpha < 1e-6 or (small_step and alpha < 1.0):
                success, status = True, "no further decrease"  # stationary to round-off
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
        return OptimizerResult(z, cost, success, status, iters, time.perf_counter() - start)


def _gauss_newton_function(residuals: ca.Function) -> ca.Function:
    """``(z, P) -> (r'r, D'r, D'D, d)`` from SX residuals (generic, slow to compile)."""
    z = ca.SX.sym("z", residuals.nnz_in(0))
    p = ca.SX.sym("P", residuals.nnz_in(1))
    from toolbox.controllers.nmpc import _with_newton_step

    r = residuals(z, p)
    d = ca.jacobian(r, z)
    return _with_newton_step("gauss_newton", z, p, ca.sumsqr(r), d.T @ r, d.T @ d)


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
