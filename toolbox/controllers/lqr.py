"""Linear-quadratic baseline: LQR with integral action and gravity feed-forward.

A non-predictive reference row for the NMPC tables. Around the current
reference ``r`` the plant is linearized at rest, ``x_r = [r, 0]`` with the
holding torque ``tau_h(r)`` reaching the joints (CasADi Jacobians of the
plant's ``rhs_symbolic``); the input matrix is scaled by the assumed actuator
gains ``p`` (the ``params`` of :meth:`LQR.solve`), discretized with a
zero-order hold at the plant's sampling period (``control.c2d``) and augmented
with the integral of the angle errors,

    z(k + 1) = z(k) + dt (th(k) - r).

``control.dlqr`` gives the gain K of the augmented system for the per-sample cost
``sum xa' Q xa + u' R u`` with ``xa = [x - x_r, z]``, and the torque is

    tau(k) = clip(tau_h(r) / p - K [x(k) - x_r, z(k)], torque_min, torque_max).

The design is cached per (reference, params), so it is redone only when either
changes. While a torque saturates the integral is held (conditional
integration, against wind-up). A design costs about 50 ms (``c2d`` about 17 ms,
``dlqr`` about 35 ms, 2-core machine), so a wrapper that changes ``params``
every sample would redesign every sample.
"""

from __future__ import annotations

import dataclasses
import time
from collections import OrderedDict
from dataclasses import dataclass

import casadi as ca
import control
import numpy as np

from toolbox.config_loader import ConfigError, require
from toolbox.controllers.base import Controller, Solution
from toolbox.controllers.sizing import input_bounds, per_signal
from toolbox.models.base import Plant


@dataclass(frozen=True)
class LQRSettings:
    """Weights and bounds of the LQR baseline (per-sample cost of the discrete design).

    Per-signal fields left at None are sized from the plant by :meth:`sized`
    (defaults in brackets).

    Attributes
    ----------
    state_weights : tuple of float or None
        Diagonal of Q on the state deviation ``x - x_r``, one per state
        (angles in rad, rates in rad/s) [2000 on the output states, 10 on the others].
    input_weights : tuple of float or None
        Diagonal of R on the torques, one per input, > 0, on (N m)^2 [0.01].
    integral_weights : tuple of float or None
        Diagonal of Q on the integral of each output error, on (rad s)^2 [1000].
    torque_min, torque_max : tuple of float or None
        Actuator bounds per input, N m [the plant's input limits, else -inf/+inf].
    cache_size : int
        Designs kept (least recently used dropped), keyed by reference and params.
    """

    state_weights: tuple[float, ...] | None = None
    input_weights: tuple[float, ...] | None = None
    integral_weights: tuple[float, ...] | None = None
    torque_min: tuple[float, ...] | None = None
    torque_max: tuple[float, ...] | None = None
    cache_size: int = 16

    def build(self, ctx) -> LQR:
        """Controller ``lqr`` for ``ctx.plant`` (no predictor, optimizer or wrappers)."""
        if ctx.config is not None and ctx.config.controller.wrappers:
            raise ConfigError("wrappers", "the fault-tolerant wrappers need type: nmpc")
        return LQR(ctx.plant, self, input_limits=ctx.plant.input_limits)

    def __post_init__(self):
        for key in ("state_weights", "integral_weights"):
            values = getattr(self, key)
            if values is not None:
                require(
                    all(v >= 0 for v in values), key, f"weights must be >= 0, got {list(values)}"
                )
        if self.input_weights is not None:
            require(
                all(v > 0 for v in self.input_weights),
                "input_weights",
                f"weights must be > 0, got {list(self.input_weights)}",
            )
        if self.torque_min is not None and self.torque_max is not None:
            require(
                len(self.torque_min) == len(self.torque_max)
                and all(lo < hi for lo, hi in zip(self.torque_min, self.torque_max)),
                "torque_min",
                f"must be below torque_max entry by entry, got {list(self.torque_min)} "
                f"and {list(self.torque_max)}",
            )
        require(self.cache_size >= 1, "cache_size", f"must be >= 1, got {self.cache_size}")

    def sized(self, n_x: int, n_u: int, output_index, input_limits=None) -> LQRSettings:
        """A copy with every per-signal None filled (see the attributes), lengths checked.

        ``output_index`` (n_y,) are the output states; ``input_limits`` the plant's
        actuator limits ``(lo (n_u,), hi (n_u,))``. Raises ConfigError naming the
        key of a tuple with the wrong length.
        """
        lo, hi = input_bounds(input_limits, n_u)
        state_default = np.full(n_x, 10.0)
        state_default[list(output_index)] = 2000.0
        n_y = len(output_index)
        return dataclasses.replace(
            self,
            state_weights=per_signal("state_weights", self.state_weights, n_x, state_default),
            input_weights=per_signal("input_weights", self.input_weights, n_u, 0.01),
            integral_weights=per_signal("integral_weights", self.integral_weights, n_y, 1000.0),
            torque_min=per_signal("torque_min", self.torque_min, n_u, lo),
            torque_max=per_signal("torque_max", self.torque_max, n_u, hi),
        )


