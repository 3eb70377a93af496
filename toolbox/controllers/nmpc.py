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
as the actuators saturate; the moves are box-bounded.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from toolbox.config_loader import ConfigError, require
from toolbox.controllers.base import Controller, Solution
from toolbox.controllers.optimizers import Optimizer
from toolbox.predictors.base import Predictor

_DEG2 = (180.0 / np.pi) ** 2


@dataclass(frozen=True)
class NMPCSettings:
    """Horizons, weights and bounds of the NMPC (defaults: the paper's Table 2).

    Attributes
    ----------
    horizon : int
        Prediction horizon N, samples.
    control_horizon : int
        Control horizon M <= N, samples.
    move_weights : tuple of float
        rho per input, on dtau^2 in (N m)^2.
    tracking_weights : tuple of float
        lambda per angle, on the squared tracking error.
    change_weights : tuple of float
        lambda_d per angle, on the squared per-step change of the prediction.
    tracking_unit, change_unit : {"rad", "deg"}
        Unit in which the angles enter the tracking and the change terms (SPEC A3).
    torque_min, torque_max : tuple of float
        Actuator bounds per input, N m.
    move_max : tuple of float
        Bound on |dtau| per input and sample, N m.
    offset_correction : bool
        Add e(k) from the parallel reference model to the predictions.
    prediction_start : {"model", "measured"}
        Start the predictions from the reference model's state (the consistent
        internal-model form, default) or from the measured state (SPEC section 4
        read literally; unstable under the paper's 50 % fault, see docs/decisions.md).
    warm_start : bool
        Start each solve from the previous plan shifted by one move (else zeros).
    """

    horizon: int = 15
    control_horizon: int = 6
    move_weights: tuple[float, ...] = (0.01, 0.01)
    tracking_weights: tuple[float, ...] = (0.07, 1.4)
    change_weights: tuple[float, ...] = (900.0, 900.0)
    tracking_unit: Literal["rad", "deg"] = "deg"
    change_unit: Literal["rad", "deg"] = "rad"
    torque_min: tuple[float, ...] = (-120.0, -60.0)
    torque_max: tuple[float, ...] = (120.0, 60.0)
    move_max: tuple[float, ...] = (20.0, 20.0)
    offset_correction: bool = True
    prediction_start: Literal["model", "measured"] = "model"
    warm_start: bool = True

    def __post_init__(self):
        require(
            self.control_horizon >= 1,
            "control_horizon",
            f"must be >= 1, got {self.control_horizon}",
        )
        require(
            self.horizon >= self.control_horizon,
            "horizon",
            f"must be >= control_horizon ({self.control_horizon}), got {self.horizon}",
        )
        for key in ("move_weights", "tracking_weights", "change_weights"):
            values = getattr(self, key)
            require(all(v >= 0 for v in values), key, f"weights must be >= 0, got {list(values)}")
        require(
            all(lo < hi for lo, hi in zip(self.torque_min, self.torque_max))
            and len(self.torque_min) == len(self.torque_max),
            "torque_min",
            f"must be below torque_max entry by entry, got {list(self.torque_min)} "
            f"and {list(self.torque_max)}",
        )
        require(
            all(v > 0 for v in self.move_max), "move_max", f"must be > 0, got {list(self.move_max)}"
        )

    def check_sizes(self, n_u: int, n_y: int) -> None:
        """Raise ConfigError if a per-input or per-angle tuple has the wrong length."""
        for key, n in (
            ("move_weights", n_u),
            ("torque_min", n_u),
            ("torque_max", n_u),
            ("move_max", n_u),
            ("tracking_weights", n_y),
            ("change_weights", n_y),
        ):
            if len(getattr(self, key)) != n:
                raise ConfigError(key, f"expected {n} values, got {list(getattr(self, key))}")


