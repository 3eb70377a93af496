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

import time
from collections import OrderedDict
from dataclasses import dataclass

import casadi as ca
import control
import numpy as np

from toolbox.config_loader import ConfigError, require
from toolbox.controllers.base import Controller, Solution
from toolbox.models.base import Plant


@dataclass(frozen=True)
class LQRSettings:
    """Weights and bounds of the LQR baseline (per-sample cost of the discrete design).

    Attributes
    ----------
    state_weights : tuple of float
        Diagonal of Q on the state deviation ``x - x_r``, one per state
        (th1, th2 in rad; dth1, dth2 in rad/s).
    input_weights : tuple of float
        Diagonal of R on the torques, one per input, > 0, on (N m)^2.
    integral_weights : tuple of float
        Diagonal of Q on the integral of each angle error, on (rad s)^2.
    torque_min, torque_max : tuple of float
        Actuator bounds per input, N m.
    cache_size : int
        Designs kept (least recently used dropped), keyed by reference and params.
    """

    state_weights: tuple[float, ...] = (2000.0, 2000.0, 10.0, 10.0)
    input_weights: tuple[float, ...] = (0.01, 0.01)
    integral_weights: tuple[float, ...] = (1000.0, 1000.0)
    torque_min: tuple[float, ...] = (-120.0, -60.0)
    torque_max: tuple[float, ...] = (120.0, 60.0)
    cache_size: int = 16

    def __post_init__(self):
        for key in ("state_weights", "integral_weights"):
            values = getattr(self, key)
            require(all(v >= 0 for v in values), key, f"weights must be >= 0, got {list(values)}")
        require(
            all(v > 0 for v in self.input_weights),
            "input_weights",
            f"weights must be > 0, got {list(self.input_weights)}",
        )
        require(
            len(self.torque_min) == len(self.torque_max)
            and all(lo < hi for lo, hi in zip(self.torque_min, self.torque_max)),
            "torque_min",
            f"must be below torque_max entry by entry, got {list(self.torque_min)} "
            f"and {list(self.torque_max)}",
        )
        require(self.cache_size >= 1, "cache_size", f"must be >= 1, got {self.cache_size}")

    def check_sizes(self, n_x: int, n_u: int, n_y: int) -> None:
        """Raise ConfigError if a per-state, per-input or per-angle tuple has the wrong length."""
        for key, n in (
            ("state_weights", n_x),
            ("input_weights", n_u),
            ("integral_weights", n_y),
            ("torque_min", n_u),
            ("torque_max", n_u),
        ):
            if len(getattr(self, key)) != n:
                raise ConfigError(key, f"expected {n} values, got {list(getattr(self, key))}")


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
        Nominal model: its ``rhs_symbolic`` (linearized), ``holding_torque`` (the
        feed-forward), ``dt`` and ``output_index``. The plant's faults are not used.
    settings : LQRSettings
        Weights and bounds.
    """

    preview = 0

    def __init__(self, plant: Plant, settings: LQRSettings | None = None):
        if not hasattr(plant, "holding_torque"):
            raise TypeError(f"plant must provide holding_torque(), got {type(plant).__name__}")
        self.settings = LQRSettings() if settings is None else settings
        self.plant = plant
        self.dt = plant.dt
        self.output_index = tuple(plant.output_index)
        self.n_x, self.n_u, self.n_y = plant.n_x, plant.n_u, len(self.output_index)
        self.settings.check_sizes(self.n_x, self.n_u, self.n_y)
        x = ca.SX.sym("x", self.n_x)
        u = ca.SX.sym("u", self.n_u)
        f = plant.rhs_symbolic(x, u)
        self.jacobian_function = ca.Function(
            "rhs_jacobians", [x, u], [ca.jacobian(f, x), ca.jacobian(f, u)], ["x", "u"], ["A", "B"]
        )
        self._designs: OrderedDict[tuple, LQRDesign] = OrderedDict()
        self.n_designs = 0
        self.reset(np.zeros(self.n_x))

    # -- design --------------------------------------------------------------
    def linearize(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """Continuous-time Jacobians ``A = df/dx`` (n_x, n_x), ``B = df/du`` (n_x, n_u) at (x, u).

        ``u`` is the torque reaching the joints (after the actuator gains).
        """
        a, b = self.jacobian_function(np.asarray(x, float), np.asarray(u, float))
        return np.asarray(a), np.asarray(b)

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
        s, n_x, n_y = self.settings, self.n_x, self.n_y
        x_ref = np.zeros(n_x)
        x_ref[list(self.output_index)] = ref
        holding = np.asarray(self.plant.holding_torque(*ref), float).ravel()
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
        self._integral = np.zeros(self.n_y)

    def solve(self, x, ref, params, warm_plan=None) -> Solution:
        """Torque for state x (n_x,), reference ref (1, n_y) in rad, assumed input gains params.

        Does not change the controller's state: the next integral travels in
        ``solution.extra["integral"]`` and is adopted by :meth:`commit`.
        """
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
        u = np.clip(u_raw, self.settings.torque_min, self.settings.torque_max)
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
        if "integral" in solution.extra:
            self._integral = np.asarray(solution.extra["integral"], float).copy()
        return np.asarray(solution.u, float).copy()

    def model_params(self) -> np.ndarray:
        return np.ones(self.n_u)

    def diagnostics(self) -> dict:
        return {"integral": self._integral.copy()}

    def __repr__(self) -> str:
        return "LQR"