@dataclass(frozen=True)
class LQRDesign:
    """One design around a reference.

    Attributes
    ----------
    x_ref : ndarray (n_x,)
        Linearization point (the reference at rest).
    u_ff : ndarray (n_u,)
        Feed-forward torque command, ``holding_torque(r) / params``, N m.
    A, B : ndarray
        Continuous-time Jacobians at ``x_ref`` (B scaled by params).
    Ad, Bd : ndarray
        Zero-order-hold discretization at dt.
    K : ndarray (n_u, n_x + n_y)
        Feedback gain on ``[x - x_ref, z]``.
    """

    x_ref: np.ndarray
    u_ff: np.ndarray
    A: np.ndarray
    B: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    K: np.ndarray


class LQR(Controller):
    """Discrete LQR with integral action on the angles and gravity feed-forward.

    Parameters
    ----------
    plant : Plant
        Nominal model: its ``rhs_symbolic`` (linearized), ``dt`` and
        ``output_index``; the feed-forward is its ``holding_torque(*angles)``
        when it has one, else solved from the rhs (see :meth:`holding_torque`).
        The plant's faults are not used.
    settings : LQRSettings, optional
        Weights and bounds; per-signal None fields are sized from the plant
        (the sized copy is :attr:`settings_`).
    input_limits : pair of array_like (n_u,), optional
        The plant's actuator limits ``(lo, hi)`` in N m, the default torque bounds.
    """

    preview = 0

    def __init__(self, plant: Plant, settings: LQRSettings | None = None, input_limits=None):
        self.settings = LQRSettings() if settings is None else settings
        self.plant = plant
        self.input_limits = input_limits
        self.dt = plant.dt
        self.output_index = tuple(plant.output_index)
        self.n_x, self.n_u, self.n_y = plant.n_x, plant.n_u, len(self.output_index)
        self.settings_ = self.settings.sized(self.n_x, self.n_u, self.output_index, input_limits)
        self.jacobian_function: ca.Function | None = None
        self._designs: OrderedDict[tuple, LQRDesign] = OrderedDict()
        self.n_designs = 0
        self._integral: np.ndarray | None = None  # None until reset

    def build(self) -> LQR:
        """Build the Jacobians of the plant's rhs (idempotent)."""
        if self.jacobian_function is None:
            x = ca.SX.sym("x", self.n_x)
            u = ca.SX.sym("u", self.n_u)
            f = self.plant.rhs_symbolic(x, u)
            self.jacobian_function = ca.Function(
                "rhs_jacobians", [x, u], [ca.jacobian(f, x), ca.jacobian(f, u)], ["x", "u"],
                ["A", "B"],
            )  # fmt: skip
        return self

    # -- design --------------------------------------------------------------
    def linearize(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """Continuous-time Jacobians ``A = df/dx`` (n_x, n_x), ``B = df/du`` (n_x, n_u) at (x, u).

        ``u`` is the torque reaching the joints (after the actuator gains).
        """
        self.build()
        a, b = self.jacobian_function(np.asarray(x, float), np.asarray(u, float))
        return np.asarray(a), np.asarray(b)

    def holding_torque(self, ref) -> np.ndarray:
        """Torque (n_u,) that holds the plant at rest at the outputs ``ref`` (n_y,), N m.

        The plant's own ``holding_torque`` if it has one; else the least-squares
        solution of ``rhs([q, 0], u) = 0``, by Gauss-Newton steps
        ``u -= B^+ rhs(x, u)`` from u = 0 (one step is exact when the rhs is
        affine in u, as for mechanical plants).
        """
        ref = np.asarray(ref, float).ravel()
        own = getattr(self.plant, "holding_torque", None)
        if own is not None:
            return np.asarray(own(*ref), float).ravel()
        x = np.zeros(self.n_x)
        x[list(self.output_index)] = ref
        u = np.zeros(self.n_u)
        for _ in range(20):
            f = self.plant.rhs(x, u)
            _, b = self.linearize(x, u)
            step = np.linalg.lstsq(b, f, rcond=None)[0]
            u = u - step
            if np.max(np.abs(step)) <= 1e-10 * (1.0 + np.max(np.abs(u))):
                break
        return u

    def design(self, ref, params) -> LQRDesign:
        """The design around angles ``ref`` (n_y,) in rad with input gains ``params`` (n_u,).

        Looked up in the cache, computed (and cached) if absent.
        """
        ref, params = np.asarray(ref, float).ravel(), np.asarray(params, float).ravel()
        key = tuple(np.round(np.concatenate([ref, params]), 12).tolist())
        if key in self._designs:
            self._designs.move_to_end(key)
            return self._designs[key]
        design = self._design(ref, params)
        self._designs[key] = design
        while len(self._designs) > self.settings.cache_size:
            self._designs.popitem(last=False)
        return design

    def _design(self, ref: np.ndarray, params: np.ndarray) -> LQRDesign:
        s, n_x, n_y = self.settings_, self.n_x, self.n_y
        x_ref = np.zeros(n_x)
        x_ref[list(self.output_index)] = ref
        holding = self.holding_torque(ref)
        a, b = self.linearize(x_ref, holding)
        b = b * params  # the command reaches the joints scaled by the assumed gains
        c = np.zeros((n_y, n_x))
        c[np.arange(n_y), list(self.output_index)] = 1.0
        sysd = control.c2d(control.ss(a, b, c, 0), self.dt, method="zoh")
        ad, bd = np.asarray(sysd.A), np.asarray(sysd.B)
        aa = np.block([[ad, np.zeros((n_x, n_y))], [self.dt * c, np.eye(n_y)]])
        ba = np.vstack([bd, np.zeros((n_y, self.n_u))])
        q = np.diag(np.concatenate([s.state_weights, s.integral_weights]))
        k, _, _ = control.dlqr(aa, ba, q, np.diag(s.input_weights))
        self.n_designs += 1
        return LQRDesign(
            x_ref=x_ref, u_ff=holding / params, A=a, B=b, Ad=ad, Bd=bd, K=np.asarray(k)
        )

    # -- controller hooks ----------------------------------------------------
    def reset(self, x0, u0=None) -> None:
        self.build()
        self._integral = np.zeros(self.n_y)

    def solve(self, x, ref, params, warm_plan=None, deadline=None) -> Solution:
        """Torque for state x (n_x,), reference ref (1, n_y) in rad, assumed input gains params.

        Does not change the controller's state: the next integral travels in
        ``solution.extra["integral"]`` and is adopted by :meth:`commit`.
        """
        if self._integral is None:
            raise RuntimeError("LQR: call reset(x0) first")
        start = time.perf_counter()
        x = np.asarray(x, float)
        ref = np.asarray(ref, float)
        if ref.shape != (self.preview + 1, self.n_y):
            raise ValueError(
                f"ref must have shape ({self.preview + 1}, {self.n_y}), got {ref.shape}"
            )
        params = np.asarray(params, float)
        if params.shape != (self.n_u,) or not np.all(params > 0):
            raise ValueError(f"params must be {self.n_u} gains > 0, got {params.tolist()}")
        n_before = self.n_designs
        d = self.design(ref[0], params)
        deviation = x - d.x_ref
        u_raw = d.u_ff - d.K @ np.concatenate([deviation, self._integral])
        u = np.clip(u_raw, self.settings_.torque_min, self.settings_.torque_max)
        saturated = bool(np.any(u != u_raw))
        error = deviation[list(self.output_index)]
        integral = self._integral if saturated else self._integral + self.dt * error
        return Solution(
            u=u,
            params=params,
            cost=float("nan"),
            success=True,
            status="designed" if self.n_designs > n_before else "ok",
            n_evals=0,
            solve_time=time.perf_counter() - start,
            extra={"integral": integral.copy(), "saturated": saturated},
        )

    def commit(self, solution: Solution) -> np.ndarray:
        """Adopt the plan's integral (kept as is if the solution carries none)."""
        if self._integral is None:
            raise RuntimeError("LQR: call reset(x0) first")
        if "integral" in solution.extra:
            self._integral = np.asarray(solution.extra["integral"], float).copy()
        return np.asarray(solution.u, float).copy()

    def model_params(self) -> np.ndarray:
        return np.ones(self.n_u)

    def diagnostics(self) -> dict:
        return {} if self._integral is None else {"integral": self._integral.copy()}

    def __repr__(self) -> str:
        return "LQR"
