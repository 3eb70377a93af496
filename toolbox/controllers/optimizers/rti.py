"""Real-time iteration: one Gauss-Newton SQP iteration per sample, as one CasADi call.

As acados' SQP-RTI: each solve linearizes the least-squares cost around the
initial guess (the NMPC's shifted plan of the last sample), solves the
Gauss-Newton QP within the bounds and takes the step. The linearization, the
QP (a CasADi ``conic`` plugin from the casadi wheel) and the cost at the new
point are one CasADi Function, evaluated by one call from Python; compiled
parts (the Gauss-Newton function or the stage linearization, and the cost)
are C code from :mod:`toolbox.controllers.codegen`.

Two forms of the QP:

- ``condensed``: over the moves only (n_z variables), from the problem's
  Gauss-Newton function (``H = D'D``, ``g = D'r``), solved by a dense QP solver
  (``daqp`` by default, an active-set method that also takes general linear
  inequalities);
- ``multiple_shooting``: over the stages' states and moves (the problem's
  :class:`~toolbox.controllers.optimizers.problem.Shooting` form), linearized
  along the forward simulation of the guess and solved by HPIPM's Riccati
  recursion (its work grows linearly with the horizon instead of cubically
  with the moves). From a simulated guess the stage-wise QP has the condensed
  QP's solution, so both forms take the same step.

Soft inequalities (the NMPC's joint limits): the condensed form runs the
iterations of the SQP with limits (a QP in the moves and the slacks on a dense
plugin that takes general inequalities); the multiple-shooting form adds each
stage's slacks to its controls and its linearized rows to HPIPM's stage-wise
inequalities, and iterates on the exact-penalty objective.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from toolbox.config_loader import require
from toolbox.controllers.codegen import FAST_FLAGS, compile_function
from toolbox.controllers.optimizers.base import Optimizer, OptimizerResult, Solver
from toolbox.controllers.optimizers.problem import Problem, gauss_newton_from_residuals

#: Dense QP solvers of the casadi wheel the condensed form may use (``qp_solver``).
DENSE_QP_SOLVERS = ("daqp", "qpoases", "qrqp", "osqp", "proxqp")

_QP_OPTIONS = {
    "daqp": {},
    "qpoases": {"printLevel": "none"},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9}},
    "proxqp": {},
    "hpipm": {"hpipm": {"mode": "speed_abs"}},
}

#: Halvings of a step that does not lower the cost before the iteration gives up.
_BACKTRACKS = 8


@dataclass(frozen=True)
class RtiSettings:
    """Real-time iteration options (``optimizer: rti``, block ``rti:``).

    Attributes
    ----------
    formulation : {"condensed", "multiple_shooting"}
        The QP over the moves only (dense, small for few joints), or over the
        stages' states and moves solved by HPIPM's Riccati recursion (needs the
        problem's multiple-shooting form, which the NMPC gives).
    qp_solver : str
        The condensed form's dense QP solver, a casadi ``conic`` plugin: one of
        ``daqp``, ``qpoases``, ``qrqp``, ``osqp``, ``proxqp``.
        ``multiple_shooting`` always uses ``hpipm``.
    max_iter : int
        Gauss-Newton iterations per solve: 1 is the real-time iteration; more
        iterate towards the optimum within the same solve (up to the deadline).
    xtol : float
        Converged when no move of a step exceeds this, N m: such a step is
        taken if it lowers the cost, else the guess stands (no backtracking on
        round-off); with ``max_iter`` > 1 the iterations stop there.
    compile : bool
        Compile the parts of the iteration that CasADi can generate as C (the
        Gauss-Newton function or the stage linearization, and the cost; the QP
        solver is the plugin's own native code), cached on disk
        (:mod:`toolbox.controllers.codegen`).
    """

    formulation: Literal["condensed", "multiple_shooting"] = "condensed"
    qp_solver: str = "daqp"
    max_iter: int = 1
    xtol: float = 1e-4
    compile: bool = True

    def build(self, ctx) -> Rti:
        """Optimizer ``rti``."""
        return Rti(self)

    def __post_init__(self):
        require(
            self.formulation in ("condensed", "multiple_shooting"),
            "formulation",
            f"expected condensed or multiple_shooting, got {self.formulation!r}",
        )
        require(
            self.qp_solver in DENSE_QP_SOLVERS,
            "qp_solver",
            f"expected one of {', '.join(DENSE_QP_SOLVERS)}, got {self.qp_solver!r}",
        )
        plugin = "hpipm" if self.formulation == "multiple_shooting" else self.qp_solver
        require(
            ca.has_conic(plugin),
            "formulation" if plugin == "hpipm" else "qp_solver",
            f"this casadi build ({ca.__version__}) has no {plugin} QP plugin",
        )
        require(self.max_iter >= 1, "max_iter", f"must be >= 1, got {self.max_iter}")
        require(self.xtol > 0, "xtol", f"must be > 0, got {self.xtol}")


class Rti(Optimizer):
    """Real-time iteration (SQP-RTI) for least-squares costs with box-bounded moves.

    Each solve is ``max_iter`` (default one) Gauss-Newton iterations from the
    guess, each one CasADi call (linearization, QP, cost at the step). A step
    that does not lower the cost is halved (on the cost alone) up to 8 times.
    Success: an iteration that lowered the cost (status ``improved``: the
    real-time iteration did its job), a step below ``xtol`` (``converged``), or
    a guess already stationary. Failure: no decrease, a non-finite cost. The
    solver keeps no state between solves: the warm start is the guess itself.
    """

    name = "rti"

    def __init__(self, settings: RtiSettings | None = None):
        self.settings = RtiSettings() if settings is None else settings

    @property
    def uses(self) -> frozenset[str]:
        if self.settings.formulation == "multiple_shooting":
            return frozenset({"shooting"})
        return frozenset({"residuals", "gauss_newton", "shooting"})  # shooting: the objective

    def setup(self, problem: Problem) -> Solver:
        condensed = self.settings.formulation == "condensed"
        if problem.inequalities is not None and condensed:  # the iterations of the soft SQP
            return SoftRtiSolver(problem, self.settings)
        if not condensed:
            if problem.shooting is None:
                raise ValueError(
                    "rti with formulation: multiple_shooting needs the problem's "
                    "multiple-shooting form (Problem.shooting, given by the NMPC); got none"
                )
        elif problem.gauss_newton is None and problem.residuals is None:
            raise ValueError(
                "rti needs the cost's residuals (Problem.residuals or Problem.gauss_newton, "
                "given by the NMPC); got none"
            )
        return RtiSolver(problem, self.settings)


class RtiSolver(Solver):
    """The real-time iteration bound to one problem.

    Attributes
    ----------
    iteration_ : casadi.Function
        ``(z, P) -> (z_new, d, [J, J_new, predicted, max |d|])``: one
        Gauss-Newton iteration from ``z``: the new point, the QP's step, the
        objective (the cost, plus the penalty of soft inequalities in the
        multiple-shooting form) before and after the step, the decrease the
        Gauss-Newton model predicts and the step's largest move.
    cost_function_ : casadi.Function
        The objective as evaluated (compiled, or on the VM): stage by stage
        (:attr:`Problem.staged_objective`) when the problem has its multiple-shooting form.
    """

    def __init__(self, problem: Problem, settings: RtiSettings):
        self.problem, self.settings = problem, settings
        n_z, n_p = problem.n_z, problem.n_p
        objective = problem.staged_objective  # one stage in the generated C, not N
        self.cost_function_ = compile_function(objective) if settings.compile else objective
        # HPIPM crashes when called from an MX graph (casadi 3.8), not from an SX graph
        sym = ca.MX if settings.formulation == "condensed" else ca.SX
        z, p = sym.sym("z", n_z), sym.sym("P", n_p)
        lb, ub = ca.DM(problem.lower), ca.DM(problem.upper)
        if settings.formulation == "condensed":
            cost, step, predicted = self._condensed_qp(z, p)
        else:
            cost, step, predicted = self._shooting_qp(z, p)
        z_new = ca.fmin(ca.fmax(z + step, lb), ub)
        new_cost = self.cost_function_.call([z_new, p], False, True)[0]
        self.iteration_ = ca.Function(
            "rti_iteration",
            [z, p],
            [z_new, step, ca.vertcat(cost, new_cost, predicted, ca.mmax(ca.fabs(step)))],
            ["z", "P"],
            ["z_new", "d", "info"],
        )
        self._z, self._p = np.zeros(n_z), np.zeros(n_p)
        self._z_new, self._d, self._info = np.zeros(n_z), np.zeros(n_z), np.zeros(4)
        self._buffer, self._eval = self.iteration_.buffer()
        self._buffer.set_arg(0, memoryview(self._z))
        self._buffer.set_arg(1, memoryview(self._p))
        for i, out in enumerate((self._z_new, self._d, self._info)):
            self._buffer.set_res(i, memoryview(out))
        self._trial, self._trial_cost = np.zeros(n_z), np.zeros(1)
        self._cost_buffer, self._cost_eval = self.cost_function_.buffer()
        self._cost_buffer.set_arg(0, memoryview(self._trial))
        self._cost_buffer.set_arg(1, memoryview(self._p))
        self._cost_buffer.set_res(0, memoryview(self._trial_cost))

    def _condensed_qp(self, z: ca.MX, p: ca.MX) -> tuple[ca.MX, ca.MX, ca.MX]:
        """Cost, step and the decrease the model predicts, of the dense Gauss-Newton QP over
        the moves."""
        problem, s = self.problem, self.settings
        gn = problem.gauss_newton
        if gn is None:
            gn = gauss_newton_from_residuals(problem.residuals)
        if s.compile:
            gn = compile_function(gn, flags=FAST_FLAGS, hot=True)
        cost, half_grad, half_hess, _ = gn(z, p)
        n = problem.n_z
        qp = ca.conic(
            "rti_qp",
            s.qp_solver,
            {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity(0, n)},
            {**_QP_OPTIONS[s.qp_solver], "error_on_fail": False},
        )
        lb, ub = ca.DM(problem.lower), ca.DM(problem.upper)
        solution = qp(h=half_hess, g=half_grad, lbx=lb - z, ubx=ub - z)
        return cost, solution["x"], -2 * solution["cost"]

    def _shooting_qp(self, z: ca.SX, p: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """Objective, step and predicted decrease of the stage-wise Gauss-Newton QP (HPIPM).

        Variables ``[ds_0, u_0, ds_1, u_1, ..., ds_N]`` with ``u_k = dv_k`` (none
        from stage M on), ``ds_0 = 0``; equality rows ``A_k ds_k + B_k dv_k - ds_{k+1}
        = 0``. The Hessian blocks ``C_k'C_k`` and gradients ``C_k'r_k`` come from the
        stage residuals' Jacobian ``C_k`` along the simulated guess.

        With soft inequalities stage by stage (``Shooting.limits``), ``u_k`` also holds
        stage k's slacks ``sigma_k >= 0`` and, after its equality rows, the stage has
        the linearized rows ``c_k + L_k (A_k ds_k + B_k dv_k) - sigma_k <= 0`` (``c_k``,
        ``L_k``: the rows and their Jacobian at the simulated ``s_{k+1}``), with the
        slack cost ``l1 sum(sigma) + l2 sum(sigma^2)`` (half of it in HPIPM's
        objective, as the rest). The objective is the cost plus the penalty of the
        simulated rows.
        """
        problem, s = self.problem, self.settings
        shooting, soft = problem.shooting, problem.inequalities
        n, m, n_s, n_v = shooting.n_stages, shooting.n_controlled, shooting.n_s, shooting.n_v
        n_g = shooting.n_g
        state, move = ca.SX.sym("s", n_s), ca.SX.sym("v", n_v)
        q = ca.SX.sym("q", shooting.stage.nnz_in(2))
        s_next, rows = shooting.stage(state, move, q)
        sv = ca.vertcat(state, move)
        jac_s = ca.jacobian(s_next, sv)
        jac_r = ca.jacobian(rows, sv)
        outputs = [
            s_next,
            rows,
            ca.densify(jac_s),
            ca.mtimes(jac_r.T, jac_r),
            ca.mtimes(jac_r.T, rows),
        ]
        if n_g:
            limits = shooting.limits(s_next, q)
            outputs += [limits, ca.densify(ca.jacobian(limits, sv))]
        linear = ca.Function("rti_stage", [state, move, q], outputs)
        if s.compile:
            linear = compile_function(linear, flags=FAST_FLAGS, hot=True)
        stage_q = shooting.stage_params(p)
        x = shooting.initial(p)
        moves = ca.reshape(z, n_v, m)
        zero = ca.DM.zeros(n_v)
        cost, hessians, gradients, blocks, values = 0, [], [], [], []
        for k in range(n):
            move_k = moves[:, k] if k < m else zero
            # a call node, not N inlined copies of the stage (fast to build for many joints)
            x, rows_k, jac_k, hess_k, grad_k, *lim_k = linear.call(
                [x, move_k, stage_q[:, k]], False, True
            )
            cost += ca.sumsqr(rows_k)
            w = n_s + n_v if k < m else n_s  # the stage's states and moves
            hessians += [hess_k[:w, :w], soft.l2 * ca.DM.eye(n_g)] if n_g else [hess_k[:w, :w]]
            gradients += [grad_k[:w], 0.5 * soft.l1 * ca.DM.ones(n_g)] if n_g else [grad_k[:w]]
            slack_columns = -ca.DM.eye(n_g)
            block = [(jac_k[:, :w], ca.DM(n_s, n_g))]  # equality rows: [A_k B_k], no slack
            if n_g:
                values.append(lim_k[0])
                block.append((lim_k[1][:, :w], slack_columns))
            blocks.append(block)
        hessians.append(ca.SX(n_s, n_s))
        gradients.append(ca.SX.zeros(n_s))
        n_u = [n_v + n_g] * m + [n_g] * (n - m)
        sizes = [n_s + u for u in n_u] + [n_s]
        offsets = np.cumsum([0, *sizes]).tolist()
        n_w = offsets[-1]
        eye = -ca.DM.eye(n_s)
        rows_a, lba, uba = [], [], []
        for k, ((jac, no_slack), *limit) in enumerate(blocks):
            left, right = ca.SX(n_s, offsets[k]), ca.SX(n_s, n_w - offsets[k] - sizes[k] - n_s)
            rows_a.append(ca.horzcat(left, jac, no_slack, eye, right))
            lba.append(ca.DM.zeros(n_s))
            uba.append(ca.DM.zeros(n_s))
            if limit:
                lin, slack = limit[0]
                rest = ca.SX(n_g, n_w - offsets[k] - sizes[k])
                rows_a.append(ca.horzcat(ca.SX(n_g, offsets[k]), lin, slack, rest))
                lba.append(-ca.inf * ca.DM.ones(n_g))
                uba.append(-values[k])
        a = ca.vertcat(*rows_a)
        h = ca.diagcat(*hessians)
        ridge = 1e-10 * ca.DM.eye(n_w)  # the last stage's state block is otherwise zero
        h = h + ridge
        inf = ca.inf
        lbw, ubw = [], []
        lower, upper = problem.lower.reshape(m, n_v), problem.upper.reshape(m, n_v)
        for k in range(n + 1):
            fixed = k == 0
            lbw.append(ca.DM.zeros(n_s) if fixed else -inf * ca.DM.ones(n_s))
            ubw.append(ca.DM.zeros(n_s) if fixed else inf * ca.DM.ones(n_s))
            if k < m:
                lbw.append(ca.DM(lower[k]) - moves[:, k])
                ubw.append(ca.DM(upper[k]) - moves[:, k])
            if k < n and n_g:
                lbw.append(ca.DM.zeros(n_g))
                ubw.append(inf * ca.DM.ones(n_g))
        qp = ca.conic(
            "rti_hpipm",
            "hpipm",
            {"h": h.sparsity(), "a": a.sparsity()},
            {
                **_QP_OPTIONS["hpipm"],
                "error_on_fail": False,
                "N": n,
                "nx": [n_s] * (n + 1),
                "nu": [*n_u, 0],
                "ng": [n_g] * n + [0],
            },
        )
        solution = qp(
            h=h, g=ca.vertcat(*gradients), a=a, lba=ca.vertcat(*lba), uba=ca.vertcat(*uba),
            lbx=ca.vertcat(*lbw), ubx=ca.vertcat(*ubw), x0=ca.DM.zeros(n_w),
            lam_x0=ca.DM.zeros(n_w), lam_a0=ca.DM.zeros(a.size1()),
        )  # fmt: skip
        w = solution["x"]
        step = ca.vertcat(*[w[offsets[k] + n_s : offsets[k] + n_s + n_v] for k in range(m)])
        merit = cost + (soft.penalty(ca.vertcat(*values)) if n_g else 0)
        return merit, step, merit - cost - 2 * solution["cost"]

    def _cost(self, z) -> float:
        self._trial[:] = z
        self._cost_eval()
        return float(self._trial_cost[0])

    def evaluate(self, params: np.ndarray, z: np.ndarray) -> float:
        """Cost at z for params, on the compiled cost when it is."""
        self._p[:] = params
        return self._cost(z)

    def solve(
        self, params: np.ndarray, z0: np.ndarray, deadline: float | None = None, carry=None
    ) -> OptimizerResult:
        """Up to ``max_iter`` Gauss-Newton iterations from ``z0`` (the deadline checked
        before each); the answer is the last iterate that lowered the cost."""
        start = time.perf_counter()
        s = self.settings
        self._p[:] = params
        lb, ub = self.problem.lower, self.problem.upper
        z = np.minimum(np.maximum(z0, lb), ub)  # np.clip costs 5 us more
        cost, success, status, iters, timed_out = math.nan, False, "max_iter_reached", 0, False
        round_off = 64 * np.finfo(float).eps
        for iters in range(1, s.max_iter + 1):  # noqa: B007 - iters is reported
            if deadline is not None and time.perf_counter() >= deadline:
                status, timed_out, iters = "deadline_reached", True, iters - 1
                if iters == 0:
                    cost = self._cost(z)
                break
            self._z[:] = z
            self._eval()
            cost, trial, predicted, largest = self._info.tolist()
            if not math.isfinite(cost):
                success, status = False, "non-finite cost"
                break
            if not predicted > round_off * abs(cost):
                success, status = True, "stationary"
                break
            small_step = largest <= s.xtol
            if math.isfinite(trial) and trial < cost:
                z, cost = self._z_new.copy(), trial
                success, status = True, "improved"
            elif small_step:  # at the optimum to round-off: the guess stands
                success, status = True, "converged"
                break
            else:
                found = self._backtrack(z, cost)
                if found is None:
                    success, status = False, "no decrease"
                    break
                z, cost = found
                success, status = True, "improved (step halved)"
            if s.max_iter > 1 and small_step:
                status = "converged"
                break
        elapsed = time.perf_counter() - start
        return OptimizerResult(z, cost, success, status, iters, elapsed, timed_out)

    def _backtrack(self, z: np.ndarray, cost: float) -> tuple[np.ndarray, float] | None:
        """The first of the halved steps ``z + d / 2**i`` that lowers the cost, or None."""
        lb, ub = self.problem.lower, self.problem.upper
        alpha = 1.0
        for _ in range(_BACKTRACKS):
            alpha *= 0.5
            trial_z = np.clip(z + alpha * self._d, lb, ub)
            trial = self._cost(trial_z)
            if math.isfinite(trial) and trial < cost:
                return trial_z, trial
        return None


class SoftRtiSolver(Solver):
    """Real-time iterations on a problem with soft inequalities (the NMPC's joint limits).

    ``max_iter`` iterations of the Gauss-Newton SQP with a QP in the moves and the
    slacks per iteration (:class:`~toolbox.controllers.optimizers.sqp.SoftSqpSolver`,
    the condensed form); as in :class:`RtiSolver`, iterations that lower the exact
    penalty objective count as success (status ``improved``). The multiple-shooting
    form takes the inequalities in its own QP (:class:`RtiSolver`).
    """

    def __init__(self, problem: Problem, settings: RtiSettings):
        from toolbox.controllers.optimizers.slack_qp import QP_SOLVERS
        from toolbox.controllers.optimizers.sqp import SoftSqpSolver, SqpSettings

        if settings.qp_solver not in QP_SOLVERS:
            raise ValueError(
                f"rti with soft limits needs a QP with general inequalities, one of "
                f"{', '.join(QP_SOLVERS)}; got qp_solver {settings.qp_solver!r}"
            )
        self.problem, self.settings = problem, settings
        sqp = SqpSettings(
            max_iter=settings.max_iter, xtol=settings.xtol, compile=settings.compile,
            qp_solver=settings.qp_solver,
        )  # fmt: skip
        self._sqp = SoftSqpSolver(problem, sqp)

    def evaluate(self, params: np.ndarray, z: np.ndarray) -> float:
        return self._sqp.evaluate(params, z)

    def solve(self, params, z0, deadline=None, carry=None) -> OptimizerResult:
        result = self._sqp.solve(params, z0, deadline)
        if result.success or result.status != "max_iter_reached":
            return result
        start = self._sqp.evaluate(params, np.clip(z0, self.problem.lower, self.problem.upper))
        if math.isfinite(result.cost) and result.cost < start:
            result.success, result.status = True, "improved"
        return result
