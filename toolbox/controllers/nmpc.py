"""Nonlinear MPC on torque moves with a parallel reference model for offset correction.

SPEC section 4, in its internal-model form. Decision variables
``z = [dtau(k|k), ..., dtau(k+M-1|k)]`` (M moves of n_u torques, N m); after
step M the torque is held. The cost of
a candidate z, predicted from the reference model's state (or the measured
state x(k), ``prediction_start``):

    J = sum_j rho . dtau(k+j)^2
      + sum_{i=1..N} lambda . s_t (th(k+i|k) + e(k) - r(k+i))^2
                   + lambda_d . s_c (th(k+i|k) - th(k+i-1|k))^2

where ``s_t`` and ``s_c`` are 1 for angles in rad and (180/pi)^2 for degrees
(``tracking_unit``, ``change_unit``), and e(k) = measured angles minus the
reference model's. The predicted torques are clipped to the torque bounds,
as the actuators saturate; the moves are box-bounded. The CasADi functions
are built in :mod:`toolbox.controllers.nmpc_problem`.

With ``offset: disturbance_observer`` the model is augmented with constant
input disturbances (:mod:`toolbox.controllers.offset_free`), the prediction
starts from the estimate [x, d] the controller is given (an EKF's), and there
is no parallel model and no e(k).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from toolbox.controllers.base import Controller, Solution
from toolbox.controllers.nmpc_problem import (
    best_candidate,
    build_cost,
    build_gauss_newton,
    build_residuals,
    build_shooting,
    shifted_moves,
)
from toolbox.controllers.nmpc_settings import NMPCSettings
from toolbox.controllers.offset_free import InputDisturbanceModel
from toolbox.controllers.optimizers import Optimizer, Problem, Solver
from toolbox.predictors.base import Predictor

__all__ = ["NMPC", "NMPCSettings"]


class NMPC(Controller):
    """The paper's NMPC on any predictor and any optimizer.

    The constructor stores and checks its arguments; :meth:`build` (called by
    :meth:`reset` when needed) builds the problem and binds the optimizer to it.

    Parameters
    ----------
    predictor : Predictor
        Prediction (and reference) model ``x_next = f(x, u, p)``; with
        ``offset: disturbance_observer`` :attr:`predictor` is it augmented with
        the input disturbances, and the states given to the hooks are [x, d].
    optimizer : Optimizer
        Minimizes the cost; not changed (``optimizer.setup`` returns this
        NMPC's own solver), so one optimizer can serve several NMPCs.
    settings : NMPCSettings, optional
        Horizons, weights, bounds; per-signal None fields are sized from the
        predictor and ``input_limits`` (the sized copy is :attr:`settings_`).
    output_index : tuple of int, optional
        Indices of the controlled outputs in the state. Default: the
        predictor's ``output_index`` if it has one, else the first n_x // 2
        states (the angles of a mechanical state ``[q, dq]``).
    input_limits : pair of array_like (n_u,), optional
        The plant's actuator limits ``(lo, hi)`` in N m, the default torque
        bounds (and, through them, move bounds).
    time_budget : float, optional
        Wall time per control step, s (see :class:`Controller`): the solve
        stops at the deadline and applies the best plan found so far.
    input_delay : {0, 1}
        Samples between computing an input and its application (1: the loop's
        ``delay: one_sample``). With 1 the NMPC plans for it: the input of the
        coming sample is the one committed last step, so the prediction starts
        from the state one sample ahead under it, the moves act from the sample
        after (``preview`` is N + 1), and the reference models step with the
        input the plant actually had.

    A non-finite prediction never propagates: a reference model whose state
    goes non-finite restarts from the measured state, a solve whose cost is not
    finite falls back to the best finite candidate (else holds the torque); each
    is counted (``diagnostics()["non_finite"]``, per step) and recorded as a
    ``{"type": "non_finite", ...}`` event when a run of such steps begins.

    Attributes
    ----------
    settings_ : NMPCSettings
        The settings with every per-signal value filled in.
    solver_ : Solver or None
        The optimizer bound to this NMPC's problem, None until :meth:`build`.
    """

    def __init__(
        self,
        predictor: Predictor,
        optimizer: Optimizer,
        settings: NMPCSettings | None = None,
        output_index: tuple[int, ...] | None = None,
        input_limits=None,
        time_budget: float | None = None,
        input_delay: int = 0,
    ):
        if not isinstance(optimizer, Optimizer):
            raise TypeError(f"optimizer must be an Optimizer, got {type(optimizer).__name__}")
        self.optimizer = optimizer
        self.settings = NMPCSettings() if settings is None else settings
        self.input_limits = input_limits
        if time_budget is not None and not time_budget > 0:
            raise ValueError(f"time_budget must be > 0 s or None, got {time_budget}")
        self.time_budget = None if time_budget is None else float(time_budget)
        if output_index is None:
            output_index = getattr(predictor, "output_index", None)
        if output_index is None:
            output_index = tuple(range(predictor.n_x // 2))
        self.output_index = tuple(int(i) for i in output_index)
        self.disturbance_observer = self.settings.offset == "disturbance_observer"
        if self.disturbance_observer:  # predicts [x, d] with d held (docs/offset_free.md)
            predictor = InputDisturbanceModel(predictor)
        self.predictor = predictor
        if not self.output_index or not all(0 <= i < predictor.n_x for i in self.output_index):
            raise ValueError(
                f"output_index must be indices into the {predictor.n_x} states, "
                f"got {list(self.output_index)}"
            )
        self.n_u, self.n_y = predictor.n_u, len(self.output_index)
        self.dt = predictor.dt
        self.settings_ = self.settings.sized(self.n_u, self.n_y, input_limits)
        if input_delay not in (0, 1):
            raise ValueError(f"input_delay must be 0 or 1 samples, got {input_delay!r}")
        self.input_delay = int(input_delay)
        self.preview = self.settings_.horizon + self.input_delay
        self.solver_: Solver | None = None
        self._residuals: ca.Function | None = None
        self._cost: ca.Function | None = None
        self._models: list[tuple[np.ndarray, np.ndarray]] | None = None  # None until reset

    # -- problem -------------------------------------------------------------
    @property
    def n_z(self) -> int:
        """Number of decision variables, M * n_u."""
        return self.settings_.control_horizon * self.n_u

    def pack(self, x, u_prev, offset, ref_future, params) -> np.ndarray:
        """Parameter vector P of the cost: [x (n_x), u_prev (n_u), e (n_y), r (N*n_y), p (n_p)]."""
        parts = (x, u_prev, offset, ref_future, params)
        return np.concatenate([np.asarray(part, float).ravel() for part in parts])

    def residual_function(self) -> ca.Function:
        """Residuals ``r(z, P)`` with ``J(z, P) = sum(r**2)`` (built on first use).

        Rows: sqrt(rho) dtau per move, then per prediction step sqrt(lambda s_t)
        times the tracking errors and sqrt(lambda_d s_c) times the changes.
        """
        if self._residuals is None:
            self._residuals = build_residuals(self.predictor, self.settings_, self.output_index)
        return self._residuals

    @property
    def cost_function(self) -> ca.Function:
        """The cost ``J(z, P)``, the sum of squares of the residuals (built on first use)."""
        if self._cost is None:
            self._cost = build_cost(self.residual_function())
        return self._cost

    def gauss_newton_function(self) -> ca.Function:
        """Cost, gradient, Gauss-Newton Hessian and step ``(z, P) -> (J, g, H, d)``, built anew
        on each call (see :func:`toolbox.controllers.nmpc_problem.build_gauss_newton`)."""
        return build_gauss_newton(self.predictor, self.settings_, self.output_index)

    def problem(self, parts=frozenset({"residuals", "gauss_newton"})) -> Problem:
        """The optimization problem, with the optional ``parts`` of it (see ``Optimizer.uses``)."""
        s, ms = self.settings_, "shooting" in parts
        move_max = np.tile(np.asarray(s.move_max, float), s.control_horizon)
        return Problem(
            cost=self.cost_function,
            lower=-move_max,
            upper=move_max,
            residuals=self.residual_function() if "residuals" in parts else None,
            gauss_newton=self.gauss_newton_function() if "gauss_newton" in parts else None,
            shooting=build_shooting(self.predictor, s, self.output_index) if ms else None,
        )

    def build(self) -> NMPC:
        """Build the problem with the parts the optimizer uses and bind the optimizer to it."""
        if self.solver_ is None:
            self.solver_ = self.optimizer.setup(self.problem(self.optimizer.uses))
            if self.time_budget is not None:
                self.solver_.prepare_deadlines()
        return self

    def cost(self, z, x, u_prev, offset, ref_future, params) -> float:
        """Numeric cost of moves z (n_z,) for the given state, offset and future references."""
        return float(self.cost_function(z, self.pack(x, u_prev, offset, ref_future, params)))

    # -- controller hooks ----------------------------------------------------
    def reset(self, x0, u0=None) -> None:
        self.build()
        self._u_prev = np.zeros(self.n_u) if u0 is None else np.asarray(u0, float).copy()
        self._applied = self._u_prev.copy()  # the input the plant holds in the current sample
        params = np.asarray(self.predictor.default_params(), float)
        if self.disturbance_observer:
            x0 = self.predictor.augment(x0)  # a plant state starts with d = 0
        # reference models (params, state), one per params kept at the last commit, the plan's first
        self._models = [(params, np.asarray(x0, float).copy())]
        self._offset = np.zeros(self.n_y)
        self._x = np.asarray(x0, float).copy()
        self._plan = np.tile(self._u_prev, self.settings_.control_horizon)
        self._started = False
        self._k = -1  # index of the current step (observe advances it)
        self._events: list[dict] = []
        self._non_finite = 0  # non-finite events of the current step
        self._flagged: dict[str, int] = {}  # kind -> last step with such an event
        self._timed_out = False
        # params -> how far its last committed-step solve moved; this step's solves (scratch)
        self._moved: dict[bytes, float] = {}
        self._moving: dict[bytes, float] = {}

    def _check_reset(self) -> None:
        if self._models is None:
            raise RuntimeError(f"{self!r}: call reset(x0) first")

    def observe(self, x) -> None:
        """Step the reference models with the last applied torque and form e(k)."""
        self._check_reset()
        self._x = self._checked_state(x)
        self._k += 1
        self._non_finite = 0
        if self._started and not self.disturbance_observer:
            self._models = [(p, self.predictor.step(s, self._applied, p)) for p, s in self._models]
            bad = [p for p, state in self._models if not np.all(np.isfinite(state))]
            if bad and np.all(np.isfinite(self._x)):
                # restart them from the measurement rather than fail every later solve
                self._models = [
                    (p, self._x.copy() if not np.all(np.isfinite(state)) else state)
                    for p, state in self._models
                ]
                self._flag("reference_model", len(bad), params=[p.tolist() for p in bad])
        self._started = True
        self._offset = self._offset_of(self._models[0][1])

    def reference_state(self, params) -> np.ndarray:
        """State (n_x,) of the reference model for ``params``.

        Each parameter vector kept at the last commit (the committed plan's and
        its :attr:`Solution.tracked_params`, a robust wrapper's scenarios) has
        its own parallel model; any other starts from the model of the committed
        plan (an adaptive wrapper's updated gain).
        """
        self._check_reset()
        params = np.asarray(params, float)
        for p, state in self._models:
            if np.array_equal(p, params):
                return state
        return self._models[0][1]

    def _checked_state(self, x) -> np.ndarray:
        """``x`` as an array; with the disturbance observer it must hold [x, d] (n_x + n_u,)."""
        if self.disturbance_observer:
            return self.predictor.check_estimate(x)
        return np.asarray(x, float)

    def _offset_of(self, model_state) -> np.ndarray:
        if not self.settings_.offset_correction or self.disturbance_observer:
            return np.zeros(self.n_y)
        index = list(self.output_index)
        return self._x[index] - model_state[index]

    def solve(self, x, ref, params, warm_plan=None, deadline=None) -> Solution:
        """Optimize the moves; ``ref`` has shape (preview + 1, n_y), row i = r(k + i), in rad.

        ``deadline`` (absolute :func:`time.perf_counter` time; None: ``time_budget``
        from now, or no limit) stops the optimizer with the best plan found so
        far. Changes no state (see :class:`~toolbox.controllers.base.Controller`).
        """
        self._check_reset()
        start = time.perf_counter()
        if deadline is None:
            deadline = self.deadline(start)
        ref = np.asarray(ref, float)
        if ref.shape != (self.preview + 1, self.n_y):
            raise ValueError(
                f"ref must have shape ({self.preview + 1}, {self.n_y}), got {ref.shape}"
            )
        s = self.settings_
        params = np.asarray(params, float)
        model_state = self.reference_state(params)
        start_state = model_state if s.prediction_start == "model" else x
        if self.disturbance_observer:  # from the estimate, d held over the horizon
            start_state = self._checked_state(x)
        if self.input_delay:  # the coming sample's input is decided: start one sample ahead
            start_state = self.predictor.step(start_state, self._u_prev, params)
        offset = self._offset_of(model_state)
        packed = self.pack(start_state, self._u_prev, offset, ref[1 + self.input_delay :], params)
        z0 = self._initial_guess(self._plan if warm_plan is None else warm_plan)
        result = self._optimize(packed, z0, deadline, params.tobytes())
        z, cost = result.z, result.cost
        finite = np.isfinite(cost) and np.all(np.isfinite(z))
        if not (finite and (result.success or result.timed_out)):
            # a plan stopped at the deadline is the best found so far; a failed one is
            # compared with the warm start and with holding the torque
            fast = deadline is not None  # under a budget: the solver's (compiled) cost
            z, cost = self._best_fallback(packed, [z, z0, np.zeros(self.n_z)], fast)
        u = np.clip(self._u_prev + z[: self.n_u], s.torque_min, s.torque_max)
        return Solution(
            u=u,
            params=params,
            cost=cost,
            success=bool(result.success),
            status=result.status,
            n_evals=result.n_evals,
            solve_time=time.perf_counter() - start,
            timed_out=result.timed_out,
            n_non_finite=int(result.n_non_finite > 0 or not np.isfinite(result.cost)),
            plan=(self._u_prev + np.cumsum(z.reshape(-1, self.n_u), axis=0)).ravel(),
            extra={"offset": offset},
        )

    def commit(self, solution: Solution) -> np.ndarray:
        """Apply the plan; keep the reference models of its params and its tracked params."""
        self._check_reset()
        self._applied = self._u_prev if self.input_delay else np.asarray(solution.u, float).copy()
        self._u_prev = np.asarray(solution.u, float).copy()
        kept: list[tuple[np.ndarray, np.ndarray]] = []
        for p in (solution.params, *solution.tracked_params):
            p = np.asarray(p, float)
            if not any(np.array_equal(p, q) for q, _ in kept):
                kept.append((p.copy(), self.reference_state(p)))
        self._models = kept
        self._offset = solution.extra.get("offset", self._offset)
        if solution.plan is not None:
            self._plan = np.asarray(solution.plan, float).copy()
        self._timed_out = bool(solution.timed_out)
        kept_keys = {p.tobytes() for p, _ in kept}
        self._moved = {k: v for k, v in self._moving.items() if k in kept_keys}
        self._moving = {}
        if solution.n_non_finite:
            self._flag("cost", solution.n_non_finite, cost=float(solution.cost))
        return self._u_prev.copy()

    @property
    def applied_input(self) -> np.ndarray:
        """Torque (n_u,), N m, held this sample: the last committed (input_delay: the previous)."""
        self._check_reset()
        return self._applied.copy()

    def model_params(self) -> np.ndarray:
        return self.predictor.default_params()

    def diagnostics(self) -> dict:
        """``offset`` (n_y,), ``non_finite`` (events this step) and, with a time
        budget, ``deadline_missed`` (the applied plan's solve was stopped at it)."""
        if self._models is None:
            return {}
        values = {"offset": self._offset.copy(), "non_finite": self._non_finite}
        if self.time_budget is not None:
            values["deadline_missed"] = self._timed_out
        return values

    def events(self) -> list[dict]:
        return list(self._events) if self._models is not None else []

    def _flag(self, what: str, count: int, **info) -> None:
        """Count ``count`` non-finite events of kind ``what``; record the first of a run."""
        self._non_finite += count
        if self._flagged.get(what, -2) < self._k - 1:
            time_s = round(self._k * self.dt, 9)
            self._events.append({"type": "non_finite", "what": what, "time": time_s, **info})
        self._flagged[what] = self._k

    def _optimize(self, packed, z0, deadline, key: bytes):
        """Run the solver; one that adapts its initial step (BOBYQA's ``step_floor``) is told how
        far the last step's solve with these params moved (scratch until :meth:`commit`)."""
        if not getattr(self.solver_, "adapts_step", False):
            return self.solver_.solve(packed, z0, deadline)
        result = self.solver_.solve(packed, z0, deadline, moved=self._moved.get(key))
        self._moving[key] = float(np.max(np.abs(result.z - z0))) if result.z.size else 0.0
        return result

    def _initial_guess(self, plan: np.ndarray) -> np.ndarray:
        """Moves following an earlier plan's torques one step on (zeros without warm start); in
        torque, so that it stays right when another plan was applied (robust scenarios)."""
        warm = self.settings_.warm_start
        return shifted_moves(plan, self._u_prev) if warm else np.zeros(self.n_z)

    def _best_fallback(self, packed, candidates, fast=False) -> tuple[np.ndarray, float]:
        """Lowest-cost finite candidate within the move bounds (zeros hold the torque); costs
        on the VM (as the paper's runs were made), or with ``fast`` through
        :meth:`Solver.evaluate` (compiled: an FCC cost on the VM takes about 1 ms)."""
        cost = self.solver_.evaluate if fast else (lambda p, z: float(self.cost_function(z, p)))
        return best_candidate(candidates, self.solver_.problem, lambda z: cost(packed, z))

    def __repr__(self) -> str:
        return f"NMPC({type(self.predictor).__name__}, {self.optimizer.name})"
