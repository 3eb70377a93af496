"""FATROP (through CasADi ``nlpsol``): the NMPC as a multiple-shooting NLP, stage by stage.

FATROP is an interior-point method for optimal control problems: it solves the
Newton systems of the NLP by a Riccati recursion over the stages instead of a
general sparse factorization. The NLP is the problem's multiple-shooting form
(:class:`~toolbox.controllers.optimizers.problem.Shooting`): the stages'
states and controls are the variables, the dynamics are equality constraints.
Each solve starts from the forward simulation of the guess (the NMPC's shifted
plan), so it keeps no state between solves.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from toolbox.config_loader import require
from toolbox.controllers.optimizers.base import Optimizer, OptimizerResult, Solver
from toolbox.controllers.optimizers.problem import Problem

log = logging.getLogger(__name__)

#: The objective is scaled so that its largest gradient entry at the guess is at most this
#: (IPOPT's gradient-based scaling, ``nlp_scaling_max_gradient``).
_MAX_GRADIENT = 100.0


@dataclass(frozen=True)
class FatropSettings:
    """FATROP options (``optimizer: fatrop``, block ``fatrop:``).

    Attributes
    ----------
    max_iter : int
        Iteration cap per solve.
    tol : float
        FATROP's convergence tolerance.
    structure_detection : {"manual", "auto"}
        Give FATROP the stage sizes (states, controls, constraints per stage)
        from the problem, or let CasADi detect them from the NLP's sparsity.
    warm_start : bool
        Start the interior point close to the guess (``warm_start_init_point``
        and ``mu_init`` 1e-4 instead of a barrier of 0.1).
    """

    max_iter: int = 100
    tol: float = 1e-8
    structure_detection: Literal["manual", "auto"] = "manual"
    warm_start: bool = True

    def build(self, ctx) -> Fatrop:
        """Optimizer ``fatrop``."""
        return Fatrop(self)

    def __post_init__(self):
        require(self.max_iter >= 1, "max_iter", f"must be >= 1, got {self.max_iter}")
        require(self.tol > 0, "tol", f"must be > 0, got {self.tol}")
        require(
            self.structure_detection in ("manual", "auto"),
            "structure_detection",
            f"expected manual or auto, got {self.structure_detection!r}",
        )
        require(
            ca.has_nlpsol("fatrop"),
            "structure_detection",
            f"this casadi build ({ca.__version__}) has no fatrop plugin",
        )


class Fatrop(Optimizer):
    """Interior-point optimization of the multiple-shooting NLP with FATROP (exact Hessian)."""

    name = "fatrop"

    def __init__(self, settings: FatropSettings | None = None):
        self.settings = FatropSettings() if settings is None else settings

    @property
    def uses(self) -> frozenset[str]:
        return frozenset({"shooting"})

    def setup(self, problem: Problem) -> FatropSolver:
        if problem.shooting is None:
            raise ValueError(
                "fatrop needs the problem's multiple-shooting form (Problem.shooting, given "
                "by the NMPC); got none"
            )
        return FatropSolver(problem, self.settings)


class FatropSolver(Solver):
    """FATROP bound to one problem.

    Variables ``w = [s_0, v_0, s_1, v_1, ..., s_{M-1}, v_{M-1}, s_M, ..., s_N]``;
    constraints ``s_{k+1} - F(s_k, v_k) = 0`` and ``s_0 = initial(P)``. The moves
    are the ``v_k``. With the problem's soft inequalities stage by stage
    (``Shooting.limits``), each state ``s_k``, k >= 1, has its slacks
    ``sigma_k >= 0`` (n_g) as controls of its stage after ``v_k``, the
    inequality constraints ``limits(s_k) - sigma_k <= 0`` (linear in the state
    for the NMPC's limits) and their cost ``l1 sum(sigma_k) + l2 sum(sigma_k^2)``.

    FATROP does not scale the problem; each solve scales the objective as IPOPT
    does by default, so that its largest gradient entry at the guess is at most
    100 (with limits the slacks' cost alone has a gradient of ``l1``, 1000 per deg
    by default, which otherwise keeps FATROP's dual infeasibility above ``tol``).
    """

    def __init__(self, problem: Problem, settings: FatropSettings):
        self.problem, self.settings = problem, settings
        shooting, soft = problem.shooting, problem.inequalities
        n, m, n_s, n_v = shooting.n_stages, shooting.n_controlled, shooting.n_s, shooting.n_v
        n_g = shooting.n_g
        p = ca.SX.sym("P", problem.n_p)
        stage_q = shooting.stage_params(p)
        z = ca.SX.sym("z", problem.n_z)
        zero = ca.DM.zeros(n_v)
        states, s_sim = [], shooting.initial(p)  # symbols, and the guess: z simulated
        variables, guess, sizes, n_u = [], [], [], []
        for k in range(n + 1):
            states.append(ca.SX.sym(f"s{k}", n_s))
            stage = [states[k]]
            guess.append(s_sim)
            if k < m:
                stage.append(ca.SX.sym(f"v{k}", n_v))
                guess.append(z[k * n_v : (k + 1) * n_v])
            if k > 0 and n_g:
                stage.append(ca.SX.sym(f"sigma{k}", n_g))
                guess.append(ca.fmax(shooting.limits(s_sim, stage_q[:, k - 1]), 0))
            variables.append(stage)
            sizes.append(sum(v.numel() for v in stage))
            n_u.append(sizes[-1] - n_s)
            if k < n:
                move_sim = z[k * n_v : (k + 1) * n_v] if k < m else zero
                s_sim, _ = shooting.stage(s_sim, move_sim, stage_q[:, k])
        # FATROP's order: per stage its dynamics (s_{k+1} - F), then its other constraints
        constraints, equality, cost = [], [], 0
        for k in range(n + 1):
            if k < n:
                move = variables[k][1] if k < m else zero
                s_next, rows = shooting.stage(states[k], move, stage_q[:, k])
                cost += ca.sumsqr(rows)
                constraints.append(states[k + 1] - s_next)
                equality += [True] * n_s
            if k == 0:
                constraints.append(states[0] - shooting.initial(p))
                equality += [True] * n_s
            elif n_g:
                slack = variables[k][-1]
                constraints.append(shooting.limits(states[k], stage_q[:, k - 1]) - slack)
                equality += [False] * n_g
                cost += soft.slack_cost(slack)
        w = ca.vertcat(*[v for stage in variables for v in stage])
        g = ca.vertcat(*constraints)
        offsets = np.cumsum([0, *sizes])
        self._move_index = np.concatenate(
            [np.arange(offsets[k] + n_s, offsets[k] + n_s + n_v) for k in range(m)]
        )
        slack_index = np.concatenate(
            [np.arange(offsets[k + 1] - n_g, offsets[k + 1]) for k in range(1, n + 1)]
        ).astype(int)
        self._guess = ca.Function("fatrop_guess", [z, p], [ca.vertcat(*guess)])
        s = settings
        fatrop = {"print_level": 0, "max_iter": s.max_iter, "tol": s.tol}
        if s.warm_start:
            fatrop.update({"mu_init": 1e-4, "bound_push": 1e-6, "bound_frac": 1e-6})
        options = {
            "expand": True,
            "print_time": False,
            "structure_detection": s.structure_detection,
            "fatrop": fatrop,
        }
        if s.structure_detection == "auto":
            options["equality"] = equality
        else:
            options.update({"N": n, "nx": [n_s] * (n + 1), "nu": n_u, "ng": [n_s] + [n_g] * n})
        # the objective's scale, as IPOPT's gradient-based scaling (FATROP has none)
        scale = ca.SX.sym("scale")
        self._gradient = ca.Function(
            "fatrop_gradient_norm", [w, p], [ca.norm_inf(ca.gradient(cost, w))]
        )
        nlp = {"x": w, "p": ca.vertcat(p, scale), "f": scale * cost, "g": g}
        self._solver = ca.nlpsol("nmpc_fatrop", "fatrop", nlp, options)
        n_w = w.numel()
        self._lbw, self._ubw = np.full(n_w, -np.inf), np.full(n_w, np.inf)
        self._lbw[self._move_index] = problem.lower
        self._ubw[self._move_index] = problem.upper
        self._lbw[slack_index] = 0.0
        self._lbg = np.where(equality, 0.0, -np.inf)

    def solve(
        self, params: np.ndarray, z0: np.ndarray, deadline: float | None = None, carry=None
    ) -> OptimizerResult:
        """Run FATROP from the forward simulation of ``z0``; success is FATROP's own.

        The deadline is checked before the solve only (FATROP has no iteration callback
        here): a solve that starts before it runs to its end.
        """
        start = time.perf_counter()
        lb, ub = self.problem.lower, self.problem.upper
        z0 = np.clip(np.asarray(z0, float), lb, ub)
        if deadline is not None and start >= deadline:
            cost = self.evaluate(params, z0)
            return OptimizerResult(z0, cost, False, "deadline_reached", 0, 0.0, True)
        w0 = self._guess(z0, params)
        try:
            scale = _MAX_GRADIENT / max(float(self._gradient(w0, params)), _MAX_GRADIENT)
            sol = self._solver(
                x0=w0, p=np.append(params, scale), lbx=self._lbw, ubx=self._ubw,
                lbg=self._lbg, ubg=0,
            )  # fmt: skip
        except RuntimeError as err:
            log.debug("FATROP failed: %s", err)
            return OptimizerResult(
                z0, float("nan"), False, f"error: {err}", 0, time.perf_counter() - start
            )
        stats = self._solver.stats()
        z = np.clip(np.asarray(sol["x"]).ravel()[self._move_index], lb, ub)
        return OptimizerResult(
            z,
            self.evaluate(params, z),  # the cost along the simulation, as the NMPC's
            bool(stats["success"]),
            str(stats.get("unified_return_status", stats.get("return_status", ""))),
            int(stats.get("iter_count", 0)),
            time.perf_counter() - start,
        )