class NMPC(Controller):
    """The paper's NMPC on any predictor and any optimizer.

    Parameters
    ----------
    predictor : Predictor
        Prediction (and reference) model ``x_next = f(x, u, p)``.
    optimizer : Optimizer
        Minimizes the cost; set up once here.
    settings : NMPCSettings
        Horizons, weights, bounds.
    output_index : tuple of int
        Indices of the controlled angles in the state.
    """

    def __init__(
        self,
        predictor: Predictor,
        optimizer: Optimizer,
        settings: NMPCSettings | None = None,
        output_index: tuple[int, ...] = (0, 1),
    ):
        self.settings = NMPCSettings() if settings is None else settings
        self.predictor = predictor
        self.optimizer = optimizer
        self.output_index = tuple(output_index)
        self.n_u, self.n_y = predictor.n_u, len(self.output_index)
        self.settings.check_sizes(self.n_u, self.n_y)
        self.preview = self.settings.horizon
        self._residuals = self._build_residuals()
        self.cost_function = self._build_cost()
        s = self.settings
        move_max = np.tile(np.asarray(s.move_max, float), s.control_horizon)
        if getattr(optimizer, "wants_residuals", False):  # least-squares form (Gauss-Newton)
            optimizer.set_residuals(self.residual_function())
        if getattr(optimizer, "wants_gauss_newton", False):  # structure-aware J, D'r, D'D
            optimizer.set_gauss_newton(self.gauss_newton_function())
        optimizer.setup(self.cost_function, -move_max, move_max)
        self.reset(np.zeros(predictor.n_x))

    # -- problem -------------------------------------------------------------
    @property
    def n_z(self) -> int:
        """Number of decision variables, M * n_u."""
        return self.settings.control_horizon * self.n_u

    def pack(self, x, u_prev, offset, ref_future, params) -> np.ndarray:
        """Parameter vector P of the cost: [x (n_x), u_prev (n_u), e (n_y), r (N*n_y), p (n_p)]."""
        return np.concatenate(
            [
                np.asarray(x, float),
                np.asarray(u_prev, float),
                np.asarray(offset, float),
                np.asarray(ref_future, float).ravel(),
                np.asarray(params, float),
            ]
        )

    def _build_cost(self) -> ca.Function:
        """The cost J(z, P) as the sum of squares of :meth:`residual_function`."""
        residuals = self._residuals
        z = ca.SX.sym("z", residuals.nnz_in(0))
        big_p = ca.SX.sym("P", residuals.nnz_in(1))
        cost = ca.sumsqr(residuals(z, big_p))
        return ca.Function("nmpc_cost", [z, big_p], [cost], ["z", "P"], ["J"])

    def residual_function(self) -> ca.Function:
        """The residuals Function, built once in the constructor."""
        return self._residuals

    def _build_residuals(self) -> ca.Function:
        """Residuals ``r(z, P)`` with ``J(z, P) = sum(r**2)``, the cost as least squares.

        Rows: sqrt(rho) dtau per move, then per prediction step sqrt(lambda s_t)
        times the tracking errors and sqrt(lambda_d s_c) times the changes. Used
        by Gauss-Newton optimizers (Hessian ``2 dr/dz' dr/dz``).
        """
        s, f = self.settings, self.predictor
        n_x, n_u, n_y, n = f.n_x, self.n_u, self.n_y, s.horizon
        z = ca.SX.sym("z", self.n_z)
        big_p = ca.SX.sym("P", n_x + n_u + n_y + n * n_y + f.n_p)
        x0, u_prev, offset, ref, params = ca.vertsplit(
            big_p, np.cumsum([0, n_x, n_u, n_y, n * n_y, f.n_p]).tolist()
        )
        ref = ca.reshape(ref, n_y, n)
        moves = ca.reshape(z, n_u, s.control_horizon)
        lo, hi = ca.DM(s.torque_min), ca.DM(s.torque_max)
        s_t = _DEG2 if s.tracking_unit == "deg" else 1.0
        s_c = _DEG2 if s.change_unit == "deg" else 1.0
        w_t = ca.DM(np.sqrt(s_t * np.asarray(s.tracking_weights, float)))
        w_c = ca.DM(np.sqrt(s_c * np.asarray(s.change_weights, float)))
        w_r = ca.DM(np.sqrt(np.asarray(s.move_weights, float)))
        rows = [ca.vec(w_r * moves)]
        x, u = x0, u_prev
        angles = x0[list(self.output_index)]
        for i in range(n):
            if i < s.control_horizon:
                u = u + moves[:, i]
            x = f.function(x, ca.fmin(ca.fmax(u, lo), hi), params)
            new_angles = x[list(self.output_index)]
            rows += [w_t * (new_angles + offset - ref[:, i]), w_c * (new_angles - angles)]
            angles = new_angles
        return ca.Function("nmpc_residuals", [z, big_p], [ca.vertcat(*rows)], ["z", "P"], ["r"])

    def gauss_newton_function(self) -> ca.Function:
        """Cost, gradient, Gauss-Newton Hessian and step ``(z, P) -> (J, g, H, d)``.

        With ``r`` the residuals (:meth:`residual_function`) and ``D = dr/dz``:
        ``J = r'r``, ``g = D'r`` (half the gradient), ``H = D'D`` (half the
        Gauss-Newton Hessian) and ``d = -H^-1 g``, the unconstrained Gauss-Newton
        step (a small QR solve in the same C call). ``D`` comes from forward sensitivities
        ``S(k+1) = A S(k) + B dtau/dz`` chained over the horizon by one small SX
        function per prediction step (the predictor, its Jacobians ``A``, ``B``
        and the step's residual rows), called N times from an MX function: the
        generated C code holds that step function once, so it compiles in
        seconds (the fully expanded Jacobian of the rollout takes minutes of gcc,
        docs/performance.md).
        """
        s, f = self.settings, self.predictor
        n_x, n_u, n_y, n, m = f.n_x, self.n_u, self.n_y, s.horizon, s.control_horizon
        n_z, idx = self.n_z, list(self.output_index)
        lo, hi = ca.DM(s.torque_min), ca.DM(s.torque_max)
        s_t = _DEG2 if s.tracking_unit == "deg" else 1.0
        s_c = _DEG2 if s.change_unit == "deg" else 1.0
        w_t = np.sqrt(s_t * np.asarray(s.tracking_weights, float))
        w_c = np.sqrt(s_c * np.asarray(s.change_weights, float))
        w_r = np.sqrt(np.asarray(s.move_weights, float))

        # one prediction step with sensitivities: (x, S, u, Su, move, dmove/dz, p, e, r)
        x, sens = ca.SX.sym("x", n_x), ca.SX.sym("S", n_x, n_z)
        u, sens_u = ca.SX.sym("u", n_u), ca.SX.sym("Su", n_u, n_z)
        move, dmove = ca.SX.sym("move", n_u), ca.SX.sym("dmove", n_u, n_z)
        p, e, r = ca.SX.sym("p", f.n_p), ca.SX.sym("e", n_y), ca.SX.sym("r", n_y)
        u_new = ca.SX.sym("u_new", n_u)
        x_next = f.function(x, ca.fmin(ca.fmax(u_new, lo), hi), p)
        jac_x, jac_u = ca.jacobian(x_next, x), ca.jacobian(x_next, u_new)
        x_next, jac_x, jac_u = ca.substitute([x_next, jac_x, jac_u], [u_new], [u + move])
        sens_u_next = sens_u + dmove
        sens_next = ca.mtimes(jac_x, sens) + ca.mtimes(jac_u, sens_u_next)
        angles, d_angles = x_next[idx], sens_next[idx, :]
        rows = ca.vertcat(w_t * (angles + e - r), w_c * (angles - x[idx]))
        d_rows = ca.vertcat(
            ca.mtimes(ca.diag(w_t), d_angles), ca.mtimes(ca.diag(w_c), d_angles - sens[idx, :])
        )
        step = ca.Function(
            "nmpc_sens_step",
            [x, sens, u, sens_u, move, dmove, p, e, r],
            [x_next, sens_next, u + move, sens_u_next, rows, d_rows],
        )

        z = ca.MX.sym("z", n_z)
        big_p = ca.MX.sym("P", n_x + n_u + n_y + n * n_y + f.n_p)
        x0, u_prev, offset, ref, params = ca.vertsplit(
            big_p, np.cumsum([0, n_x, n_u, n_y, n * n_y, f.n_p]).tolist()
        )
        ref = ca.reshape(ref, n_y, n)
        moves = ca.reshape(z, n_u, m)
        xs, ss, us, sus = x0, ca.MX.zeros(n_x, n_z), u_prev, ca.MX.zeros(n_u, n_z)
        res, d_res = [ca.vec(ca.DM(w_r) * moves)], [ca.DM(np.kron(np.eye(m), np.diag(w_r)))]
        zero_move, zero_dmove = ca.DM.zeros(n_u), ca.DM.zeros(n_u, n_z)
        for i in range(n):
            if i < m:
                select = np.zeros((n_u, n_z))
                select[:, i * n_u : (i + 1) * n_u] = np.eye(n_u)
                mv, dmv = moves[:, i], ca.DM(select)
            else:
                mv, dmv = zero_move, zero_dmove
            xs, ss, us, sus, rows_i, d_rows_i = step(
                xs, ss, us, sus, mv, dmv, params, offset, ref[:, i]
            )
            res.append(rows_i)
            d_res.append(d_rows_i)
        res, d_res = ca.vertcat(*res), ca.vertcat(*d_res)
        return _with_newton_step(
            "nmpc_gauss_newton", z, big_p, ca.sumsqr(res), ca.mtimes(d_res.T, res),
            ca.mtimes(d_res.T, d_res),
        )  # fmt: skip

    def cost(self, z, x, u_prev, offset, ref_future, params) -> float:
        """Numeric cost of moves z (n_z,) for the given state, offset and future references."""
        return float(self.cost_function(z, self.pack(x, u_prev, offset, ref_future, params)))

    # -- controller hooks ----------------------------------------------------
    def reset(self, x0, u0=None) -> None:
        self._u_prev = np.zeros(self.n_u) if u0 is None else np.asarray(u0, float).copy()
        params = self.predictor.default_params()
        # reference models: one per parameter vector planned with in the last step
        self._models = {params.tobytes(): (params, np.asarray(x0, float).copy())}
        self._committed = params.tobytes()
        self._solved: set[bytes] = set()
        self._offset = np.zeros(self.n_y)
        self._plan = np.tile(self._u_prev, self.settings.control_horizon)
        self._started = False

    def observe(self, x) -> None:
        """Step the reference models with the last applied torque and form e(k)."""
        self._x = np.asarray(x, float)
        if self._started:
            self._models = {
                key: (p, self.predictor.step(state, self._u_prev, p))
                for key, (p, state) in self._models.items()
            }
        self._started = True
        self._offset = self._offset_of(self._models[self._committed][1])

    def reference_state(self, params) -> np.ndarray:
        """State (n_x,) of the reference model for ``params``.

        Each parameter vector planned with keeps its own parallel model while it
        is used every step (a robust wrapper's scenarios); a new one starts from
        the model of the committed plan (an adaptive wrapper's updated gain).
        """
        entry = self._models.get(np.asarray(params, float).tobytes())
        return (entry or self._models[self._committed])[1]

    def _offset_of(self, model_state) -> np.ndarray:
        if not self.settings.offset_correction:
            return np.zeros(self.n_y)
        index = list(self.output_index)
        return self._x[index] - model_state[index]

    def solve(self, x, ref, params, warm_plan=None) -> Solution:
        """Optimize the moves; ``ref`` has shape (N + 1, n_y), row i = r(k + i), in rad."""
        start = time.perf_counter()
        ref = np.asarray(ref, float)
        if ref.shape != (self.preview + 1, self.n_y):
            raise ValueError(
                f"ref must have shape ({self.preview + 1}, {self.n_y}), got {ref.shape}"
            )
        params = np.asarray(params, float)
        model_state = self.reference_state(params)
        start_state = model_state if self.settings.prediction_start == "model" else x
        offset = self._offset_of(model_state)
        packed = self.pack(start_state, self._u_prev, offset, ref[1:], params)
        z0 = self._initial_guess(self._plan if warm_plan is None else warm_plan)
        result = self.optimizer.solve(packed, z0)
        z, cost = result.z, result.cost
        if not (result.success and np.isfinite(cost)):
            z, cost = self._best_fallback(packed, [z, z0, np.zeros(self.n_z)])
        u = np.clip(
            self._u_prev + z[: self.n_u], self.settings.torque_min, self.settings.torque_max
        )
        self._solved.add(params.tobytes())
        return Solution(
            u=u,
            params=params,
            cost=cost,
            success=bool(result.success),
            status=result.status,
            n_evals=result.n_evals,
            solve_time=time.perf_counter() - start,
            plan=(self._u_prev + np.cumsum(z.reshape(-1, self.n_u), axis=0)).ravel(),
            extra={"offset": offset},
        )

    def commit(self, solution: Solution) -> np.ndarray:
        self._u_prev = np.asarray(solution.u, float).copy()
        params = np.asarray(solution.params, float)
        key = params.tobytes()
        keep = self._solved | {key}
        self._models = {
            k: (p, self.reference_state(p)) for k, p in ((k, np.frombuffer(k)) for k in keep)
        }
        self._committed = key
        self._solved = set()
        self._offset = solution.extra.get("offset", self._offset)
        if solution.plan is not None:
            self._plan = np.asarray(solution.plan, float).copy()
        return self._u_prev.copy()

    def model_params(self) -> np.ndarray:
        return self.predictor.default_params()

    def diagnostics(self) -> dict:
        return {"offset": self._offset.copy()}

    def _initial_guess(self, plan: np.ndarray) -> np.ndarray:
        """Moves that follow a plan's torques one step on from the current torque.

        ``plan`` holds the planned torques (M x n_u, flattened) of an earlier
        solve; shifting them in torque, not in moves, keeps a warm start right
        when another plan was applied in between (a robust wrapper's scenarios).
        Zeros without warm start.
        """
        if not self.settings.warm_start:
            return np.zeros(self.n_z)
        torques = np.asarray(plan, float).reshape(-1, self.n_u)
        shifted = np.vstack([torques[1:], torques[-1:]])
        return np.diff(np.vstack([self._u_prev, shifted]), axis=0).ravel()

    def _best_fallback(self, packed, candidates) -> tuple[np.ndarray, float]:
        """Lowest-cost finite candidate within the move bounds (zeros hold the torque)."""
        move_max = np.tile(np.asarray(self.settings.move_max, float), self.settings.control_horizon)
        best, best_cost = np.zeros(self.n_z), float("inf")
        for z in candidates:
            z = np.clip(np.nan_to_num(np.asarray(z, float)), -move_max, move_max)
            cost = float(self.cost_function(z, packed))
            if np.isfinite(cost) and cost < best_cost:
                best, best_cost = z, cost
        return best, best_cost

    def __repr__(self) -> str:
        return "NMPC"


def _with_newton_step(name, z, p, cost, half_grad, half_hess) -> ca.Function:
    """``(z, P) -> (J, g, H, d)`` with the Gauss-Newton step ``d = -(H + eps I)^-1 g``."""
    n = z.numel()
    half_grad, half_hess = ca.densify(half_grad), ca.densify(half_hess)
    ridge = 1e-12 * ca.fmax(1.0, ca.trace(half_hess) / n)  # as in optimizers.box_qp
    matrix = half_hess + ridge * ca.DM.eye(n)
    if isinstance(z, ca.MX):
        step = -ca.solve(matrix, half_grad, "qr", {})  # a linear-solver node, generated as C
    else:
        step = -ca.solve(matrix, half_grad)  # symbolic QR
    return ca.Function(
        name, [z, p], [cost, half_grad, half_hess, step], ["z", "P"], ["J", "g", "H", "d"]
    )
